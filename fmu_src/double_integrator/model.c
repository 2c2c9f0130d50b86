/* DoubleIntegrator: the paper's closed loop in error coordinates, eq. CLu,
 *   x1' = x2,  x2' = u + omega,  omega = w(t, x1, x2) + d_ext,
 * with the built-in disturbance w chosen by `disturbance` (codes in config.h)
 * and bounded by |w| <= N (eq. disturbound). Co-Simulation integrates it by
 * classical RK4 on equal substeps, u and d_ext held over the step; a feedback
 * disturbance is evaluated at every RK4 stage, as the discontinuous right-hand
 * side it is. Model Exchange gives the same right-hand side (no event
 * indicators: the importer's solver meets the switches as it meets u's). */
#include <math.h>

#include "fmu.h"
#include "rk4.h"
#include "twist_math.h" /* tw_sin, tw_expm1: the same bits on every platform */

/* The code held by `disturbance`, or -1 if it is not one of the codes. */
static int kind_of(double code) {
    return (code >= 0.0 && code < (double)DIST_KINDS && code == floor(code)) ? (int)code : -1;
}

Status model_initialize(Instance *inst) {
    const double N = V(N);
    const int kind = kind_of(V(disturbance));
    REQUIRE(kind >= 0, "disturbance must be one of the codes 0, 1, ..., %d (see its description), got %g",
            DIST_KINDS - 1, V(disturbance));
    /* only the chosen kind's parameters can make |w| exceed N */
    if (kind == DIST_CONSTANT)
        REQUIRE(fabs(V(w_const)) <= N, "w_const must satisfy |w_const| <= N = %g (eq. disturbound), got %g", N,
                V(w_const));
    if (kind == DIST_SINE)
        REQUIRE(fabs(V(A)) <= N, "A must satisfy |A| <= N = %g (eq. disturbound), got %g", N, V(A));
    if (kind == DIST_CURVES) {
        REQUIRE(fabs(V(w_out_first)) <= N, "w_out_first must satisfy |w_out_first| <= N = %g (eq. disturbound), got %g",
                N, V(w_out_first));
        REQUIRE(fabs(V(w_out_second)) <= N,
                "w_out_second must satisfy |w_out_second| <= N = %g (eq. disturbound), got %g", N, V(w_out_second));
        REQUIRE(fabs(V(w_ret_first)) <= N, "w_ret_first must satisfy |w_ret_first| <= N = %g (eq. disturbound), got %g",
                N, V(w_ret_first));
        REQUIRE(fabs(V(w_ret_second)) <= N,
                "w_ret_second must satisfy |w_ret_second| <= N = %g (eq. disturbound), got %g", N, V(w_ret_second));
    }
    inst->s.data.kind = kind;
    V(x1) = V(x1_0);
    V(x2) = V(x2_0);
    inst->s.data.substeps = 0.0;
    return OK;
}

/* The quadrant of (x1, x2), 0..3 for Q1 (x1 > 0, x2 > 0), Q2, Q3, Q4 (x1 > 0, x2 < 0),
 * by the convention of analysis/worst_case.settle: an axis belongs to the quadrant that
 * the twisting motion (clockwise) enters there. x1 = 0 lies in Q1 or Q3 by the sign of
 * x2 (signbit, so -0 goes to Q3); x2 = 0 with x1 != 0 lies in Q4 (x1 > 0) or Q2 (x1 < 0). */
static int quadrant(double x1, double x2) {
    if (x1 > 0.0) return x2 > 0.0 ? 0 : 3;
    if (x1 < 0.0) return x2 < 0.0 ? 2 : 1;
    return signbit(x2) ? 2 : 0;
}

/* sign(x1) and sign(x2) of each quadrant: the feedback kinds never give w = 0 */
static const double SIGN_X1[4] = {1.0, -1.0, -1.0, 1.0};
static const double SIGN_X2[4] = {1.0, 1.0, -1.0, -1.0};

/* The built-in disturbance w at time t and state (x1, x2); |w| <= N. */
static double disturbance(const Instance *inst, double t, double x1, double x2) {
    const double *v = inst->s.v;
    const int kind = inst->s.data.kind;
    int q, out, first;
    double lam, w;
    switch (kind) {
    case DIST_NONE: return 0.0;
    case DIST_CONSTANT: return v[vr_w_const];
    case DIST_SINE: return v[vr_A] * tw_sin(v[vr_w] * t + v[vr_phase]);
    default: break;
    }
    q = quadrant(x1, x2);
    switch (kind) {
    case DIST_N_SIGN_X2: return v[vr_N] * SIGN_X2[q];
    case DIST_MINUS_N_SIGN_X2: return -v[vr_N] * SIGN_X2[q];
    case DIST_N_SIGN_X1: return v[vr_N] * SIGN_X1[q];
    case DIST_MINUS_N_SIGN_X1: return -v[vr_N] * SIGN_X1[q];
    case DIST_N_SIGN_X1X2: return v[vr_N] * SIGN_X1[q] * SIGN_X2[q];
    case DIST_MINUS_N_SIGN_X1X2: return -v[vr_N] * SIGN_X1[q] * SIGN_X2[q];
    case DIST_CURVES:
        /* worst_case.symmetric_policy: Q1 = (lam_out, w_out_first, w_out_second),
         * Q4 = (lam_ret, w_ret_first, w_ret_second), Q3 and Q2 negated. The motion
         * leaves the axis x1 = 0 in Q1, Q3 (|x1|/x2^2 grows) and returns to it in
         * Q2, Q4 (it falls); "first" holds until the curve is crossed. */
        out = q == 0 || q == 2;
        lam = out ? v[vr_lam_out] : v[vr_lam_ret];
        first = out ? fabs(x1) < lam * x2 * x2 : fabs(x1) > lam * x2 * x2;
        if (out)
            w = first ? v[vr_w_out_first] : v[vr_w_out_second];
        else
            w = first ? v[vr_w_ret_first] : v[vr_w_ret_second];
        return (q == 0 || q == 3) ? w : -w;
    default: return 0.0;
    }
}

/* eq. CLu: x2' = u + w + d_ext */
static double accel(const Instance *inst, double t, double x1, double x2) {
    return inst->s.v[vr_u] + disturbance(inst, t, x1, x2) + inst->s.v[vr_d_ext];
}

void model_calculate(Instance *inst) {
    if (inst->mode == InitializationMode) {
        const int kind = kind_of(V(disturbance));
        inst->s.data.kind = kind < 0 ? DIST_NONE : kind; /* checked on leaving initialization */
        V(x1) = V(x1_0);
        V(x2) = V(x2_0);
    }
    V(omega) = disturbance(inst, inst->s.time, V(x1), V(x2)) + V(d_ext);
    V(der_x1) = V(x2);
    V(der_x2) = V(u) + V(omega);
}

Status model_do_step(Instance *inst, double h) { /* u and d_ext are held over the step */
    return rk4_step(inst, accel, h, V(max_step), &V(x1), &V(x2), &inst->s.data.substeps, "x1", "x2");
}

void model_get_states(const Instance *inst, double x[]) {
    x[0] = inst->s.v[vr_x1];
    x[1] = inst->s.v[vr_x2];
}

void model_set_states(Instance *inst, const double x[]) {
    V(x1) = x[0];
    V(x2) = x[1];
}

void model_get_derivatives(Instance *inst, double dx[]) {
    dx[0] = V(der_x1);
    dx[1] = V(der_x2);
}
