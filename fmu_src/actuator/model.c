/* Actuator: a first-order lag T_a y' = u_c - y behind a quantized, saturated
 * command u_c = sat_{u_max}(q round(u_in / q)) (quantization first, so that the
 * saturation bounds what reaches the lag: |u_c| <= u_max).
 *
 * Co-Simulation holds u_in over the step, so u_c is constant there and the lag
 * has the exact solution x(t + h) = u_c + (x(t) - u_c) exp(-h/T_a): no substeps,
 * no max_step, no stability limit on h, and no truncation error, where RK4 would
 * be approximate and unstable for h > 2.78 T_a. Model Exchange gives
 * x' = (u_c - x)/T_a. T_a = 0 is a pure pass-through, y = u_c. */
#include <math.h>

#include "fmu.h"
#include "twist_math.h" /* tw_sin, tw_expm1: the same bits on every platform */

Status model_initialize(Instance *inst) {
    REQUIRE(V(u_max) == 0.0 || fabs(V(y0)) <= V(u_max),
            "y0 must satisfy |y0| <= u_max = %g (the saturated lag cannot start outside it), got %g", V(u_max),
            V(y0));
    V(x) = V(y0);
    return OK;
}

/* The command that reaches the lag: quantized, then saturated. */
static double command(const Instance *inst) {
    const double *v = inst->s.v;
    double u = v[vr_u_in];
    if (v[vr_quantum] > 0.0) {
        const double k = round(u / v[vr_quantum]); /* half away from zero */
        if (isfinite(k)) u = v[vr_quantum] * k;   /* a step below the resolution of u changes nothing */
    }
    if (v[vr_u_max] > 0.0) u = fmin(fmax(u, -v[vr_u_max]), v[vr_u_max]);
    return u;
}

void model_calculate(Instance *inst) {
    const double uc = command(inst);
    if (inst->mode == InitializationMode) V(x) = V(y0);
    if (V(T_a) > 0.0) {
        V(y) = V(x);
        V(der_x) = (uc - V(x)) / V(T_a);
    } else {
        V(y) = uc;
        V(der_x) = 0.0;
    }
}

Status model_do_step(Instance *inst, double h) {
    if (V(T_a) > 0.0) {
        const double uc = command(inst);
        V(x) += (uc - V(x)) * -tw_expm1(-h / V(T_a)); /* the exact step of the lag, u_c held */
    }
    return OK;
}

void model_get_states(const Instance *inst, double x[]) { x[0] = inst->s.v[vr_x]; }

void model_set_states(Instance *inst, const double x[]) { V(x) = x[0]; }

void model_get_derivatives(Instance *inst, double dx[]) { dx[0] = V(der_x); }
