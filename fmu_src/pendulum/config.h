/* Pendulum: identity and variable table (see fmu_src/common/fmu.h). */
#ifndef CONFIG_H
#define CONFIG_H

#include "paper_defaults.h" /* the paper's example, generated from analysis/paper.py */
#include "table1.h"

#define MODEL_NAME "Pendulum"
#define MODEL_IDENTIFIER Pendulum
#define MODEL_DESCRIPTION "Simple pendulum q'' = b (tau - fv q' - m g l sin q + d(t) + d_ext), b = 1/(m l^2 + J) (the pendulum model, eq. pend), with d(t) = A sin(w t) (the disturbance d(t), eq. hit)"
#define MODEL_HAS_ME 1
#define N_STATES 2
#define DEFAULT_STOP_TIME 2.0
#define DEFAULT_STEP_SIZE 1e-3

typedef struct {
    double substeps; /* internal RK4 steps taken (Co-Simulation), for diagnostics */
} ModelData;

/*  X(id, type, causality, variability, start, unit, min, max, strict, deps, derivative_of, description) */
#define MODEL_VARIABLES(X) \
    X(tau,    Real, input,  continuous, 0.0, "N.m", -INF, INF, CLOSED,    "", "", "Actuator torque tau") \
    X(d_ext,  Real, input,  continuous, 0.0, "N.m", -INF, INF, CLOSED,    "", "", "External disturbance torque, added to d(t)") \
    X(q,      Real, output, continuous, PAPER_q0, "rad", -INF, INF, CLOSED,    "q", "", "Angular position q (continuous state)") \
    X(qd,     Real, output, continuous, PAPER_qd0, "rad/s", -INF, INF, CLOSED,  "qd", "", "Angular velocity dq/dt (continuous state)") \
    X(omega,  Real, output, continuous, 0.0, "rad/s2", -INF, INF, CLOSED, "time d_ext", "", "Disturbance in double-integrator units, b (d(t) + d_ext) (the disturbance seen by the double integrator, eq. varphipendulum)") \
    X(der_q,  Real, local,  continuous, 0.0, "rad/s", -INF, INF, CLOSED,  "qd", "q", "Derivative of q") \
    X(der_qd, Real, local,  continuous, 0.0, "rad/s2", -INF, INF, CLOSED, "time q qd tau d_ext", "qd", "Derivative of dq/dt (the pendulum model, eq. pend)") \
    TABLE1_VARIABLES(X) \
    X(A,      Real, parameter, fixed, PAPER_A, "N.m", -INF, INF, CLOSED, "", "", "Amplitude A of d(t) = A sin(w t) (the disturbance d(t), eq. hit)") \
    X(w,      Real, parameter, fixed, PAPER_w, "rad/s", -INF, INF, CLOSED, "", "", "Angular frequency w of d(t) = A sin(w t) (the disturbance d(t), eq. hit)") \
    X(q0,     Real, parameter, fixed, PAPER_q0, "rad", -INF, INF, CLOSED, "", "", "Initial angular position q(0)") \
    X(qd0,    Real, parameter, fixed, PAPER_qd0, "rad/s", -INF, INF, CLOSED, "", "", "Initial angular velocity dq/dt(0)") \
    X(max_step, Real, parameter, fixed, 1e-4, "s", 0.0, INF, OPEN_MIN, "", "", "Largest internal RK4 step in Co-Simulation; each communication step is split into equal substeps") \
    X(b,      Real, calculatedParameter, fixed, 0.0, "1/(kg.m2)", -INF, INF, CLOSED, "", "", "Input gain b = 1/(m l^2 + J) (the pendulum model, eq. pend)")

#endif
