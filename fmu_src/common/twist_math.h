/* The sine and expm1 of every twist-fmi FMU, in C99 arithmetic alone, so that every
 * platform's binary gives the same bits (docs/platforms.md).
 *
 * The C libraries' sin and expm1 differ in the last bit between platforms (glibc, the
 * Windows runtimes, Apple's libm), and a sliding-mode loop can turn one bit into another
 * switching instant. These use only +, -, *, floor and ldexp (exact, or correctly rounded
 * by IEEE 754), compiled without FMA contraction (-ffp-contract=off, twist_fmi/build.py):
 *
 * tw_sin(x)    |x| <= 2^20 pi/2 (about 1.6e6): x = n pi/2 + r with r as two doubles
 *              (pi/2 in four parts, n pi/2 exact in each), then the Taylor series of
 *              sin or cos on |r| <= pi/4 to the term below 2^-60 of the result. Beyond
 *              |x| > 2^20 pi/2 it returns the C library's sin (which may differ between
 *              platforms there).
 * tw_expm1(x)  e^x - 1: x = k ln 2 + r, |r| <= ln(2)/2, the Taylor series of e^r - 1, then
 *              2^k (e^r - 1) + (2^k - 1).
 *
 * Both stay within 1 ulp of glibc's (which is within 1 ulp of the exact value):
 * tests/test_math.py measures it. The coefficients are 1/n! rounded to double. */
#ifndef TWIST_MATH_H
#define TWIST_MATH_H

#include <math.h>

/* sin(x + y) and cos(x + y) for |x| <= pi/4 (a bit more), |y| <= ulp(x): z = x^2 */
static inline double tw_sin_kernel(double x, double y) {
    const double z = x * x;
    const double p = -0x1.5555555555555p-3 + z * (0x1.1111111111111p-7 + z * (-0x1.a01a01a01a01ap-13 +
                     z * (0x1.71de3a556c734p-19 + z * (-0x1.ae64567f544e4p-26 + z * (0x1.6124613a86d09p-33 +
                     z * (-0x1.ae7f3e733b81fp-41 + z * (0x1.952c77030ad4ap-49 + z * -0x1.2f49b46814157p-57)))))));
    /* sin(x + y) = x + x^3 p(x^2) + y (1 - x^2/2) + ...: the large term x added last */
    return x + (x * z * p + y * (1.0 - 0.5 * z));
}

static inline double tw_cos_kernel(double x, double y) {
    const double z = x * x, hz = 0.5 * z, w = 1.0 - hz;
    const double q = 0x1.5555555555555p-5 + z * (-0x1.6c16c16c16c17p-10 + z * (0x1.a01a01a01a01ap-16 +
                     z * (-0x1.27e4fb7789f5cp-22 + z * (0x1.1eed8eff8d898p-29 + z * (-0x1.93974a8c07c9dp-37 +
                     z * (0x1.ae7f3e733b81fp-45 + z * -0x1.6827863b97d97p-53))))));
    /* cos(x + y) = 1 - x^2/2 + x^4 q(x^2) - x y + ...; (1 - w) - hz is the rounding error of w, exact */
    return w + (((1.0 - w) - hz) + (z * z * q - x * y));
}

/* (s, e) with s + e = a + b exactly */
static inline void tw_two_sum(double a, double b, double *s, double *e) {
    const double sum = a + b, bb = sum - a;
    *s = sum;
    *e = (a - (sum - bb)) + (b - bb);
}

static inline double tw_sin(double x) {
    /* pi/2 = P1 + P2 + P3 + P4, P1..P3 of 33 bits: n Pk is exact for |n| <= 2^20 */
    const double P1 = 0x1.921fb544p+0, P2 = 0x1.0b4611a6p-34, P3 = 0x1.3198a2ep-69, P4 = 0x1.b839a252049c1p-104;
    double fn, a, hi, e1, hi2, e2, lo, r, rl;
    long n;
    if (fabs(x) < 0x1p-27) /* x^3/6 is below half an ulp of x; keeps the sign of 0 */
        return x;
    if (!(fabs(x) > 0x1.921fb54442d18p-1)) /* |x| <= pi/4, or NaN */
        return tw_sin_kernel(x, 0.0);
    if (!(fabs(x) <= 0x1p20 * P1)) /* beyond the reduction's range, or infinite (sin gives NaN) */
        return sin(x);
    fn = floor(x * 0x1.45f306dc9c883p-1 + 0.5); /* nearest integer to x 2/pi */
    n = (long)fn;
    a = x - fn * P1;                             /* exact */
    tw_two_sum(a, -(fn * P2), &hi, &e1);
    tw_two_sum(hi, -(fn * P3), &hi2, &e2);
    lo = (e1 + e2) - fn * P4;
    r = hi2 + lo;
    rl = (hi2 - r) + lo;                         /* r + rl = x - n pi/2 */
    switch (n & 3) {
    case 0: return tw_sin_kernel(r, rl);
    case 1: return tw_cos_kernel(r, rl);
    case 2: return -tw_sin_kernel(r, rl);
    default: return -tw_cos_kernel(r, rl);
    }
}

/* e^r - 1 for |r| <= ln(2)/2 (a bit more) */
static inline double tw_expm1_kernel(double r) {
    const double p = 0x1p-1 + r * (0x1.5555555555555p-3 + r * (0x1.5555555555555p-5 + r * (0x1.1111111111111p-7 +
                     r * (0x1.6c16c16c16c17p-10 + r * (0x1.a01a01a01a01ap-13 + r * (0x1.a01a01a01a01ap-16 +
                     r * (0x1.71de3a556c734p-19 + r * (0x1.27e4fb7789f5cp-22 + r * (0x1.ae64567f544e4p-26 +
                     r * (0x1.1eed8eff8d898p-29 + r * (0x1.6124613a86d09p-33 + r * (0x1.93974a8c07c9dp-37 +
                     r * 0x1.ae7f3e733b81fp-41))))))))))));
    return r + r * r * p;
}

static inline double tw_expm1(double x) {
    /* ln 2 = LN2_HI + LN2_LO, LN2_HI of 32 bits: k LN2_HI is exact for |k| <= 2^21 */
    const double LN2_HI = 0x1.62e42feep-1, LN2_LO = 0x1.a39ef35793c76p-33;
    double fk, r, e, t;
    int k;
    if (x != x) return x;                       /* NaN */
    if (x > 0x1.62e42fefa39efp+9) return HUGE_VAL; /* e^x overflows (x > ln DBL_MAX) */
    if (x < -40.0) return -1.0;                 /* e^x < 2^-57: e^x - 1 rounds to -1 */
    if (fabs(x) < 0x1p-54) return x;            /* x^2/2 is below half an ulp of x; keeps the sign of 0 */
    if (fabs(x) <= 0x1.62e42fefa39efp-2)        /* |x| <= ln(2)/2 */
        return tw_expm1_kernel(x);
    fk = floor(x * 0x1.71547652b82fep+0 + 0.5); /* nearest integer to x / ln 2 */
    k = (int)fk;
    r = (x - fk * LN2_HI) - fk * LN2_LO;
    e = tw_expm1_kernel(r);
    if (k > 53) return ldexp(1.0 + e, k) - 1.0;  /* the - 1 is below half an ulp */
    t = ldexp(1.0, k);
    return t * e + (t - 1.0);                  /* 2^k e^r - 1; t - 1 exact for -53 <= k <= 53 */
}

#endif
