/* TwistingController: identity and variable table (see fmu_src/common/fmu.h). */
#ifndef CONFIG_H
#define CONFIG_H

#include "paper_defaults.h" /* the paper's example, generated from analysis/paper.py */
#include "table1.h"

#define MODEL_NAME "TwistingController"
#define MODEL_IDENTIFIER TwistingController
#define MODEL_DESCRIPTION "Twisting sliding-mode controller u = -mu2 sign(x1) - mu1 sign(x2) (the twisting law, eq. u2def) with the pendulum's friction/gravity compensation (the compensating torque, eq. tau) and gain tuning by Theorem 1 (its gain conditions, eqs. C1-C2)"
#define MODEL_HAS_ME 0
#define N_STATES 0
#define DEFAULT_STOP_TIME 2.0
#define DEFAULT_STEP_SIZE 1e-3

typedef struct {
    double t0;       /* start time: sample instants are t0 + k sample_period */
    double k_last;   /* index of the last sample taken */
    int open;        /* the current time is a sample instant: outputs follow the inputs */
} ModelData;

/*  X(id, type, causality, variability, start, unit, min, max, strict, deps, derivative_of, description) */
#define MODEL_VARIABLES(X) \
    X(q,      Real, input,  continuous, 0.0, "rad", -INF, INF, CLOSED,    "",      "", "Measured angular position q") \
    X(qd,     Real, input,  continuous, 0.0, "rad/s", -INF, INF, CLOSED,  "",      "", "Measured angular velocity dq/dt") \
    X(x1,     Real, output, continuous, 0.0, "rad", -INF, INF, CLOSED,    "q",     "", "Position error x1 = q - r (sampled)") \
    X(x2,     Real, output, continuous, 0.0, "rad/s", -INF, INF, CLOSED,  "qd",    "", "Velocity error x2 = dq/dt (sampled)") \
    X(u,      Real, output, continuous, 0.0, "rad/s2", -INF, INF, CLOSED, "q qd",  "", "Twisting law u = -mu2 sign(x1) - mu1 sign(x2), sign(0) = 0 (the twisting law, eq. u2def); with compensate = false, the output to connect to a double integrator") \
    X(tau,    Real, output, continuous, 0.0, "N.m", -INF, INF, CLOSED,    "q qd",  "", "Torque for the plant, u/b + fv x2 + m g l sin(x1 + r) (the pendulum's compensating torque, eq. tau); u/b only if compensate = false (b: the parameter b, or the pendulum's 1/(m l^2 + J) when it is 0)") \
    X(V,      Real, output, continuous, 0.0, "rad2/s2", -INF, INF, CLOSED,"q qd",  "", "Lyapunov function V = mu2 |x1| + x2^2/2 (the Lyapunov function, eq. LyapTwisting)") \
    X(r,      Real, parameter, tunable, PAPER_r, "rad", -INF, INF, CLOSED, "", "", "Reference position r") \
    X(mu1,    Real, parameter, fixed, PAPER_mu1, "rad/s2", 0.0, INF, OPEN_MIN, "", "", "Gain mu1 on sign(x2), used when tune = false") \
    X(mu2,    Real, parameter, fixed, PAPER_mu2, "rad/s2", 0.0, INF, OPEN_MIN, "", "", "Gain mu2 on sign(x1), used when tune = false") \
    X(tune,   Boolean, parameter, fixed, 0, "", -INF, INF, CLOSED, "", "", "Compute mu1, mu2 from R, beta, rho, delta, N, Ts, margin with Theorem 1 (its gain conditions, eqs. C1-C2)") \
    X(R,      Real, parameter, fixed, PAPER_R, "rad2/s2", 0.0, INF, OPEN_MIN, "", "", "Size of the initial domain G_R = {V <= R} (the initial domain, eq. G1def)") \
    X(beta,   Real, parameter, fixed, PAPER_beta, "1", 1.0, INF, OPEN_MIN, "", "", "Tuning variable beta > 1 (the tuning conditions, eq. Rbeta)") \
    X(rho,    Real, parameter, fixed, PAPER_rho, "1", 0.0, 1.0, OPEN, "", "", "Tuning variable rho in (0, 1) (the tuning conditions, eq. Rbeta)") \
    X(delta,  Real, parameter, fixed, PAPER_delta, "1", 0.0, INF, OPEN_MIN, "", "", "Tuning variable delta > sqrt(2R)(beta+1)/(beta-1) (the tuning conditions, eq. Rbeta), kept as given when tune = true") \
    X(N,      Real, parameter, fixed, PAPER_N, "rad/s2", 0.0, INF, CLOSED, "", "", "Disturbance bound |w| <= N (the disturbance bound, eq. disturbound)") \
    X(Ts,     Real, parameter, fixed, PAPER_Ts, "s", 0.0, INF, OPEN_MIN, "", "", "Prescribed convergence time Ts") \
    X(margin, Real, parameter, fixed, TUNING_DEFAULT_MARGIN, "1", 0.0, INF, OPEN_MIN, "", "", "Relative margin above the strict bounds of Theorem 1's gain conditions (eqs. C1-C2) when tune = true") \
    X(compensate, Boolean, parameter, fixed, 1, "", -INF, INF, CLOSED, "", "", "Add the friction/gravity compensation of the compensating torque (eq. tau) to tau; false: tau = u/b, and u drives a double integrator") \
    TABLE1_VARIABLES(X) \
    X(sample_period, Real, parameter, fixed, 0.0, "s", 0.0, INF, CLOSED, "", "", "Sampling period: 0 samples at every communication point; > 0 samples on its own clock and holds the outputs between samples") \
    X(mu1_used, Real, calculatedParameter, fixed, PAPER_mu1, "rad/s2", -INF, INF, CLOSED, "", "", "Gain mu1 in use (given or tuned)") \
    X(mu2_used, Real, calculatedParameter, fixed, PAPER_mu2, "rad/s2", -INF, INF, CLOSED, "", "", "Gain mu2 in use (given or tuned)") \
    X(T2,     Real, calculatedParameter, fixed, 0.0, "s", -INF, INF, CLOSED, "", "", "Settling-time estimate T2 for the gains in use (the settling-time estimate, eq. T2simplified; inf when mu1 <= N or mu2 <= mu1 - N)") \
    X(b,      Real, parameter, fixed, 0.0, "1/(kg.m2)", 0.0, INF, CLOSED, "", "", "Input gain b of the plant driven by tau, x2' = b tau + w: tau = u/b. 0 (default): the pendulum's b = 1/(m l^2 + J) from m, l, J (the pendulum model, eq. pend); for any other plant set b and compensate = false")

#endif
