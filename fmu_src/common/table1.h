/* The pendulum parameters of Table 1, shared by the Pendulum (its plant, eq. pend)
 * and the TwistingController (its compensator, eq. tau): one declaration of the
 * rows that both variable tables hold. Same columns as MODEL_VARIABLES. */
#ifndef TABLE1_H
#define TABLE1_H

#define TABLE1_VARIABLES(X) \
    X(m,  Real, parameter, fixed, PAPER_m,  "kg", 0.0, INF, OPEN_MIN,        "", "", "Pendulum mass m (Table 1)") \
    X(l,  Real, parameter, fixed, PAPER_l,  "m", 0.0, INF, OPEN_MIN,         "", "", "Distance l from the axis to the centre of mass (Table 1)") \
    X(J,  Real, parameter, fixed, PAPER_J,  "kg.m2", 0.0, INF, OPEN_MIN,     "", "", "Moment of inertia J about the centre of mass (Table 1)") \
    X(g,  Real, parameter, fixed, PAPER_g,  "m/s2", -INF, INF, CLOSED,      "", "", "Gravity acceleration g (Table 1)") \
    X(fv, Real, parameter, fixed, PAPER_fv, "N.m.s/rad", 0.0, INF, CLOSED, "", "", "Viscous friction coefficient fv (Table 1)")

#endif
