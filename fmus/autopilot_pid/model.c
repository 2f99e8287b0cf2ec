/* PID autopilot (see model.toml): stateless, so doStep only re-evaluates the control law. */
#include "model_vars.h"
typedef struct { int unused; } ModelState;
#include "fmi2_glue.h"

static const char *model_check(Instance *m) {
    if (R(VR_propeller_min) > R(VR_propeller_max)) return "propeller_min > propeller_max";
    return NULL;
}

static double clip(double x, double lo, double hi) { return x < lo ? lo : (x > hi ? hi : x); }

static void control(Instance *m) {
    const double pi = 3.141592653589793;
    double err = fmod(R(VR_target_heading) - R(VR_heading) + pi, 2 * pi);
    if (err < 0) err += 2 * pi;
    err -= pi; /* heading error wrapped to [-pi, pi) */
    double kp = R(VR_heading_gain);
    R(VR_rudder_cmd) = clip(kp * (err - R(VR_derivative_time) * R(VR_r)),
                            -R(VR_rudder_max), R(VR_rudder_max));
    double target = R(VR_target_speed);
    double excess = target - R(VR_u);
    double gain = excess < 0.0 ? R(VR_brake_gain) : R(VR_speed_gain);
    double n = R(VR_revs_per_speed) * target + gain * excess;
    /* stopping: astern thrust ~ n^2 ~ u^2 would only fade the speed away like 1 / t, so hold
     * at least dead-slow astern until the ship is all but stopped */
    if (target <= 0.0 && R(VR_u) > R(VR_stop_speed) && n > -R(VR_dead_slow)) n = -R(VR_dead_slow);
    R(VR_propeller_cmd) = clip(n, R(VR_propeller_min), R(VR_propeller_max));
}

static void model_initialize(Instance *m) { control(m); }
static int model_do_step(Instance *m, double t, double h) {
    (void)t; (void)h;
    control(m);
    return 0;
}

#include "fmi2_glue.c"
