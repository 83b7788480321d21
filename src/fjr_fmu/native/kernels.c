/* The per-step kernels in C: the Kalman step of the integrator chains
 * (here); the plant's whole step, with its contact events
 * (plant_advance.c), and its RK4 step, contact force and end effector
 * (plant.c); the transform estimator and the controller's sample (arm.c).
 *
 * The Python is the reference: model/arm.py's jets (X, J, D, C, W,
 * inverse_dynamics, link_acceleration) and, on top of them, plant.py,
 * estimator.py, controller.py and trajectory.py; each function it stands
 * in for carries @native.twin, and compiled.py calls it. This file spells
 * the same formulas out in floats for speed: the plant's (plant.py has no
 * jets there) in the same order of operations, the arm's jets (Leibniz
 * sums of sin/cos jets, as jets.py) in an association order of their own,
 * so the two agree to rounding; tests/test_kernels.py holds them together.
 * No state lives here: every array belongs to the caller. Every struct
 * they read or write is named in kernels.h and filled by name by
 * fjr_fmu.native.layout.
 *
 * fast.c's fjr_fast_step is a whole FMU step made of them (fast.h); a step
 * that Python takes instead (the first, a new block of noise, a failed
 * one) calls the same kernels, so the results are the same bit for bit.
 * fjr_format_rows writes results as CSV text.
 *
 * Compiled by fjr_fmu.native (on first use) and fjr_fmu.build (into each
 * FMU) with -O2 -ffp-contract=off: no fused multiply-adds, so the sums
 * round as written.
 */
#include <stdio.h>

#include "kernels.h"

/* --- Kalman step (estimator.ChainKF.update, after the first call) ---------- */

/* m channels of an n-state chain measured in its first p orders (n <= 4,
 * p <= 2). Row-major: A (n,n), B (n), Qd (m,n,n), R (p,p), y (p,m), u (m);
 * updated in place: x (n,m), P (m,n,n); written: L (m,n,p). */
void fjr_kf_update(int n, int p, int m, const double *A, const double *B, const double *Qd,
                   const double *R, const double *y, const double *u, double *x, double *P,
                   double *L)
{
    int c, i, j, k;
    for (c = 0; c < m; c++) {
        double xp[4], AP[4][4], Pp[4][4], S[2][2], Si[2][2], IKC[4][4], T[4][4];
        double *Pc = P + c * n * n, *Lc = L + c * n * p;
        const double *Qc = Qd + c * n * n;
        for (i = 0; i < n; i++) {                           /* x = A x + B u */
            double s = 0.0;
            for (k = 0; k < n; k++) s += A[i * n + k] * x[k * m + c];
            xp[i] = s + B[i] * u[c];
        }
        for (i = 0; i < n; i++)                             /* P = A P A^T + Qd */
            for (j = 0; j < n; j++) {
                double s = 0.0;
                for (k = 0; k < n; k++) s += A[i * n + k] * Pc[k * n + j];
                AP[i][j] = s;
            }
        for (i = 0; i < n; i++)
            for (j = 0; j < n; j++) {
                double s = 0.0;
                for (k = 0; k < n; k++) s += AP[i][k] * A[j * n + k];
                Pp[i][j] = s + Qc[i * n + j];
            }
        for (i = 0; i < p; i++)                             /* S = C P C^T + R */
            for (j = 0; j < p; j++) S[i][j] = Pp[i][j] + R[i * p + j];
        if (p == 1) {
            Si[0][0] = 1.0 / S[0][0];
        } else {                                            /* estimator._inverse */
            double det = S[0][0] * S[1][1] - S[0][1] * S[1][0];
            Si[0][0] = S[1][1] / det;
            Si[0][1] = -S[1][0] / det;
            Si[1][0] = -S[0][1] / det;
            Si[1][1] = S[0][0] / det;
        }
        for (i = 0; i < n; i++)                             /* L = P C^T S^-1 */
            for (j = 0; j < p; j++) {
                double s = 0.0;
                for (k = 0; k < p; k++) s += Pp[i][k] * Si[k][j];
                Lc[i * p + j] = s;
            }
        for (i = 0; i < n; i++) {                           /* x += L (y - C x) */
            double s = 0.0;
            for (k = 0; k < p; k++) s += Lc[i * p + k] * (y[k * m + c] - xp[k]);
            x[i * m + c] = xp[i] + s;
        }
        for (i = 0; i < n; i++)                             /* I - L C */
            for (j = 0; j < n; j++)
                IKC[i][j] = (i == j ? 1.0 : 0.0) - (j < p ? Lc[i * p + j] : 0.0);
        for (i = 0; i < n; i++)                             /* Joseph form */
            for (j = 0; j < n; j++) {
                double s = 0.0;
                for (k = 0; k < n; k++) s += IKC[i][k] * Pp[k][j];
                T[i][j] = s;
            }
        for (i = 0; i < n; i++)
            for (j = 0; j < n; j++) {
                double s = 0.0, lrl = 0.0;
                int a, b;
                for (k = 0; k < n; k++) s += T[i][k] * IKC[j][k];
                for (a = 0; a < p; a++) {
                    double lr = 0.0;
                    for (b = 0; b < p; b++) lr += Lc[i * p + b] * R[b * p + a];
                    lrl += lr * Lc[j * p + a];
                }
                Pc[i * n + j] = s + lrl;
            }
    }
}

/* --- results (results.CSVObserver) ------------------------------------------ */

/* n rows of cols doubles as CSV lines, each number as Python's "%.17g"
 * writes it; returns the length written to out, or 0 if cap is too small
 * (26 bytes per number are always enough). Called without the GIL. */
size_t fjr_format_rows(const double *rows, int n, int cols, char *out, size_t cap)
{
    size_t at = 0;
    int i;
    for (i = 0; i < n * cols; i++) {
        if (cap - at < 26) return 0;
        at += (size_t)snprintf(out + at, 26, "%.17g", rows[i]);
        out[at++] = (i + 1) % cols ? ',' : '\n';
    }
    return at;
}
