/* The kernels' transcendental functions, our own (fjr_math.c), so that
 * linux64 (glibc) and win64 (mingw-w64) compute the same bits: the two C
 * libraries' sin, cos, acos, atan2 and pow differ in the last bit for some
 * arguments, and the closed loop carries such a bit on. Pure C99
 * arithmetic compiled with -ffp-contract=off (no fused multiply-add), so
 * every compiler that rounds IEEE doubles as written gives these results.
 * All are below 1 ulp from the exact value (tests/test_fjr_math.py);
 * NaN and inf give NaN where libm does.
 */
#ifndef FJR_MATH_H
#define FJR_MATH_H

/* sin x and cos x together (the kernels need both of one angle). Our own for
 * |x| < 2^19 pi/2 (8.2e5 rad); beyond, the C library's (see fjr_math.c). */
void fjr_sincos(double x, double *s, double *c);
double fjr_sin(double x);
double fjr_cos(double x);
double fjr_acos(double x);
double fjr_atan2(double y, double x);

/* x^k for an integer k, by k - 1 multiplications from the left (((x x) x) ..),
 * for the kernels' small integer powers where pow's correctly rounded last
 * bit is not needed: at most (|k| - 1) roundings, each the same everywhere. */
static inline double fjr_powi(double x, int k)
{
    double p = 1.0;
    int i, n = k < 0 ? -k : k;
    for (i = 0; i < n; i++) p *= x;
    return k < 0 ? 1.0 / p : p;
}

#endif
