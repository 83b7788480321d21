/* The per-step kernels in C: the plant's RK4 step, contact force and end
 * effector, the Kalman step of the integrator chains (here); the
 * transform estimator and the controller's sample (arm.c).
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
 * that Python takes instead (the first, a contact event, a new block of
 * noise) calls the same kernels, so the results are the same bit for bit.
 * fjr_format_rows writes results as CSV text.
 *
 * Compiled by fjr_fmu.native (on first use) and fjr_fmu.build (into each
 * FMU) with -O2 -ffp-contract=off: no fused multiply-adds, so the sums
 * round as written.
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "fast.h"
#include "kernels.h"
#include "small.h"

typedef fjr_robot_t robot_t;

/* --- plant (plant.py: Plant._terms, _force, rhs, guard; rk4) ---------------- */

typedef struct { double Dh1[2], Jn[2], DJn[2], pen, pen_d, pen_dd0; } terms_t;

static void terms(const fjr_plant_t *p, const double *Y, terms_t *o)
{
    const robot_t *r = &p->robot;
    double nx = p->wall.n[0], ny = p->wall.n[1];
    double q1 = Y[0], q2 = Y[1], qm1 = Y[2], qm2 = Y[3], w1 = Y[4], w2 = Y[5];
    double s1 = sin(q1), c1 = cos(q1), s2 = sin(q2), c2 = cos(q2);
    double s12 = sin(q1 + q2), c12 = cos(q1 + q2);
    double D11 = r->d1 + 2 * r->d2 * c2, D12 = r->d3 + r->d2 * c2, D22 = r->d3;
    double h1a = r->k1 * (qm1 - q1) + r->d2 * s2 * (2 * w1 * w2 + w2 * w2) - r->bl1 * w1;
    double h1b = r->k2 * (qm2 - q2) - r->d2 * s2 * w1 * w1 - r->bl2 * w2;
    double J11 = -r->l1 * s1 - r->l2 * s12, J12 = -r->l2 * s12;
    double J21 = r->l1 * c1 + r->l2 * c12, J22 = r->l2 * c12;
    double w12 = w1 + w2;
    o->Jn[0] = J11 * nx + J21 * ny;
    o->Jn[1] = J12 * nx + J22 * ny;
    o->pen = nx * (r->l1 * c1 + r->l2 * c12) + ny * (r->l1 * s1 + r->l2 * s12) - p->wall.x_w;
    o->pen_d = o->Jn[0] * w1 + o->Jn[1] * w2;
    o->pen_dd0 = -(nx * (r->l1 * c1 * w1 * w1 + r->l2 * c12 * w12 * w12)
                   + ny * (r->l1 * s1 * w1 * w1 + r->l2 * s12 * w12 * w12));
    solve_D(D11, D12, D22, h1a, h1b, o->Dh1);
    solve_D(D11, D12, D22, o->Jn[0], o->Jn[1], o->DJn);
}

static double force(const fjr_plant_t *p, const terms_t *t, int contact)
{
    if (!contact || p->wall.model == FJR_NONE) return 0.0;
    if (p->wall.model == FJR_COMPLIANT) {
        double f = p->wall.k_w * t->pen + p->wall.c_w * t->pen_d;
        return f > 0.0 ? f : 0.0;
    }
    double a = p->integration.alpha, b = p->integration.beta;
    return ((t->Jn[0] * t->Dh1[0] + t->Jn[1] * t->Dh1[1] + t->pen_dd0 + 2 * a * t->pen_d + b * b * t->pen)
            / (t->Jn[0] * t->DJn[0] + t->Jn[1] * t->DJn[1]));
}

static void rhs(const fjr_plant_t *p, const double *Y, const double *tau, int contact, double *dY)
{
    const robot_t *r = &p->robot;
    terms_t t;
    terms(p, Y, &t);
    double f = force(p, &t, contact);
    dY[0] = Y[4];
    dY[1] = Y[5];
    dY[2] = Y[6];
    dY[3] = Y[7];
    dY[4] = t.Dh1[0] - t.DJn[0] * f;
    dY[5] = t.Dh1[1] - t.DJn[1] * f;
    dY[6] = (tau[0] - r->bm1 * Y[6] - r->k1 * (Y[2] - Y[0])) / r->Im1;
    dY[7] = (tau[1] - r->bm2 * Y[7] - r->k2 * (Y[3] - Y[1])) / r->Im2;
}

static double guard(const fjr_plant_t *p, const double *Y, int contact)
{
    terms_t t;
    if (p->wall.model == FJR_NONE) return -1.0;
    terms(p, Y, &t);
    if (p->wall.model == FJR_RIGID && contact) return -force(p, &t, 1);
    return contact ? -t.pen : t.pen;
}

/* Normal force f the end effector exerts on the wall in state Y
 * (Plant.contact_force). */
double fjr_plant_force(const fjr_plant_t *p, const double *Y, int contact)
{
    terms_t t;
    terms(p, Y, &t);
    return force(p, &t, contact);
}

/* [[x, y], [x', y']] of the end effector in state Y (Plant.end_effector:
 * model.X to order 1, X' = J q'), row-major into X. */
void fjr_plant_end_effector(const fjr_plant_t *p, const double *Y, double *X)
{
    const robot_t *r = &p->robot;
    double q1 = Y[0], q12 = Y[0] + Y[1], w1 = Y[4], w12 = Y[4] + Y[5];
    double s1 = sin(q1), c1 = cos(q1), s12 = sin(q12), c12 = cos(q12), l1 = r->l1, l2 = r->l2;
    X[0] = l1 * c1 + l2 * c12;
    X[1] = l1 * s1 + l2 * s12;
    X[2] = -l1 * s1 * w1 - l2 * s12 * w12;
    X[3] = l1 * c1 * w1 + l2 * c12 * w12;
}

/* One classical RK4 step of length h in a fixed contact mode (plant.rk4);
 * writes the new state to out and returns the guard there (Plant.guard). */
double fjr_plant_rk4(const fjr_plant_t *p, const double *Y, const double *tau, int contact,
                     double h, double *out)
{
    double k1[8], k2[8], k3[8], k4[8], Yt[8];
    int i;
    rhs(p, Y, tau, contact, k1);
    for (i = 0; i < 8; i++) Yt[i] = Y[i] + 0.5 * h * k1[i];
    rhs(p, Yt, tau, contact, k2);
    for (i = 0; i < 8; i++) Yt[i] = Y[i] + 0.5 * h * k2[i];
    rhs(p, Yt, tau, contact, k3);
    for (i = 0; i < 8; i++) Yt[i] = Y[i] + h * k3[i];
    rhs(p, Yt, tau, contact, k4);
    for (i = 0; i < 8; i++) out[i] = Y[i] + (h / 6.0) * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i]);
    return guard(p, out, contact);
}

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
