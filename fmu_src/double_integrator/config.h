/* DoubleIntegrator: identity and variable table (see fmu_src/common/fmu.h). */
#ifndef CONFIG_H
#define CONFIG_H

#include "paper_defaults.h" /* the paper's example, generated from analysis/paper.py */

#define MODEL_NAME "DoubleIntegrator"
#define MODEL_IDENTIFIER DoubleIntegrator
#define MODEL_DESCRIPTION "Double integrator x1' = x2, x2' = u + omega (the closed loop in error coordinates, eq. CLu), with omega = w + d_ext and a built-in disturbance w chosen by the parameter disturbance and bounded by |w| <= N (the disturbance bound, eq. disturbound)"
#define MODEL_HAS_ME 1
#define N_STATES 2
#define DEFAULT_STOP_TIME 2.0
#define DEFAULT_STEP_SIZE 1e-3

/* The codes of the parameter `disturbance` (a Real holding a whole number, so
 * that every FMI 2 and FMI 3 importer can set it like any other parameter).
 * The feedback kinds are the policies of analysis/worst_case.py. */
enum {
    DIST_NONE = 0,          /* w = 0 */
    DIST_CONSTANT = 1,      /* w = w_const */
    DIST_SINE = 2,          /* w = A sin(w t + phase) */
    DIST_N_SIGN_X2 = 3,     /* w = N sign(x2) */
    DIST_MINUS_N_SIGN_X2 = 4,
    DIST_N_SIGN_X1 = 5,     /* w = N sign(x1) */
    DIST_MINUS_N_SIGN_X1 = 6,
    DIST_N_SIGN_X1X2 = 7,   /* w = N sign(x1 x2) */
    DIST_MINUS_N_SIGN_X1X2 = 8,
    DIST_CURVES = 9,        /* switching curves, worst_case.symmetric_policy */
    DIST_KINDS
};

typedef struct {
    int kind;        /* the disturbance code in use */
    double substeps; /* internal RK4 steps taken (Co-Simulation), for diagnostics */
} ModelData;

/*  X(id, type, causality, variability, start, unit, min, max, strict, deps, derivative_of, description) */
#define MODEL_VARIABLES(X) \
    X(u,      Real, input,  continuous, 0.0, "rad/s2", -INF, INF, CLOSED, "", "", "Control input u (connect TwistingController.u, the twisting law, eq. u2def)") \
    X(d_ext,  Real, input,  continuous, 0.0, "rad/s2", -INF, INF, CLOSED, "", "", "External disturbance, added as given to the built-in disturbance w (not bounded by N)") \
    X(x1,     Real, output, continuous, PAPER_q0, "rad", -INF, INF, CLOSED,   "x1", "", "Position error x1 (continuous state)") \
    X(x2,     Real, output, continuous, PAPER_qd0, "rad/s", -INF, INF, CLOSED, "x2", "", "Velocity error x2 = dx1/dt (continuous state)") \
    X(omega,  Real, output, continuous, 0.0, "rad/s2", -INF, INF, CLOSED, "time x1 x2 d_ext", "", "Disturbance applied, omega = w + d_ext: the built-in w plus the input d_ext (the closed loop in error coordinates, eq. CLu)") \
    X(der_x1, Real, local,  continuous, 0.0, "rad/s", -INF, INF, CLOSED,  "x2", "x1", "Derivative of x1") \
    X(der_x2, Real, local,  continuous, 0.0, "rad/s2", -INF, INF, CLOSED, "time x1 x2 u d_ext", "x2", "Derivative of x2, u + omega (the closed loop in error coordinates, eq. CLu)") \
    X(x1_0,   Real, parameter, fixed, PAPER_q0, "rad", -INF, INF, CLOSED, "", "", "Initial position error x1(0)") \
    X(x2_0,   Real, parameter, fixed, PAPER_qd0, "rad/s", -INF, INF, CLOSED, "", "", "Initial velocity error x2(0)") \
    X(N,      Real, parameter, fixed, PAPER_N, "rad/s2", 0.0, INF, CLOSED, "", "", "Bound N on the built-in disturbance, |w| <= N (the disturbance bound, eq. disturbound); a setting that could let |w| exceed N is an Error") \
    X(disturbance, Real, parameter, fixed, 0, "1", -INF, INF, CLOSED, "", "", "Disturbance code: 0 none; 1 constant w_const; 2 A sin(w t + phase); 3 N sign(x2); 4 -N sign(x2); 5 N sign(x1); 6 -N sign(x1); 7 N sign(x1 x2); 8 -N sign(x1 x2); 9 switching curves (analysis.worst_case.symmetric_policy). Codes 3-9 take the signs of the quadrant, an axis belonging to the quadrant the twisting motion enters") \
    X(w_const, Real, parameter, fixed, PAPER_N, "rad/s2", -INF, INF, CLOSED, "", "", "Constant disturbance w = w_const (disturbance = 1), |w_const| <= N") \
    X(A,      Real, parameter, fixed, PAPER_N, "rad/s2", -INF, INF, CLOSED, "", "", "Amplitude A of the disturbance A sin(w t + phase) (disturbance = 2), |A| <= N") \
    X(w,      Real, parameter, fixed, PAPER_w, "rad/s", -INF, INF, CLOSED, "", "", "Angular frequency w of the disturbance A sin(w t + phase) (disturbance = 2), as in the pendulum's disturbance d(t), eq. hit") \
    X(phase,  Real, parameter, fixed, 0.0, "rad", -INF, INF, CLOSED, "", "", "Phase of the disturbance A sin(w t + phase) (disturbance = 2)") \
    X(lam_out, Real, parameter, fixed, 0.0, "s2/rad", 0.0, INF, CLOSED, "", "", "Switching curve |x1| = lam_out x2^2 in Q1 and Q3 (disturbance = 9), >= 0") \
    X(w_out_first, Real, parameter, fixed, 0.0, "rad/s2", -INF, INF, CLOSED, "", "", "w in Q1 before the curve lam_out (|x1| < lam_out x2^2); negated in Q3 (disturbance = 9)") \
    X(w_out_second, Real, parameter, fixed, 0.0, "rad/s2", -INF, INF, CLOSED, "", "", "w in Q1 past the curve lam_out; negated in Q3 (disturbance = 9)") \
    X(lam_ret, Real, parameter, fixed, 0.0, "s2/rad", 0.0, INF, CLOSED, "", "", "Switching curve |x1| = lam_ret x2^2 in Q4 and Q2 (disturbance = 9), >= 0") \
    X(w_ret_first, Real, parameter, fixed, 0.0, "rad/s2", -INF, INF, CLOSED, "", "", "w in Q4 before the curve lam_ret (|x1| > lam_ret x2^2); negated in Q2 (disturbance = 9)") \
    X(w_ret_second, Real, parameter, fixed, 0.0, "rad/s2", -INF, INF, CLOSED, "", "", "w in Q4 past the curve lam_ret; negated in Q2 (disturbance = 9)") \
    X(max_step, Real, parameter, fixed, 1e-4, "s", 0.0, INF, OPEN_MIN, "", "", "Largest internal RK4 step in Co-Simulation; each communication step is split into equal substeps")

#endif
