/* The per-step kernels in C: the plant's RK4 step, contact force and end
 * effector, the Kalman step of the integrator chains, the transform
 * estimator, the controller's sample.
 *
 * The Python is the reference: model.py's jets (X, J, D, C, W,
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

typedef fjr_robot_t robot_t;

/* --- small maths ------------------------------------------------------------ */

/* D^-1 b for the symmetric 2x2 D = (D11, D12, D22) (plant._solve_D) */
static void solve_D(double D11, double D12, double D22, double b0, double b1, double out[2])
{
    double det = D11 * D22 - D12 * D12;
    out[0] = (D22 * b0 - D12 * b1) / det;
    out[1] = (D11 * b1 - D12 * b0) / det;
}

static double sat(double x) { return x > 1.0 ? 1.0 : (x < -1.0 ? -1.0 : x); }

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

/* --- controller sample (controller.Controller.update, on model.py) --------- */

static double horner(const double *a, double u)
{
    double v = 0.0;
    int i;
    for (i = 0; i < 10; i++) v = v * u + a[i];
    return v;
}

/* trajectory._move: the jet (order <= 4) of a rest-to-rest move */
static void move(const fjr_controller_t *c, double t, double start, double end, int order,
                 double *jet)
{
    double T = c->task.T_move, u = t / T;
    int k;
    for (k = 0; k <= order; k++) {
        double s = u >= 1.0 ? (k == 0 ? 1.0 : 0.0) : (u > 0.0 ? horner(c->s9[k], u) : 0.0);
        jet[k] = (end - start) * s / pow(T, k);
    }
    jet[0] += start;
}

static void sin_cos_jet(const double *u, int n, double *s, double *c)
{
    s[0] = sin(u[0]);
    c[0] = cos(u[0]);
    if (n > 1) { s[1] = c[0] * u[1]; c[1] = -s[0] * u[1]; }
    if (n > 2) { s[2] = c[1] * u[1] + c[0] * u[2]; c[2] = -(s[1] * u[1] + s[0] * u[2]); }
    if (n > 3) {
        s[3] = c[2] * u[1] + 2.0 * c[1] * u[2] + c[0] * u[3];
        c[3] = -(s[2] * u[1] + 2.0 * s[1] * u[2] + s[0] * u[3]);
    }
    if (n > 4) {
        s[4] = c[3] * u[1] + 3.0 * c[2] * u[2] + 3.0 * c[1] * u[3] + c[0] * u[4];
        c[4] = -(s[3] * u[1] + 3.0 * s[2] * u[2] + 3.0 * s[1] * u[3] + s[0] * u[4]);
    }
}

typedef struct { double q[5][2], s1[5], c1[5], s12[5], c12[5], s2[3], c2[3], X[5][2]; } arm_t;

static void arm_jets(const robot_t *r, const double *x, arm_t *a)
{
    double u1[5], u12[5], u2[3];
    int k;
    for (k = 0; k < 4; k++) {
        a->q[k][0] = x[2 * k];
        a->q[k][1] = x[2 * k + 1];
        u1[k] = x[2 * k];
        u12[k] = x[2 * k] + x[2 * k + 1];
        if (k < 3) u2[k] = x[2 * k + 1];
    }
    u1[4] = u12[4] = 0.0;
    sin_cos_jet(u1, 5, a->s1, a->c1);
    sin_cos_jet(u12, 5, a->s12, a->c12);
    sin_cos_jet(u2, 3, a->s2, a->c2);
    for (k = 0; k < 5; k++) {
        a->X[k][0] = r->l1 * a->c1[k] + r->l2 * a->c12[k];
        a->X[k][1] = r->l1 * a->s1[k] + r->l2 * a->s12[k];
    }
}

static void arm_J(const robot_t *r, const arm_t *a, int k, double J[4])
{
    J[0] = -r->l1 * a->s1[k] - r->l2 * a->s12[k];
    J[1] = -r->l2 * a->s12[k];
    J[2] = r->l1 * a->c1[k] + r->l2 * a->c12[k];
    J[3] = r->l2 * a->c12[k];
}

static double cond_2x2(const double J[4])
{
    double T = J[0] * J[0] + J[1] * J[1] + J[2] * J[2] + J[3] * J[3];
    double det = fabs(J[0] * J[3] - J[1] * J[2]);
    double disc = T * T - 4.0 * det * det;
    if (det == 0.0) return INFINITY;
    return 0.5 * (T + sqrt(disc > 0.0 ? disc : 0.0)) / det;
}

/* model.W: its k-th derivative (k <= 2), W = D q'' + C + Bl q' + J^T F, each
 * product by Leibniz, (ab)^(k) = sum_j C(k, j) a^(j) b^(k-j), with
 * D = D0 + d2 c2 E, E = [[2, 1], [1, 0]], C = d2 s2 w; J, w: their jets */
static void arm_W(const robot_t *r, const arm_t *a, int k, double J[3][4], double w[3][2],
                  double F[3][2], double out[2])
{
    static const double binomial[3][3] = {{1.0}, {1.0, 1.0}, {1.0, 2.0, 1.0}};
    double d2 = r->d2, qa = a->q[2 + k][0], qb = a->q[2 + k][1];
    double e = d2 * a->c2[0];
    double W1 = (r->d1 + 2.0 * e) * qa + (r->d3 + e) * qb + r->bl1 * a->q[1 + k][0];
    double W2 = (r->d3 + e) * qa + r->d3 * qb + r->bl2 * a->q[1 + k][1];
    int j;
    for (j = 0; j <= k; j++) {
        double m = binomial[k][j], ds;
        if (j) {
            qa = a->q[2 + k - j][0];
            qb = a->q[2 + k - j][1];
            e = m * d2 * a->c2[j];
            W1 += e * (2.0 * qa + qb);
            W2 += e * qa;
        }
        ds = m * d2 * a->s2[j];
        W1 += ds * w[k - j][0];
        W2 += ds * w[k - j][1];
        W1 += m * (J[j][0] * F[k - j][0] + J[j][2] * F[k - j][1]);
        W2 += m * (J[j][1] * F[k - j][0] + J[j][3] * F[k - j][1]);
    }
    out[0] = W1;
    out[1] = W2;
}

/* the jet (order 2) of w = [-(2 q1' q2' + q2'^2), q1'^2] (model.C = d2 s2 w) */
static void arm_w(const arm_t *a, double w[3][2])
{
    double a1 = a->q[1][0], b1 = a->q[1][1], a2 = a->q[2][0], b2 = a->q[2][1];
    double a3 = a->q[3][0], b3 = a->q[3][1];
    w[0][0] = -(2.0 * a1 * b1 + b1 * b1);
    w[0][1] = a1 * a1;
    w[1][0] = -(2.0 * (a2 * b1 + a1 * b2) + 2.0 * b1 * b2);
    w[1][1] = 2.0 * a1 * a2;
    w[2][0] = -(2.0 * (a3 * b1 + 2.0 * a2 * b2 + a1 * b3) + 2.0 * (b2 * b2 + b1 * b3));
    w[2][1] = 2.0 * (a2 * a2 + a1 * a3);
}

/* W .. W^(order) (order <= 2) for the force jet F (model.W) */
static void arm_Ws(const robot_t *r, const arm_t *a, int order, double F[3][2], double W[3][2])
{
    double J[3][4], w[3][2];
    int k;
    for (k = 0; k <= order; k++) arm_J(r, a, k, J[k]);
    arm_w(a, w);
    for (k = 0; k <= order; k++) arm_W(r, a, k, J, w, F, W[k]);
}

/* model.inverse_dynamics: eq 20 at q'''' = a->q[4] for the force jet F,
 * tau = Im (q'' + K^-1 W'') + Bm (q' + K^-1 W') + W */
static void arm_torque(const robot_t *r, const arm_t *a, double F[3][2], double tau[2])
{
    double W[3][2];
    arm_Ws(r, a, 2, F, W);
    tau[0] = r->Im1 * (a->q[2][0] + W[2][0] / r->k1) + r->bm1 * (a->q[1][0] + W[1][0] / r->k1) + W[0][0];
    tau[1] = r->Im2 * (a->q[2][1] + W[2][1] / r->k2) + r->bm2 * (a->q[1][1] + W[1][1] / r->k2) + W[0][1];
}

/* One sample of Controller.update from x = [q, q', q'', q'''] row-major
 * (4, 2) and the force f, f'. Returns 0, or with the state untouched: 2 if
 * an input is not finite, 1 (out->cond set) if cond(J) > cond_max. */
int fjr_controller_update(const fjr_controller_t *c, fjr_controller_state_t *s, double t,
                          const double *x, double f, double fd, fjr_sample_t *out)
{
    const robot_t *r = &c->robot;
    const fjr_gains_t *g = &c->gains;
    const fjr_task_t *task = &c->task;
    const double *n = c->wall.n, *tg = c->wall.t;
    int contact = c->wall.model != FJR_NONE, ndir = contact ? 1 : 2, k, j;
    double dirs[2][2], Xd[5][2], P[5], fdj[3] = {0.0, 0.0, 0.0}, z[4][2], z_f[2] = {0.0, 0.0};
    double X4[2] = {0.0, 0.0}, S_p[2] = {0.0, 0.0}, F[3][2], J[4], v[2];
    double kp = g->kp, kf = g->kf, h = c->sampling.h, S_f, f2, b1, b2, det;
    arm_t a;
    for (k = 0; k < 8; k++)
        if (!isfinite(x[k])) return 2;
    if (!isfinite(f) || !isfinite(fd)) return 2;
    arm_jets(r, x, &a);
    arm_J(r, &a, 0, J);
    out->cond = cond_2x2(J);
    if (out->cond > c->cond_max) return 1;
    if (contact) {
        dirs[0][0] = tg[0];
        dirs[0][1] = tg[1];
    } else {
        dirs[0][0] = n[0];
        dirs[0][1] = n[1];
        dirs[1][0] = tg[0];
        dirs[1][1] = tg[1];
    }
    if (t < task->T_move) move(c, t, task->y_A, task->y_B, 4, P);    /* trajectory.X_d */
    else move(c, t - task->T_move, task->y_B, task->y_A, 4, P);
    for (k = 0; k < 5; k++) {
        Xd[k][0] = k == 0 ? c->wall.x_w : 0.0;
        Xd[k][1] = P[k];
    }
    for (k = 0; k < 4; k++)
        for (j = 0; j < ndir; j++)
            z[k][j] = (Xd[k][0] - a.X[k][0]) * dirs[j][0] + (Xd[k][1] - a.X[k][1]) * dirs[j][1];
    if (contact) {
        move(c, t, task->f0, task->f_max, 2, fdj);
        z_f[0] = fdj[0] - f;
        z_f[1] = fdj[1] - fd;
    }
    if (s->started != 0.0) {                                      /* Controller._integrate */
        for (j = 0; j < ndir; j++) s->I_p[j] = s->I_p[j] + 0.5 * h * (s->z_p[j] + z[0][j]);
        s->I_f = s->I_f + 0.5 * h * (s->z_f + z_f[0]);
    }
    for (j = 0; j < ndir; j++) s->z_p[j] = z[0][j];
    s->z_f = z_f[0];
    s->started = 1.0;
    for (j = 0; j < ndir; j++) {
        double P4;
        S_p[j] = (z[3][j] + 4 * kp * z[2][j] + 6 * pow(kp, 2) * z[1][j] + 4 * pow(kp, 3) * z[0][j]
                  + pow(kp, 4) * s->I_p[j]);
        P4 = (Xd[4][0] * dirs[j][0] + Xd[4][1] * dirs[j][1] + 4 * kp * z[3][j] + 6 * pow(kp, 2) * z[2][j]
              + 4 * pow(kp, 3) * z[1][j] + pow(kp, 4) * z[0][j] + g->Kd_p * sat(S_p[j] / g->phi_p));
        X4[0] += dirs[j][0] * P4;
        X4[1] += dirs[j][1] * P4;
    }
    S_f = z_f[1] + 2 * kf * z_f[0] + pow(kf, 2) * s->I_f;
    f2 = fdj[2] + 2 * kf * z_f[1] + pow(kf, 2) * z_f[0] + g->Kd_f * sat(S_f / g->phi_f);
    for (k = 0; k < 3; k++) F[k][0] = F[k][1] = 0.0;
    if (contact) {
        F[0][0] = n[0] * f;  F[0][1] = n[1] * f;
        F[1][0] = n[0] * fd; F[1][1] = n[1] * fd;
        F[2][0] = n[0] * f2; F[2][1] = n[1] * f2;
    }
    b1 = X4[0] - a.X[4][0];                                       /* controller.torque, eq 27 */
    b2 = X4[1] - a.X[4][1];
    det = J[0] * J[3] - J[1] * J[2];
    v[0] = (J[3] * b1 - J[1] * b2) / det;
    v[1] = (J[0] * b2 - J[2] * b1) / det;
    a.q[4][0] = v[0];
    a.q[4][1] = v[1];
    arm_torque(r, &a, F, out->tau);                               /* eq 20 */
    out->v[0] = v[0];
    out->v[1] = v[1];
    out->P_d = Xd[0][0] * tg[0] + Xd[0][1] * tg[1];
    out->P_d_dot = Xd[1][0] * tg[0] + Xd[1][1] * tg[1];
    out->f_d = fdj[0];
    out->S_p[0] = S_p[0];
    out->S_p[1] = S_p[1];
    out->S_f = S_f;
    out->e_P[0] = z[0][0];
    out->e_P[1] = ndir > 1 ? z[0][1] : 0.0;
    out->e_f = z_f[0];
    return 0;
}

/* --- transform estimator (estimator.transform, the inverse of T, eq 19) ----- */

/* From the measured y: out = x = [q, q', q'', q'''] and f'. */
void fjr_transform(const fjr_transform_t *p, const fjr_measurement_t *y, fjr_estimate_t *out)
{
    const robot_t *r = &p->robot;
    double n1 = p->wall.n[0], n2 = p->wall.n[1], f = y->f;
    double F[3][2] = {{n1 * f, n2 * f}, {0.0, 0.0}, {0.0, 0.0}};
    double x[8] = {y->q[0], y->q[1], y->qd[0], y->qd[1], 0.0, 0.0, 0.0, 0.0}, W[3][2], J[4];
    double e, D11, D12, D22, rr[2], JTn[2], fd = 0.0;
    arm_t a;
    int i;
    arm_jets(r, x, &a);
    e = r->d2 * a.c2[0];                                          /* model.D */
    D11 = r->d1 + 2.0 * e;
    D12 = r->d3 + e;
    D22 = r->d3;
    arm_Ws(r, &a, 0, F, W);                                       /* W at q'' = 0 */
    solve_D(D11, D12, D22, r->k1 * (y->qm[0] - y->q[0]) - W[0][0],
            r->k2 * (y->qm[1] - y->q[1]) - W[0][1], x + 4);
    arm_jets(r, x, &a);
    arm_Ws(r, &a, 1, F, W);                                       /* W' at q''' = 0, F' = 0 */
    rr[0] = r->k1 * (y->qmd[0] - y->qd[0]) - W[1][0];
    rr[1] = r->k2 * (y->qmd[1] - y->qd[1]) - W[1][1];
    arm_J(r, &a, 0, J);
    JTn[0] = J[0] * n1 + J[2] * n2;
    JTn[1] = J[1] * n1 + J[3] * n2;
    if (p->wall.model != FJR_NONE && f > 0) {
        double DJ[2], a3 = a.X[3][0] * n1 + a.X[3][1] * n2;
        solve_D(D11, D12, D22, JTn[0], JTn[1], DJ);
        fd = (DJ[0] * rr[0] + DJ[1] * rr[1] + a3) / (JTn[0] * DJ[0] + JTn[1] * DJ[1]);
    }
    solve_D(D11, D12, D22, rr[0] - JTn[0] * fd, rr[1] - JTn[1] * fd, x + 6);
    for (i = 0; i < 4; i++) {
        out->x[i][0] = x[2 * i];
        out->x[i][1] = x[2 * i + 1];
    }
    out->fd = fd;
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
