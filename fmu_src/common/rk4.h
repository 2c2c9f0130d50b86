/* Classical RK4 for a second-order model x'' = a(t, x, x') over one communication step, on n equal
 * substeps of at most max_step, the inputs held over the step. One integrator for the models that are
 * a double integrator with a right-hand side (Pendulum, eq. pend; DoubleIntegrator, eq. CLu), so that
 * each model.c holds only its physics. */
#ifndef TWIST_RK4_H
#define TWIST_RK4_H

#include <math.h>

#include "fmu.h"

/* The model's acceleration a(t, x, v). */
typedef double (*Accel)(const Instance *inst, double t, double x, double v);

/* Advances (*x, *v) from inst->s.time over h, adding the substeps taken to *substeps. Returns Error with a
 * logged message, and leaves *x, *v unchanged, when the step needs more than MAX_SUBSTEPS substeps (naming
 * max_step) or the state becomes non-finite (naming the states xname, vname). */
static inline Status rk4_step(Instance *inst, Accel a, double h, double max_step, double *x, double *v,
                              double *substeps, const char *xname, const char *vname) {
    const double n = fmax(1.0, ceil(h / max_step - 1e-9));
    const double dt = h / n, t0 = inst->s.time;
    double p = *x, s = *v, i;
    if (!(n <= MAX_SUBSTEPS)) { /* also never ends once i + 1 == i */
        fmu_error(inst, "a step of %g s with max_step = %g needs %g RK4 substeps, more than the %g allowed: "
                  "raise max_step or shorten the step", h, max_step, n, MAX_SUBSTEPS);
        return Error;
    }
    for (i = 0.0; i < n; i += 1.0) {
        const double t = t0 + i * dt;
        const double k1x = s, k1v = a(inst, t, p, s);
        const double k2x = s + 0.5 * dt * k1v, k2v = a(inst, t + 0.5 * dt, p + 0.5 * dt * k1x, k2x);
        const double k3x = s + 0.5 * dt * k2v, k3v = a(inst, t + 0.5 * dt, p + 0.5 * dt * k2x, k3x);
        const double k4x = s + dt * k3v, k4v = a(inst, t + dt, p + dt * k3x, k4x);
        p += dt / 6.0 * (k1x + 2.0 * k2x + 2.0 * k3x + k4x);
        s += dt / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v);
    }
    if (!isfinite(p) || !isfinite(s)) {
        fmu_error(inst, "the state became non-finite (%s = %g, %s = %g) in the step from t = %g", xname, p, vname,
                  s, t0);
        return Error;
    }
    *x = p;
    *v = s;
    *substeps += n;
    return OK;
}

#endif
