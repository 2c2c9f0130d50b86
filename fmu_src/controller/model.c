/* TwistingController: the twisting law (eq. u2def), the compensating torque (eq. tau),
 * the Lyapunov function (eq. LyapTwisting) and Theorem 1's gain conditions (eqs. C1-C2). */
#include <math.h>

#include "fmu.h"
#include "tuning.h"

static double sgn(double x) { return (x > 0.0) - (x < 0.0); } /* sign(0) = 0 */

Status model_initialize(Instance *inst) {
    double mu1, mu2, bound;
    /* each parameter's own range is checked before, from the table in config.h (fmu.c);
     * here the condition between them, worded as analysis.tuning.delta_condition words it:
     * eq. Rbeta bounds delta whether the gains are tuned or given (T2 needs it) */
    bound = twist_delta_min(V(R), V(beta));
    REQUIRE(V(delta) > bound,
            "delta must be > sqrt(2R)(beta+1)/(beta-1) = %g (the tuning conditions, eq. Rbeta), got %g: "
            "set delta = %g, the bound times (1 + margin)", bound, V(delta), bound * (1.0 + V(margin)));
    if (V(tune) != 0.0) {
        mu1 = twist_mu1_min(V(beta), V(delta), V(N), V(Ts)) * (1.0 + V(margin));
        mu2 = twist_mu2_min(mu1, V(R), V(beta), V(rho), V(N)) * (1.0 + V(margin));
        REQUIRE(isfinite(mu1) && isfinite(mu2),
                "the gains of eqs. C1-C2 overflow (mu1 = %g, mu2 = %g): Ts = %g is too small for delta = %g",
                mu1, mu2, V(Ts), V(delta));
    } else {
        mu1 = V(mu1);
        mu2 = V(mu2);
    }
    V(mu1_used) = mu1;
    V(mu2_used) = mu2;
    V(T2) = twist_T2(mu1, mu2, V(N), V(delta));
    if (!isfinite(V(T2)))
        fmu_log(inst, Warning, "T2 is infinite: eq. T2simplified needs mu1 > N and mu2 > mu1 - N");
    fmu_log(inst, OK, "initialized: mu1 = %g, mu2 = %g (%s), T2 = %g s", mu1, mu2,
            V(tune) != 0.0 ? "tuned by Theorem 1, eqs. C1-C2" : "given", V(T2));
    inst->s.data.t0 = inst->s.time;
    inst->s.data.k_last = 0.0;
    inst->s.data.open = 1;
    return OK;
}

/* Sample: outputs from the inputs set now. */
static void sample(Instance *inst) {
    const double x1 = V(q) - V(r), x2 = V(qd);
    const double mu1 = V(mu1_used), mu2 = V(mu2_used);
    const double u = -mu2 * sgn(x1) - mu1 * sgn(x2);                       /* eq. u2def */
    V(x1) = x1;
    V(x2) = x2;
    V(u) = u;
    V(V) = mu2 * fabs(x1) + 0.5 * x2 * x2;                                  /* eq. LyapTwisting */
    /* the compensating torque, eq. tau: u/b, with the pendulum's 1/b = m l^2 + J unless the parameter b
     * is set (a plant x2' = b tau + w of its own); without compensation only u/b, still a torque in
     * N.m (a double integrator takes u itself) */
    V(tau) = V(b) > 0.0 ? u / V(b) : u * (V(m) * V(l) * V(l) + V(J));
    if (V(compensate) != 0.0) V(tau) += V(fv) * x2 + V(m) * V(g) * V(l) * sin(x1 + V(r));
}

void model_calculate(Instance *inst) {
    /* Between sample instants the outputs hold the last sample. */
    if (V(sample_period) == 0.0 || inst->s.data.open || inst->mode == InitializationMode) sample(inst);
}

/* The largest sample index k: t0 + k sample_period is computed exactly (to within
 * rounding of the product) only while k is far below 2^53. */
#define MAX_SAMPLE_INDEX 1e15

Status model_do_step(Instance *inst, double h) {
    const double Tsmp = V(sample_period), t0 = inst->s.data.t0, t_end = inst->s.time + h;
    const double k_last = inst->s.data.k_last;
    /* the tolerance fmu_do_step allows on communication points, but under half a period */
    const double tol = fmin(1e-9 * fmax(1.0, fabs(t_end)), 0.25 * Tsmp);
    double k_end;
    int at_instant;
    if (Tsmp == 0.0) return OK; /* samples at every communication point */
    /* Sample instants are t0 + k Tsmp; k_end is the last one at or before t_end (within tol).
     * The quotient is within a fraction of one of it: one correction up or down, no loop. */
    k_end = floor((t_end - t0) / Tsmp);
    if (!(k_end <= MAX_SAMPLE_INDEX)) { /* also NaN: a product t0 + k Tsmp that no longer moves */
        fmu_error(inst, "sample_period = %g s is too small for a step to t = %g s from the start t0 = %g s: "
                  "it needs sample index %g, more than the %g allowed (raise sample_period, or set it to 0 to "
                  "sample at every communication point)", Tsmp, t_end, t0, k_end, MAX_SAMPLE_INDEX);
        return Error;
    }
    if (t0 + (k_end + 1.0) * Tsmp <= t_end + tol) k_end += 1.0;
    else if (t0 + k_end * Tsmp > t_end + tol) k_end -= 1.0;
    k_end = fmax(k_end, k_last);
    at_instant = k_end > k_last && fabs(t0 + k_end * Tsmp - t_end) <= tol;
    /* An instant strictly inside the step saw the inputs held over the step. */
    if (k_end - (at_instant ? 1.0 : 0.0) > k_last) sample(inst);
    inst->s.data.k_last = k_end;
    inst->s.data.open = at_instant;
    return OK;
}

void model_get_states(const Instance *inst, double x[]) { (void)inst; (void)x; }
void model_set_states(Instance *inst, const double x[]) { (void)inst; (void)x; }
void model_get_derivatives(Instance *inst, double dx[]) { (void)inst; (void)dx; }
