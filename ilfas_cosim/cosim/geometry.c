/* Geometry kernels of the decision step: hull outlines, point-in-area tests, LiDAR ray
 * casting and the nearest tracked ships' relative kinematics.
 *
 * Same mathematics as the numpy references in geometry.py, sensors.py and world.py (the
 * tests hold them equal); in C because a nine-ship decision step is otherwise a few hundred
 * tiny numpy calls. Poses are rows (north, east, heading, ...) `stride` doubles apart, so
 * the execution's (N, 8) state array is read in place. Edges are (n0, e0, n1, e1), NED.
 */
#include <math.h>
#include <stddef.h>

/* Midship and the four hull corners (bow-stbd, bow-port, stern-port, stern-stbd) of every
 * ship: points[(i * 5 + c) * 2 + {0, 1}]; body_x/body_y are (n, 5) body-frame offsets.
 * outlines[i * 16 + 4 * edge + {0..3}] are the four hull edges corner c -> c + 1.
 * velocity[2 i + {0, 1}]: over ground, north and east = the body velocity through the water
 * (pose rows: north, east, heading, u, v) rotated, plus the current. */
void ilfas_hull_points(int n, const double *pose, int stride, const double *body_x,
                       const double *body_y, double current_north, double current_east,
                       double *points, double *outlines, double *velocity) {
    for (int i = 0; i < n; ++i) {
        const double *p = pose + (size_t)i * stride;
        double c = cos(p[2]), s = sin(p[2]);
        velocity[2 * i] = p[3] * c - p[4] * s + current_north;
        velocity[2 * i + 1] = p[3] * s + p[4] * c + current_east;
        double *q = points + (size_t)i * 10;
        for (int k = 0; k < 5; ++k) {
            double x = body_x[i * 5 + k], y = body_y[i * 5 + k];
            q[2 * k] = p[0] + x * c - y * s;
            q[2 * k + 1] = p[1] + x * s + y * c;
        }
        double *o = outlines + (size_t)i * 16;
        for (int k = 0; k < 4; ++k) {
            int a = 1 + k, b = 1 + (k + 1) % 4;
            o[4 * k] = q[2 * a];
            o[4 * k + 1] = q[2 * a + 1];
            o[4 * k + 2] = q[2 * b];
            o[4 * k + 3] = q[2 * b + 1];
        }
    }
}

/* inside[p * n_areas + a] = 1 when point p = (points[2p], points[2p + 1]) lies in area a
 * (even-odd rule); area a owns edges starts[a] .. starts[a + 1] - 1. */
void ilfas_locate(int n_points, const double *points, int n_areas, const int *starts,
                  const double *edges, unsigned char *inside) {
    for (int p = 0; p < n_points; ++p) {
        double pn = points[2 * p], pe = points[2 * p + 1];
        for (int a = 0; a < n_areas; ++a) {
            int odd = 0;
            for (int g = starts[a]; g < starts[a + 1]; ++g) {
                const double *e = edges + 4 * (size_t)g;
                if ((e[0] > pn) != (e[2] > pn)) {
                    double e_at = e[1] + (pn - e[0]) * (e[3] - e[1]) / (e[2] - e[0]);
                    if (pe < e_at) odd ^= 1;
                }
            }
            inside[(size_t)p * n_areas + a] = (unsigned char)odd;
        }
    }
}

/* Nearest hit of ray p + t d on edge a + s (b - a), or `best` when it misses or is farther. */
static double ray_edge(double pn, double pe, double dn, double de, const double *g,
                       double best) {
    double en = g[2] - g[0], ee = g[3] - g[1];
    double denom = dn * ee - de * en;
    if (denom == 0.0) return best;
    double qn = g[0] - pn, qe = g[1] - pe;
    double t = (qn * ee - qe * en) / denom;
    double s = (qn * de - qe * dn) / denom;
    return (t >= 0.0 && s >= 0.0 && s <= 1.0 && t < best) ? t : best;
}

static int near_box(double pn, double pe, const double *g, double r) {
    double lo_n = (g[0] < g[2] ? g[0] : g[2]) - r, hi_n = (g[0] > g[2] ? g[0] : g[2]) + r;
    double lo_e = (g[1] < g[3] ? g[1] : g[3]) - r, hi_e = (g[1] > g[3] ? g[1] : g[3]) + r;
    return pn >= lo_n && pn <= hi_n && pe >= lo_e && pe <= hi_e;
}

/* ranges[i * rays + k] for ship i, beam k at heading + angles[k]. Static edges: n_static;
 * ship edges: k_ship per ship (ship i's own edges are skipped). dn, de: scratch of `rays`. */
void ilfas_lidar(int n, const double *pose, int stride, int rays, const double *angles,
                 double max_range, int n_static, const double *static_edges, int k_ship,
                 const double *ship_edges, double *ranges, double *dn, double *de) {
    for (int i = 0; i < n; ++i) {
        const double *p = pose + (size_t)i * stride;
        double pn = p[0], pe = p[1];
        double *out = ranges + (size_t)i * rays;
        for (int k = 0; k < rays; ++k) {
            out[k] = max_range;
            dn[k] = cos(p[2] + angles[k]);
            de[k] = sin(p[2] + angles[k]);
        }
        for (int g = 0; g < n_static + n * k_ship; ++g) {
            const double *edge;
            if (g < n_static) {
                edge = static_edges + 4 * (size_t)g;
            } else {
                if ((g - n_static) / k_ship == i) continue;
                edge = ship_edges + 4 * (size_t)(g - n_static);
            }
            if (!near_box(pn, pe, edge, max_range)) continue;
            for (int k = 0; k < rays; ++k) out[k] = ray_edge(pn, pe, dn[k], de[k], edge, out[k]);
        }
    }
}

/* The k nearest tracked ships of every observer, nearest first (ties by index), as float32
 * rows of 7 features at out[i * out_stride + 7 s + f]:
 *   body x [km], body y [km], relative body vx, vy [m/s], CPA [km], min(TCPA, 3600) / 100,
 *   present (1). Observer i: pose row (north, east, heading), velocity over ground
 *   vel[2 i], vel[2 i + 1]; tracks[4 j ..] = (north, east, v_north, v_east) estimates.
 * Slots beyond the other ships are left untouched. scratch: n doubles, order: n ints. */
void ilfas_nearest_tracks(int n, const double *pose, int stride, const double *vel,
                          const double *tracks, int k, float *out, int out_stride,
                          double *scratch, int *order) {
    int slots = k < n - 1 ? k : n - 1;
    for (int i = 0; i < n; ++i) {
        const double *p = pose + (size_t)i * stride;
        int m = 0;
        for (int j = 0; j < n; ++j) {
            if (j == i) continue;
            double dn = tracks[4 * j] - p[0], de = tracks[4 * j + 1] - p[1];
            scratch[m] = dn * dn + de * de;
            order[m++] = j;
        }
        for (int s = 0; s < slots; ++s) { /* partial selection sort: the k smallest, in order */
            int best = s;
            for (int q = s + 1; q < m; ++q)
                if (scratch[q] < scratch[best] ||
                    (scratch[q] == scratch[best] && order[q] < order[best])) best = q;
            double td = scratch[s]; scratch[s] = scratch[best]; scratch[best] = td;
            int ti = order[s]; order[s] = order[best]; order[best] = ti;
        }
        double c = cos(p[2]), sn = sin(p[2]);
        float *row = out + (size_t)i * out_stride;
        for (int s = 0; s < slots; ++s) {
            const double *t = tracks + 4 * order[s];
            double rn = t[0] - p[0], re = t[1] - p[1];
            double rvn = t[2] - vel[2 * i], rve = t[3] - vel[2 * i + 1];
            double vv = rvn * rvn + rve * rve;
            double tcpa = vv > 1e-9 ? -(rn * rvn + re * rve) / vv : 0.0;
            if (tcpa < 0.0) tcpa = 0.0;
            double cn = rn + rvn * tcpa, ce = re + rve * tcpa;
            float *f = row + 7 * s;
            f[0] = (float)((rn * c + re * sn) / 1000.0);
            f[1] = (float)((re * c - rn * sn) / 1000.0);
            f[2] = (float)(rvn * c + rve * sn);
            f[3] = (float)(rve * c - rvn * sn);
            f[4] = (float)(sqrt(cn * cn + ce * ce) / 1000.0);
            f[5] = (float)((tcpa < 3600.0 ? tcpa : 3600.0) / 100.0);
            f[6] = 1.0f;
        }
    }
}
