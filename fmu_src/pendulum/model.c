/* Pendulum: the plant of eq. pend with the disturbance of eq. hit,
 * integrated in Co-Simulation by classical RK4 on equal substeps. */
#include <math.h>

#include "fmu.h"
#include "rk4.h"
#include "twist_math.h" /* tw_sin, tw_expm1: the same bits on every platform */

Status model_initialize(Instance *inst) {
    /* each parameter's own range is checked before, from the table in config.h (fmu.c) */
    V(b) = 1.0 / (V(m) * V(l) * V(l) + V(J));
    V(q) = V(q0);
    V(qd) = V(qd0);
    inst->s.data.substeps = 0.0;
    fmu_log(inst, OK, "initialized: b = 1/(m l^2 + J) = %g 1/(kg.m2)", V(b));
    return OK;
}

/* eq. pend: q'' = b (tau - fv q' - m g l sin q + A sin(w t) + d_ext) */
static double accel(const Instance *inst, double t, double q, double qd) {
    const double *v = inst->s.v;
    return v[vr_b] * (v[vr_tau] - v[vr_fv] * qd - v[vr_m] * v[vr_g] * v[vr_l] * tw_sin(q) +
                      v[vr_A] * tw_sin(v[vr_w] * t) + v[vr_d_ext]);
}

void model_calculate(Instance *inst) {
    if (inst->mode == InitializationMode) {
        V(b) = 1.0 / (V(m) * V(l) * V(l) + V(J));
        V(q) = V(q0);
        V(qd) = V(qd0);
    }
    V(omega) = V(b) * (V(A) * tw_sin(V(w) * inst->s.time) + V(d_ext)); /* eq. varphipendulum */
    V(der_q) = V(qd);
    V(der_qd) = accel(inst, inst->s.time, V(q), V(qd));
}

Status model_do_step(Instance *inst, double h) { /* tau and d_ext are held over the step */
    return rk4_step(inst, accel, h, V(max_step), &V(q), &V(qd), &inst->s.data.substeps, "q", "qd");
}

void model_get_states(const Instance *inst, double x[]) {
    x[0] = inst->s.v[vr_q];
    x[1] = inst->s.v[vr_qd];
}

void model_set_states(Instance *inst, const double x[]) {
    V(q) = x[0];
    V(qd) = x[1];
}

void model_get_derivatives(Instance *inst, double dx[]) {
    dx[0] = V(der_q);
    dx[1] = V(der_qd);
}
