/* Pendulum: the plant of eq. pend with the disturbance of eq. hit,
 * integrated in Co-Simulation by classical RK4 on equal substeps. */
#include <math.h>

#include "fmu.h"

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
    return v[vr_b] * (v[vr_tau] - v[vr_fv] * qd - v[vr_m] * v[vr_g] * v[vr_l] * sin(q) +
                      v[vr_A] * sin(v[vr_w] * t) + v[vr_d_ext]);
}

void model_calculate(Instance *inst) {
    if (inst->mode == InitializationMode) {
        V(b) = 1.0 / (V(m) * V(l) * V(l) + V(J));
        V(q) = V(q0);
        V(qd) = V(qd0);
    }
    V(omega) = V(b) * (V(A) * sin(V(w) * inst->s.time) + V(d_ext)); /* eq. varphipendulum */
    V(der_q) = V(qd);
    V(der_qd) = accel(inst, inst->s.time, V(q), V(qd));
}

Status model_do_step(Instance *inst, double h) {
    const double n = fmax(1.0, ceil(h / V(max_step) - 1e-9));
    const double dt = h / n, t0 = inst->s.time;
    double q = V(q), qd = V(qd), i;
    if (!(n <= MAX_SUBSTEPS)) { /* also never ends once i + 1 == i */
        fmu_error(inst, "a step of %g s with max_step = %g needs %g RK4 substeps, more than the %g allowed: "
                  "raise max_step or shorten the step", h, V(max_step), n, MAX_SUBSTEPS);
        return Error;
    }
    for (i = 0.0; i < n; i += 1.0) { /* tau and d_ext are held over the step */
        const double t = t0 + i * dt;
        const double k1q = qd, k1v = accel(inst, t, q, qd);
        const double k2q = qd + 0.5 * dt * k1v, k2v = accel(inst, t + 0.5 * dt, q + 0.5 * dt * k1q, k2q);
        const double k3q = qd + 0.5 * dt * k2v, k3v = accel(inst, t + 0.5 * dt, q + 0.5 * dt * k2q, k3q);
        const double k4q = qd + dt * k3v, k4v = accel(inst, t + dt, q + dt * k3q, k4q);
        q += dt / 6.0 * (k1q + 2.0 * k2q + 2.0 * k3q + k4q);
        qd += dt / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v);
    }
    if (!isfinite(q) || !isfinite(qd)) {
        fmu_error(inst, "the state became non-finite (q = %g, qd = %g) in the step from t = %g", q, qd, t0);
        return Error;
    }
    V(q) = q;
    V(qd) = qd;
    inst->s.data.substeps += n;
    return OK;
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
