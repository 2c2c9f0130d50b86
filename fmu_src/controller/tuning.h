/* Theorem 1 in C: the same operations, in the same order, as analysis/tuning.py
 * (a test holds the two to 1e-12 relative). */
#ifndef TUNING_H
#define TUNING_H

#include <math.h>

/* eq. Rbeta: delta > sqrt(2R)(beta+1)/(beta-1) */
static inline double twist_delta_min(double R, double beta) {
    return sqrt(2.0 * R) * (beta + 1.0) / (beta - 1.0);
}

/* eq. C1: mu1 > 2 delta / (Ts sqrt(1 - beta^-2)) + N */
static inline double twist_mu1_min(double beta, double delta, double N, double Ts) {
    return 2.0 * delta / (Ts * sqrt(1.0 - 1.0 / (beta * beta))) + N;
}

/* eq. C2: mu2 > max{sqrt(R/2), rho sqrt(R/(2(1-rho))), rho, beta mu1, mu1 + N} */
static inline double twist_mu2_min(double mu1, double R, double beta, double rho, double N) {
    double m = sqrt(R / 2.0);
    m = fmax(m, rho * sqrt(R / (2.0 * (1.0 - rho))));
    m = fmax(m, rho);
    m = fmax(m, beta * mu1);
    return fmax(m, mu1 + N);
}

/* eqs. tau1param and T2simplified; INFINITY when mu1 <= N or eta >= 1 */
static inline double twist_T2(double mu1, double mu2, double N, double delta) {
    double eta, s;
    if (!(mu1 > N)) return INFINITY;
    eta = (mu1 - N) / mu2;
    if (!(eta < 1.0)) return INFINITY;
    s = sqrt(1.0 - eta * eta);
    return delta * (s + 1.0) / ((mu1 - N) * s);
}

#endif
