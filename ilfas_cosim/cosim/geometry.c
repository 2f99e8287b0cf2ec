/* Geometry kernels of the decision step: LiDAR ray casting and point-in-area tests.
 *
 * Same mathematics as the numpy reference in sensors.py / world.py (the tests keep them
 * equal); in C because a decision step of nine ships is a few hundred tiny numpy calls
 * otherwise. Edges are (n0, e0, n1, e1) in metres, NED.
 */
#include <math.h>
#include <stddef.h>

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

/* ranges[i * rays + k] for ship i, beam k at heading[i] + angle[k]. Static edges: n_static;
 * ship edges: k_ship per ship (ship i's own edges are skipped). */
void ilfas_lidar(int n, const double *north, const double *east, const double *heading,
                 int rays, const double *angles, double max_range,
                 int n_static, const double *static_edges, int k_ship,
                 const double *ship_edges, double *ranges, double *dn, double *de) {
    /* dn, de: caller-provided scratch of `rays` doubles (beam directions) */
    for (int i = 0; i < n; ++i) {
        double *out = ranges + (size_t)i * rays;
        for (int k = 0; k < rays; ++k) out[k] = max_range;
        double pn = north[i], pe = east[i];
        for (int k = 0; k < rays; ++k) {
            dn[k] = cos(heading[i] + angles[k]);
            de[k] = sin(heading[i] + angles[k]);
        }
        for (int g = 0; g < n_static + n * k_ship; ++g) {
            const double *edge;
            if (g < n_static) {
                edge = static_edges + 4 * (size_t)g;
            } else {
                int j = (g - n_static) / k_ship;
                if (j == i) continue;
                edge = ship_edges + 4 * (size_t)(g - n_static);
            }
            if (!near_box(pn, pe, edge, max_range)) continue;
            for (int k = 0; k < rays; ++k) out[k] = ray_edge(pn, pe, dn[k], de[k], edge, out[k]);
        }
    }
}

/* inside[p * n_areas + a] = 1 when point p lies in area a (even-odd rule); area a owns edges
 * starts[a] .. starts[a + 1] - 1. */
void ilfas_locate(int n_points, const double *north, const double *east, int n_areas,
                  const int *starts, const double *edges, unsigned char *inside) {
    for (int p = 0; p < n_points; ++p) {
        double pn = north[p], pe = east[p];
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
