/* MMG standard 3-DOF manoeuvring model as an FMI 2.0 Co-Simulation FMU.
 *
 * Hull, propeller and rudder forces follow Yasukawa & Yoshimura (2015), "Introduction of MMG
 * standard method for ship maneuvering predictions", J. Mar. Sci. Technol. 20, 37-52.
 * Additions outside the standard method, each switched off by a zero environment input:
 *   - current: the states u, v are velocities through the water; the water moves with the
 *     (uniform, slowly varying) current, so position rates add the current vector;
 *   - wind: X = -0.5 rho_a V^2 A_F C_X cos g, Y = -0.5 rho_a V^2 A_L C_Y sin g,
 *     N = -0.5 rho_a V^2 A_L L C_N sin 2g, with g the apparent wind angle off the bow;
 *   - mean wave drift: rho g Hs^2 / 16 per metre of exposed hull (wall-sided full-reflection
 *     asymptote, Faltinsen 1990), tapered by 1 / (1 + (lambda / L)^2) for waves longer than the ship;
 *   - a cross-flow yaw damping that only acts near zero speed, where MMG's U-scaled terms vanish;
 *   - a mooring input that holds the ship at rest over ground (lines, anchor, assisting tug).
 * Actuators move towards their commands at limited rates; RK4 sub-steps inside doStep.
 */
#include "model_vars.h"

typedef struct {
    double psi;              /* unwrapped heading */
    double m, mx, my, Iz, Jz; /* dimensional masses */
    double inv_m11;           /* 1 / (m + m_x) */
    double i22, i23, i33;     /* inverse of the sway-yaw mass block */
} ModelState;

#include "fmi2_glue.h"

#define G 9.80665
#define TWO_PI 6.283185307179586

static const char *model_check(Instance *m) {
    static char msg[200];
    if (R(VR_B) > R(VR_L)) {
        snprintf(msg, sizeof msg, "B = %g m is larger than L = %g m", R(VR_B), R(VR_L));
        return msg;
    }
    if (R(VR_propeller_min) > R(VR_propeller_max)) {
        snprintf(msg, sizeof msg, "propeller_min = %g exceeds propeller_max = %g", R(VR_propeller_min),
                 R(VR_propeller_max));
        return msg;
    }
    return NULL;
}

static double clamp(double x, double lo, double hi) { return x < lo ? lo : (x > hi ? hi : x); }

static double wrap_2pi(double a) {
    a = fmod(a, TWO_PI);
    return a < 0 ? a + TWO_PI : a;
}

static void model_initialize(Instance *m) {
    ModelState *s = &m->x.s;
    const double L = R(VR_L), d = R(VR_d), rho = R(VR_rho);
    const double q2 = 0.5 * rho * L * L * d;
    s->m = R(VR_mass);
    s->mx = R(VR_m_x) * q2;
    s->my = R(VR_m_y) * q2;
    s->Jz = R(VR_J_z) * q2 * L * L;
    s->Iz = s->m * (R(VR_kzz) * L) * (R(VR_kzz) * L);
    const double xG = R(VR_x_G);
    s->inv_m11 = 1.0 / (s->m + s->mx);
    const double a = s->m + s->my, b = xG * s->m, c = s->Iz + xG * xG * s->m + s->Jz;
    const double det = a * c - b * b;
    s->i22 = c / det;
    s->i23 = -b / det;
    s->i33 = a / det;
    s->psi = R(VR_heading0);
    R(VR_north) = R(VR_north0);
    R(VR_east) = R(VR_east0);
    R(VR_heading) = wrap_2pi(s->psi);
    R(VR_u) = R(VR_u0);
    R(VR_v) = 0.0;
    R(VR_r) = 0.0;
    R(VR_rudder) = 0.0;
    R(VR_propeller) = clamp(R(VR_propeller0), R(VR_propeller_min), R(VR_propeller_max));
}

/* Time derivative of y = (north, east, psi, u, v, r) for rudder angle delta and revolutions n. */
static void derivatives(const Instance *m, const double y[6], double delta, double n, double dy[6]) {
    const ModelState *s = &m->x.s;
    const double L = R(VR_L), d = R(VR_d), rho = R(VR_rho);
    const double psi = y[2], u = y[3], v = y[4], r = y[5];
    const double cpsi = cos(psi), spsi = sin(psi);
    const double cN = R(VR_current_north), cE = R(VR_current_east);

    /* kinematics: velocity through water plus the current */
    dy[0] = u * cpsi - v * spsi + cN;
    dy[1] = u * spsi + v * cpsi + cE;
    dy[2] = r;

    /* hull (MMG eq. 8-10), non-dimensional by the speed through water U */
    const double U2 = u * u + v * v, U = sqrt(U2);
    double vp = 0.0, rp = 0.0;
    if (U > 1e-9) {
        vp = v / U;
        rp = clamp(r * L / U, -2.0, 2.0);
    }
    const double qF = 0.5 * rho * L * d * U2;
    const double vp2 = vp * vp, rp2 = rp * rp;
    double XH = qF * (-R(VR_R_0) + R(VR_X_vv) * vp2 + R(VR_X_vr) * vp * rp + R(VR_X_rr) * rp2 +
                      R(VR_X_vvvv) * vp2 * vp2);
    double YH = qF * (R(VR_Y_v) * vp + R(VR_Y_r) * rp + R(VR_Y_vvv) * vp2 * vp + R(VR_Y_vvr) * vp2 * rp +
                      R(VR_Y_vrr) * vp * rp2 + R(VR_Y_rrr) * rp2 * rp);
    double NH = qF * L * (R(VR_N_v) * vp + R(VR_N_r) * rp + R(VR_N_vvv) * vp2 * vp + R(VR_N_vvr) * vp2 * rp +
                          R(VR_N_vrr) * vp * rp2 + R(VR_N_rrr) * rp2 * rp);
    /* near-zero-speed yaw damping: cross-flow drag of a turning slab, faded out above Fn ~ 0.02 */
    const double U_low = 0.02 * sqrt(G * L);
    const double fade = 1.0 / (1.0 + U2 / (U_low * U_low));
    NH -= fade * 0.5 * rho * d * R(VR_C_D_cross) * (L * L * L * L / 32.0) * r * fabs(r);

    /* propeller (MMG eq. 11-14) */
    const double beta = atan2(-v, u > 1e-9 ? u : 1e-9);
    const double beta_P = beta - R(VR_x_P) * rp;
    const double C2 = beta_P > 0.0 ? R(VR_C_2_plus) : R(VR_C_2_minus);
    const double one_wP = (1.0 - R(VR_w_P0)) * (1.0 + (1.0 - exp(-R(VR_C_1) * fabs(beta_P))) * (C2 - 1.0));
    const double uP = u * one_wP;
    const double D = R(VR_D_P);
    double T;
    if (n >= 0.0) /* rho n^2 D^4 K_T(J) written without dividing by n */
        T = rho * D * D * (R(VR_k_0) * n * n * D * D + R(VR_k_1) * n * uP * D + R(VR_k_2) * uP * uP);
    else
        T = -rho * R(VR_K_T_astern) * n * n * D * D * D * D;
    const double XP = (1.0 - R(VR_t_P)) * T;

    /* rudder (MMG eq. 15-25) */
    const double eta = D / R(VR_H_R);
    double uR;
    if (n > 0.0 && T > 0.0) {
        /* u_P * sqrt(1 + 8 K_T / (pi J^2)) = sqrt(u_P^2 + 8 T / (pi rho D^2)): no J singularity */
        const double wash = sqrt(uP * uP + 8.0 * T / (M_PI * rho * D * D));
        const double a = fabs(uP) + R(VR_kappa) * (wash - fabs(uP));
        uR = R(VR_epsilon) * sqrt(eta * a * a + (1.0 - eta) * uP * uP);
    } else {
        uR = R(VR_epsilon) * fabs(uP);
    }
    const double beta_R = beta - R(VR_l_R) * rp;
    const double gamma_R = beta_R > 0.0 ? R(VR_gamma_R_plus) : R(VR_gamma_R_minus);
    const double vR = U * gamma_R * beta_R;
    /* F_N = 0.5 rho A_R U_R^2 f_a sin(alpha_R), alpha_R = delta - atan(v_R / u_R); expanding
     * sin(delta - theta) with cos(theta) = u_R / U_R, sin(theta) = v_R / U_R saves two calls */
    const double cd = cos(delta), sd = sin(delta);
    const double FN = 0.5 * rho * R(VR_A_R) * R(VR_f_alpha) * sqrt(uR * uR + vR * vR) *
                      (sd * uR - cd * vR);
    const double XR = -(1.0 - R(VR_t_R)) * FN * sd;
    const double YR = -(1.0 + R(VR_a_H)) * FN * cd;
    const double NR = -(R(VR_x_R) + R(VR_a_H) * R(VR_x_H)) * L * FN * cd;

    /* wind on the apparent wind angle (ship over ground = through water + current) */
    double XW = 0.0, YW = 0.0, NW = 0.0;
    const double Uw = R(VR_wind_speed);
    if (Uw > 0.0) {
        const double rel = R(VR_wind_from) - psi;
        const double uc = cN * cpsi + cE * spsi, vc = -cN * spsi + cE * cpsi;
        const double ua = -Uw * cos(rel) - (u + uc), va = -Uw * sin(rel) - (v + vc);
        const double V2 = ua * ua + va * va, V = sqrt(V2);
        /* apparent wind angle g off the bow: cos g = -ua / V, sin g = -va / V */
        const double cg = V > 0.0 ? -ua / V : 1.0, sg = V > 0.0 ? -va / V : 0.0;
        const double q = 0.5 * R(VR_rho_air) * V2;
        XW = -q * R(VR_A_F) * R(VR_C_X_wind) * cg;
        YW = -q * R(VR_A_L) * R(VR_C_Y_wind) * sg;
        NW = -q * R(VR_A_L) * L * R(VR_C_N_wind) * 2.0 * sg * cg;
    }

    /* mean wave drift */
    double XD = 0.0, YD = 0.0, ND = 0.0;
    const double Hs = R(VR_wave_height), Tp = R(VR_wave_period);
    if (Hs > 0.0 && Tp > 0.0) {
        const double lambda = G * Tp * Tp / TWO_PI;
        const double taper = 1.0 / (1.0 + (lambda / L) * (lambda / L));
        const double F0 = R(VR_C_wave) * rho * G * Hs * Hs / 16.0 * taper;
        const double gw = R(VR_wave_from) - psi;
        XD = -F0 * R(VR_B) * cos(gw);
        YD = -F0 * L * sin(gw);
        ND = -F0 * L * L * R(VR_C_N_wave) * sin(2.0 * gw);
    }

    /* mooring (lines, anchor or an assisting tug, outside MMG): linear damping of the velocity
     * over ground with time constant mooring_time, scaled by the mooring input in [0, 1] */
    double XM = 0.0, YM = 0.0, NM = 0.0;
    const double moor = R(VR_mooring);
    if (moor > 0.0) {
        const double k = moor / R(VR_mooring_time);
        XM = -k * (s->m + s->mx) * (u + cN * cpsi + cE * spsi);
        YM = -k * (s->m + s->my) * (v - cN * spsi + cE * cpsi);
        NM = -k * (s->Iz + s->Jz) * r;
    }

    /* equations of motion about midship (MMG eq. 4) */
    const double X = XH + XP + XR + XW + XD + XM;
    const double Y = YH + YR + YW + YD + YM;
    const double N = NH + NR + NW + ND + NM;
    const double xG = R(VR_x_G);
    const double f1 = X + (s->m + s->my) * v * r + xG * s->m * r * r;
    const double f2 = Y - (s->m + s->mx) * u * r;
    const double f3 = N - xG * s->m * u * r;
    dy[3] = f1 * s->inv_m11;
    dy[4] = s->i22 * f2 + s->i23 * f3;
    dy[5] = s->i23 * f2 + s->i33 * f3;
}

static double rate_limited(double x, double target, double rate, double dt) {
    const double step = rate * dt;
    return x + clamp(target - x, -step, step);
}

static int model_do_step(Instance *m, double t, double h) {
    ModelState *s = &m->x.s;
    const int nsub = (int)ceil(h / R(VR_max_substep) - 1e-9);
    const double dt = h / (nsub > 0 ? nsub : 1);
    const double rmax = R(VR_rudder_max);
    const double d_cmd = clamp(R(VR_rudder_cmd), -rmax, rmax);
    const double n_cmd = clamp(R(VR_propeller_cmd), R(VR_propeller_min), R(VR_propeller_max));
    double y[6] = {R(VR_north), R(VR_east), s->psi, R(VR_u), R(VR_v), R(VR_r)};
    double delta = R(VR_rudder), n = R(VR_propeller);
    for (int k = 0; k < (nsub > 0 ? nsub : 1); ++k) {
        /* actuators move linearly within the sub-step; stages see the interpolated value */
        const double d1 = rate_limited(delta, d_cmd, R(VR_rudder_rate), dt);
        const double n1 = rate_limited(n, n_cmd, R(VR_propeller_rate), dt);
        const double dm = 0.5 * (delta + d1), nm = 0.5 * (n + n1);
        double k1[6], k2[6], k3[6], k4[6], yt[6];
        derivatives(m, y, delta, n, k1);
        for (int i = 0; i < 6; ++i) yt[i] = y[i] + 0.5 * dt * k1[i];
        derivatives(m, yt, dm, nm, k2);
        for (int i = 0; i < 6; ++i) yt[i] = y[i] + 0.5 * dt * k2[i];
        derivatives(m, yt, dm, nm, k3);
        for (int i = 0; i < 6; ++i) yt[i] = y[i] + dt * k3[i];
        derivatives(m, yt, d1, n1, k4);
        for (int i = 0; i < 6; ++i) y[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        delta = d1;
        n = n1;
    }
    for (int i = 0; i < 6; ++i) {
        if (!isfinite(y[i])) {
            glue_log(m, fmi2Error, "logStatusError",
                     "fmi2DoStep: ship state became non-finite at t = %g s (u = %g m/s, v = %g m/s, "
                     "r = %g rad/s); check the vessel parameters and the step size",
                     t, R(VR_u), R(VR_v), R(VR_r));
            return 1;
        }
    }
    R(VR_north) = y[0];
    R(VR_east) = y[1];
    s->psi = y[2];
    R(VR_heading) = wrap_2pi(y[2]);
    R(VR_u) = y[3];
    R(VR_v) = y[4];
    R(VR_r) = y[5];
    R(VR_rudder) = delta;
    R(VR_propeller) = n;
    return 0;
}

#include "fmi2_glue.c"
