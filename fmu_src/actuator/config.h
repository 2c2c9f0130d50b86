/* Actuator: identity and variable table (see fmu_src/common/fmu.h). */
#ifndef CONFIG_H
#define CONFIG_H

#define MODEL_NAME "Actuator"
#define MODEL_IDENTIFIER Actuator
#define MODEL_DESCRIPTION "First-order actuator lag T_a y' = u_c - y of the command u_c = sat(q round(u_in/q)), quantized by q = quantum and saturated at |u_c| <= u_max; T_a = 0 passes u_c straight through"
#define MODEL_HAS_ME 1
#define N_STATES 1
#define DEFAULT_STOP_TIME 1.0
#define DEFAULT_STEP_SIZE 1e-3

typedef struct {
    int unused; /* the lag's state is the variable x */
} ModelData;

/* The signal carries whatever unit it is connected to (rad/s2 between
 * TwistingController.u and DoubleIntegrator.u, N.m between tau and the
 * Pendulum), so u_in, y, x, u_max, quantum and y0 declare none.
 * y depends directly on u_in only when T_a = 0, a parameter: the
 * ModelStructure declares the dependency always, the safe superset. */
/*  X(id, type, causality, variability, start, unit, min, max, strict, deps, derivative_of, description) */
#define MODEL_VARIABLES(X) \
    X(u_in,   Real, input,  continuous, 0.0, "", -INF, INF, CLOSED, "", "", "Command u_in (in the unit of the signal it carries)") \
    X(y,      Real, output, continuous, 0.0, "", -INF, INF, CLOSED, "x u_in", "", "Actuator output: the lag state x when T_a > 0, the command u_c itself when T_a = 0 (direct feedthrough)") \
    X(x,      Real, local,  continuous, 0.0, "", -INF, INF, CLOSED, "", "", "State of the lag, T_a x' = u_c - x (continuous state; unused when T_a = 0)") \
    X(der_x,  Real, local,  continuous, 0.0, "", -INF, INF, CLOSED, "x u_in", "x", "Derivative of x, (u_c - x)/T_a; 0 when T_a = 0") \
    X(T_a,    Real, parameter, fixed, 0.0, "s", 0.0, INF, CLOSED, "", "", "Time constant T_a >= 0 of the lag; 0 = no lag, y = u_c") \
    X(u_max,  Real, parameter, fixed, 0.0, "", 0.0, INF, CLOSED, "", "", "Saturation of the command, applied before the lag: |u_c| <= u_max, so |y| <= u_max too; 0 = no saturation") \
    X(quantum, Real, parameter, fixed, 0.0, "", 0.0, INF, CLOSED, "", "", "Quantization step q >= 0 of the command, applied before the saturation: u_c = q round(u_in/q), half away from zero; 0 = none") \
    X(y0,     Real, parameter, fixed, 0.0, "", -INF, INF, CLOSED, "", "", "Initial output y(0) = x(0) when T_a > 0, |y0| <= u_max")

#endif
