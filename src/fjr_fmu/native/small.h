/* Small maths the kernels share (plant.c, arm.c); private to them. */
#ifndef FJR_SMALL_H
#define FJR_SMALL_H

/* D^-1 b for the symmetric 2x2 D = (D11, D12, D22) (plant._solve_D) */
static inline void solve_D(double D11, double D12, double D22, double b0, double b1, double out[2])
{
    double det = D11 * D22 - D12 * D12;
    out[0] = (D22 * b0 - D12 * b1) / det;
    out[1] = (D11 * b1 - D12 * b0) / det;
}

static inline double sat(double x) { return x > 1.0 ? 1.0 : (x < -1.0 ? -1.0 : x); }

#endif
