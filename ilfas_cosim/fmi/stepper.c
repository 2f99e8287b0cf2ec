/* The co-simulation step of many FMU instances in one call (ilfas-cosim's algorithm kernel).
 *
 * Python resolves every instance's fmi2SetReal / fmi2DoStep / fmi2GetReal pointers and value
 * references once; each communication step is then one ctypes call instead of three per
 * instance. Semantics are those of a fixed-step Jacobi master (as libcosim's fixed_step_algorithm):
 *   1. every route copies an output value at time t into an input buffer;
 *   2. every instance: set its inputs, step t -> t + h, read its outputs.
 * Works for any FMI 2.0 Co-Simulation FMU: only standard functions are called.
 */
#include <stddef.h>

typedef int (*set_real_fn)(void *, const unsigned *, size_t, const double *);
typedef int (*get_real_fn)(void *, const unsigned *, size_t, double *);
typedef int (*do_step_fn)(void *, double, double, int);

typedef struct {
    void *component;
    set_real_fn set_real;
    do_step_fn do_step;
    get_real_fn get_real;
    const unsigned *in_vr;
    size_t n_in;
    double *in_buf;
    const unsigned *out_vr;
    size_t n_out;
    double *out_buf;
} Slot;

typedef struct { /* in_buf[dst_slot][dst_index] = out_buf[src_slot][src_index] */
    int src_slot, src_index, dst_slot, dst_index;
} Route;

/* Returns 0, or 1 + index of the failed slot with *failed_fn = 0 set, 1 step, 2 get and
 * *status the FMI status. */
int ilfas_step(Slot *slots, int n_slots, const Route *routes, int n_routes, double t, double h,
               int *failed_fn, int *status) {
    for (int k = 0; k < n_routes; ++k) {
        const Route *r = &routes[k];
        slots[r->dst_slot].in_buf[r->dst_index] = slots[r->src_slot].out_buf[r->src_index];
    }
    for (int i = 0; i < n_slots; ++i) {
        Slot *s = &slots[i];
        int st;
        if (s->n_in && (st = s->set_real(s->component, s->in_vr, s->n_in, s->in_buf)) > 1) {
            *failed_fn = 0; *status = st; return 1 + i;
        }
        if ((st = s->do_step(s->component, t, h, 1)) > 1) {
            *failed_fn = 1; *status = st; return 1 + i;
        }
        if (s->n_out && (st = s->get_real(s->component, s->out_vr, s->n_out, s->out_buf)) > 1) {
            *failed_fn = 2; *status = st; return 1 + i;
        }
    }
    return 0;
}

/* n steps without routes changing (benchmarks, fast-forward); stops at the first error. */
int ilfas_run(Slot *slots, int n_slots, const Route *routes, int n_routes, double t, double h,
              int n, int *failed_fn, int *status, int *steps_done) {
    for (int k = 0; k < n; ++k) {
        int rc = ilfas_step(slots, n_slots, routes, n_routes, t, h, failed_fn, status);
        if (rc) { *steps_done = k; return rc; }
        t += h; /* accumulated exactly as ModelInstance.do_step does */
    }
    *steps_done = n;
    return 0;
}

/* Several independent co-simulations (the episodes of a vector environment), each a group of
 * slots and routes at its own time, stepped n times in one call: group g runs its n steps
 * as ilfas_run would, then group g + 1. Returns 0, or 1 + index of the failed group with
 * *failed_slot its ilfas_step code and *steps_done the steps that group finished. */
typedef struct {
    Slot *slots;
    int n_slots;
    const Route *routes;
    int n_routes;
    double t; /* in: the group's time; out: its time after the steps done */
} Group;

int ilfas_run_groups(Group *groups, int n_groups, double h, int n, int *failed_fn,
                     int *status, int *failed_slot, int *steps_done) {
    for (int g = 0; g < n_groups; ++g) {
        Group *G = &groups[g];
        for (int k = 0; k < n; ++k) {
            int rc = ilfas_step(G->slots, G->n_slots, G->routes, G->n_routes, G->t, h,
                                failed_fn, status);
            if (rc) { *failed_slot = rc; *steps_done = k; return 1 + g; }
            G->t += h;
        }
    }
    *steps_done = n;
    return 0;
}
