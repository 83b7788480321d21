/* The per-step kernels in C: the plant's RK4 step (and contact force), the
 * Kalman step of the integrator chains, the transform estimator, the
 * controller's sample.
 *
 * The Python in plant.py, estimator.py and controller.py (with scalar.py
 * and trajectory.py) is the reference: this file spells the same formulas
 * out in the same order of operations, and tests/test_kernels.py holds the
 * two together. No state lives here: every array belongs to the caller.
 * Parameter arrays are laid out as native.py packs them (the structs below).
 *
 * fjr_fast_step is a whole FMU step (fast.h): what the FMU scripts in
 * fmus/ do in Python, made of the kernels above. fjr_format_rows writes
 * results as CSV text.
 *
 * Compiled by fjr_fmu.native (on first use) and fjr_fmu.build (into each
 * FMU) with -O2 -ffp-contract=off: no fused multiply-adds, so the sums
 * round as Python's do.
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "fast.h"

typedef struct {               /* fjr_fmu.parameters.Robot, field order */
    double l1, l2, d1, d2, d3, bl1, bl2, bm1, bm2, k1, k2, Im1, Im2;
} robot_t;

typedef struct {
    robot_t r;
    double wall;               /* 0 none, 1 rigid, 2 compliant */
    double x_w, nx, ny, k_w, c_w;
    double alpha, beta;        /* Baumgarte gains */
} plant_t;

/* --- small maths ------------------------------------------------------------ */

static void solve_D(double D11, double D12, double D22, double b0, double b1, double out[2])
{
    double det = D11 * D22 - D12 * D12;
    out[0] = (D22 * b0 - D12 * b1) / det;
    out[1] = (D11 * b1 - D12 * b0) / det;
}

static double sat(double x) { return x > 1.0 ? 1.0 : (x < -1.0 ? -1.0 : x); }

/* --- plant (plant.py: Plant._terms, _force, rhs, guard; rk4) ---------------- */

typedef struct { double Dh1[2], Jn[2], DJn[2], pen, pen_d, pen_dd0; } terms_t;

static void terms(const plant_t *p, const double *Y, terms_t *o)
{
    const robot_t *r = &p->r;
    double nx = p->nx, ny = p->ny;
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
    o->pen = nx * (r->l1 * c1 + r->l2 * c12) + ny * (r->l1 * s1 + r->l2 * s12) - p->x_w;
    o->pen_d = o->Jn[0] * w1 + o->Jn[1] * w2;
    o->pen_dd0 = -(nx * (r->l1 * c1 * w1 * w1 + r->l2 * c12 * w12 * w12)
                   + ny * (r->l1 * s1 * w1 * w1 + r->l2 * s12 * w12 * w12));
    solve_D(D11, D12, D22, h1a, h1b, o->Dh1);
    solve_D(D11, D12, D22, o->Jn[0], o->Jn[1], o->DJn);
}

static double force(const plant_t *p, const terms_t *t, int contact)
{
    if (!contact || p->wall == 0.0) return 0.0;
    if (p->wall == 2.0) {
        double f = p->k_w * t->pen + p->c_w * t->pen_d;
        return f > 0.0 ? f : 0.0;
    }
    double a = p->alpha, b = p->beta;
    return ((t->Jn[0] * t->Dh1[0] + t->Jn[1] * t->Dh1[1] + t->pen_dd0 + 2 * a * t->pen_d + b * b * t->pen)
            / (t->Jn[0] * t->DJn[0] + t->Jn[1] * t->DJn[1]));
}

static void rhs(const plant_t *p, const double *Y, const double *tau, int contact, double *dY)
{
    const robot_t *r = &p->r;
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

static double guard(const plant_t *p, const double *Y, int contact)
{
    terms_t t;
    if (p->wall == 0.0) return -1.0;
    terms(p, Y, &t);
    if (p->wall == 1.0 && contact) return -force(p, &t, 1);
    return contact ? -t.pen : t.pen;
}

/* Normal force f the end effector exerts on the wall in state Y
 * (Plant.contact_force). */
double fjr_plant_force(const double *params, const double *Y, int contact)
{
    const plant_t *p = (const plant_t *)params;
    terms_t t;
    terms(p, Y, &t);
    return force(p, &t, contact);
}

/* One classical RK4 step of length h in a fixed contact mode (plant.rk4);
 * writes the new state to out and returns the guard there (Plant.guard). */
double fjr_plant_rk4(const double *params, const double *Y, const double *tau, int contact,
                     double h, double *out)
{
    const plant_t *p = (const plant_t *)params;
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

/* --- controller sample (controller.Controller.update, scalar.ArmJets) ------- */

typedef struct {
    robot_t r;                 /* the controller's ("hat") model */
    double wall, x_w, nx, ny, tx, ty;
    double y_A, y_B, T_move, f0, f_max;
    double kp, kf, phi_p, phi_f, Kd_p, Kd_f;
    double h, cond_max;
    double s9[5][10];          /* Horner coefficients of s9 and its first 4 derivatives */
} ctrl_t;

static double horner(const double *a, double u)
{
    double v = 0.0;
    int i;
    for (i = 0; i < 10; i++) v = v * u + a[i];
    return v;
}

/* trajectory._move: the jet (order <= 4) of a rest-to-rest move */
static void move(const ctrl_t *c, double t, double start, double end, int order, double *jet)
{
    double u = t / c->T_move;
    int k;
    for (k = 0; k <= order; k++) {
        double s = u >= 1.0 ? (k == 0 ? 1.0 : 0.0) : (u > 0.0 ? horner(c->s9[k], u) : 0.0);
        jet[k] = (end - start) * s / pow(c->T_move, k);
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

/* ArmJets._W: the k-th derivative (k <= 2) of W = D q'' + C + Bl q' + J^T F */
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

/* ArmJets._w: the jet (order 2) of w = [-(2 q1' q2' + q2'^2), q1'^2] */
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

/* ArmJets.W: W .. W^(order) (order <= 2) for the force jet F */
static void arm_Ws(const robot_t *r, const arm_t *a, int order, double F[3][2], double W[3][2])
{
    double J[3][4], w[3][2];
    int k;
    for (k = 0; k <= order; k++) arm_J(r, a, k, J[k]);
    arm_w(a, w);
    for (k = 0; k <= order; k++) arm_W(r, a, k, J, w, F, W[k]);
}

/* ArmJets.torque: eq 20 at q'''' = a->q[4] for the force jet F */
static void arm_torque(const robot_t *r, const arm_t *a, double F[3][2], double tau[2])
{
    double W[3][2];
    arm_Ws(r, a, 2, F, W);
    tau[0] = r->Im1 * (a->q[2][0] + W[2][0] / r->k1) + r->bm1 * (a->q[1][0] + W[1][0] / r->k1) + W[0][0];
    tau[1] = r->Im2 * (a->q[2][1] + W[2][1] / r->k2) + r->bm2 * (a->q[1][1] + W[1][1] / r->k2) + W[0][1];
}

/* One sample of Controller.update. state = [I_p1, I_p2, I_f, z_p1, z_p2,
 * z_f, have_previous] (the integrals and the last errors, trapezoid rule);
 * x = [q, q', q'', q'''] row-major (4, 2). out = [tau1, tau2, v1, v2, P_d,
 * f_d, S_p1, S_p2, S_f, e_P1, e_P2, e_f, cond(J)]. Returns 0, or with
 * the state untouched: 2 if an input is not finite, 1 (out[12] = cond) if
 * cond(J) > cond_max. */
int fjr_controller_update(const double *params, double *state, double t, const double *x,
                          double f, double fd, double *out)
{
    const ctrl_t *c = (const ctrl_t *)params;
    const robot_t *r = &c->r;
    int contact = c->wall != 0.0, ndir = contact ? 1 : 2, k, j;
    double dirs[2][2], Xd[5][2], P[5], fdj[3] = {0.0, 0.0, 0.0}, z[4][2], z_f[2] = {0.0, 0.0};
    double X4[2] = {0.0, 0.0}, S_p[2] = {0.0, 0.0}, F[3][2], J[4], v[2];
    double kp = c->kp, kf = c->kf, S_f, f2, b1, b2, det;
    arm_t a;
    for (k = 0; k < 8; k++)
        if (!isfinite(x[k])) return 2;
    if (!isfinite(f) || !isfinite(fd)) return 2;
    arm_jets(r, x, &a);
    arm_J(r, &a, 0, J);
    out[12] = cond_2x2(J);
    if (out[12] > c->cond_max) return 1;
    if (contact) {
        dirs[0][0] = c->tx;
        dirs[0][1] = c->ty;
    } else {
        dirs[0][0] = c->nx;
        dirs[0][1] = c->ny;
        dirs[1][0] = c->tx;
        dirs[1][1] = c->ty;
    }
    if (t < c->T_move) move(c, t, c->y_A, c->y_B, 4, P);          /* trajectory.X_d */
    else move(c, t - c->T_move, c->y_B, c->y_A, 4, P);
    for (k = 0; k < 5; k++) {
        Xd[k][0] = k == 0 ? c->x_w : 0.0;
        Xd[k][1] = P[k];
    }
    for (k = 0; k < 4; k++)
        for (j = 0; j < ndir; j++)
            z[k][j] = (Xd[k][0] - a.X[k][0]) * dirs[j][0] + (Xd[k][1] - a.X[k][1]) * dirs[j][1];
    if (contact) {
        move(c, t, c->f0, c->f_max, 2, fdj);
        z_f[0] = fdj[0] - f;
        z_f[1] = fdj[1] - fd;
    }
    if (state[6] != 0.0) {                                        /* Controller._integrate */
        for (j = 0; j < ndir; j++) state[j] = state[j] + 0.5 * c->h * (state[3 + j] + z[0][j]);
        state[2] = state[2] + 0.5 * c->h * (state[5] + z_f[0]);
    }
    for (j = 0; j < ndir; j++) state[3 + j] = z[0][j];
    state[5] = z_f[0];
    state[6] = 1.0;
    for (j = 0; j < ndir; j++) {
        double P4;
        S_p[j] = (z[3][j] + 4 * kp * z[2][j] + 6 * pow(kp, 2) * z[1][j] + 4 * pow(kp, 3) * z[0][j]
                  + pow(kp, 4) * state[j]);
        P4 = (Xd[4][0] * dirs[j][0] + Xd[4][1] * dirs[j][1] + 4 * kp * z[3][j] + 6 * pow(kp, 2) * z[2][j]
              + 4 * pow(kp, 3) * z[1][j] + pow(kp, 4) * z[0][j] + c->Kd_p * sat(S_p[j] / c->phi_p));
        X4[0] += dirs[j][0] * P4;
        X4[1] += dirs[j][1] * P4;
    }
    S_f = z_f[1] + 2 * kf * z_f[0] + pow(kf, 2) * state[2];
    f2 = fdj[2] + 2 * kf * z_f[1] + pow(kf, 2) * z_f[0] + c->Kd_f * sat(S_f / c->phi_f);
    for (k = 0; k < 3; k++) F[k][0] = F[k][1] = 0.0;
    if (contact) {
        F[0][0] = c->nx * f;  F[0][1] = c->ny * f;
        F[1][0] = c->nx * fd; F[1][1] = c->ny * fd;
        F[2][0] = c->nx * f2; F[2][1] = c->ny * f2;
    }
    b1 = X4[0] - a.X[4][0];                                       /* ArmJets.q4, eq 27 */
    b2 = X4[1] - a.X[4][1];
    det = J[0] * J[3] - J[1] * J[2];
    v[0] = (J[3] * b1 - J[1] * b2) / det;
    v[1] = (J[0] * b2 - J[2] * b1) / det;
    a.q[4][0] = v[0];
    a.q[4][1] = v[1];
    arm_torque(r, &a, F, out);                                    /* eq 20 */
    out[2] = v[0];
    out[3] = v[1];
    out[4] = Xd[0][0] * c->tx + Xd[0][1] * c->ty;
    out[5] = fdj[0];
    out[6] = S_p[0];
    out[7] = S_p[1];
    out[8] = S_f;
    out[9] = z[0][0];
    out[10] = ndir > 1 ? z[0][1] : 0.0;
    out[11] = z_f[0];
    return 0;
}

/* --- transform estimator (estimator.transform, the inverse of T, eq 19) ----- */

typedef struct { robot_t r; double wall, x_w, nx, ny; } transform_t;

/* From the measured y = [q, q', qm, qm', f] (9): out = [q, q', q'', q''']
 * row-major (4, 2), then f'. */
void fjr_transform(const double *params, const double *y, double *out)
{
    const transform_t *p = (const transform_t *)params;
    const robot_t *r = &p->r;
    double n1 = p->nx, n2 = p->ny, f = y[8];
    double F[3][2] = {{n1 * f, n2 * f}, {0.0, 0.0}, {0.0, 0.0}};
    double x[8] = {y[0], y[1], y[2], y[3], 0.0, 0.0, 0.0, 0.0}, W[3][2], J[4];
    double e, D11, D12, D22, rr[2], JTn[2], fd = 0.0;
    arm_t a;
    int i;
    arm_jets(r, x, &a);
    e = r->d2 * a.c2[0];                                          /* ArmJets.D */
    D11 = r->d1 + 2.0 * e;
    D12 = r->d3 + e;
    D22 = r->d3;
    arm_Ws(r, &a, 0, F, W);                                       /* W at q'' = 0 */
    solve_D(D11, D12, D22, r->k1 * (y[4] - y[0]) - W[0][0], r->k2 * (y[5] - y[1]) - W[0][1], x + 4);
    arm_jets(r, x, &a);
    arm_Ws(r, &a, 1, F, W);                                       /* W' at q''' = 0, F' = 0 */
    rr[0] = r->k1 * (y[6] - y[2]) - W[1][0];
    rr[1] = r->k2 * (y[7] - y[3]) - W[1][1];
    arm_J(r, &a, 0, J);
    JTn[0] = J[0] * n1 + J[2] * n2;
    JTn[1] = J[1] * n1 + J[3] * n2;
    if (p->wall != 0.0 && f > 0) {
        double DJ[2], a3 = a.X[3][0] * n1 + a.X[3][1] * n2;
        solve_D(D11, D12, D22, JTn[0], JTn[1], DJ);
        fd = (DJ[0] * rr[0] + DJ[1] * rr[1] + a3) / (JTn[0] * DJ[0] + JTn[1] * DJ[1]);
    }
    solve_D(D11, D12, D22, rr[0] - JTn[0] * fd, rr[1] - JTn[1] * fd, x + 6);
    for (i = 0; i < 8; i++) out[i] = x[i];
    out[8] = fd;
}

/* --- a whole FMU step: the C shim's fast path (fast.h) ---------------------- */

/* Slots of fjr_fast_t.arg, as native.FAST_ARGS names them. */
enum { PL_PARAMS, PL_Y, PL_CONTACT, PL_SCALE, PL_ROWS, PL_CURSOR, PL_LIMITS };
enum { KF_A, KF_B, KF_QD, KF_R, KF_Y, KF_U, KF_X, KF_P, KF_L, KF_SLOTS };
enum { TR_PARAMS, TR_Y, TR_OUT };
enum { CT_PARAMS, CT_STATE, CT_X, CT_OUT };

static const int AS_MEASURED[8] = {0, 1, 4, 5, 2, 3, 6, 7};   /* sensors._AS_MEASURED */

/* FjrPlant.advance and _signals: plant.advance without contact events,
 * then Plant.contact_force, Sensors.measure and scalar.end_effector.
 * Declines an event, a diverged state (Python names it) and an empty
 * noise block (Python draws the next). */
static int plant_step(fjr_fast_t *f, const double *in, double *out, double h)
{
    double **a = f->arg, Y[8], Y1[8], m[9], tau[2] = {in[0], in[1]};
    const robot_t *r = (const robot_t *)a[PL_PARAMS];
    int contact = a[PL_CONTACT][0] != 0.0, n = f->n_sub, i;
    long used = (long)a[PL_CURSOR][0];
    if (used >= (long)a[PL_CURSOR][1]) return FJR_FAST_DECLINED;
    memcpy(Y, a[PL_Y], sizeof Y);
    for (i = 0; i < n; i++) {                /* plant.advance and substep, no event */
        double t_i = (double)i * h / (double)n, t_next = (double)(i + 1) * h / (double)n;
        double h_i = t_next - t_i, left = (t_i + h_i) - t_i;
        if (!(fjr_plant_rk4(a[PL_PARAMS], Y, tau, contact, left, Y1) <= 0.0))
            return FJR_FAST_DECLINED;
        memcpy(Y, Y1, sizeof Y);
    }
    for (i = 0; i < 8; i++)                  /* plant._check_diverged */
        if (!isfinite(Y[i]) || (i >= 4 && fabs(Y[i]) > a[PL_LIMITS][0])) return FJR_FAST_DECLINED;
    memcpy(a[PL_Y], Y, sizeof Y);
    double force = fjr_plant_force(a[PL_PARAMS], Y, contact);
    const double *z = a[PL_ROWS] + 9 * used;
    for (i = 0; i < 9; i++) m[i] = a[PL_SCALE][i] * z[i];
    for (i = 0; i < 8; i++) m[i] += Y[AS_MEASURED[i]];
    m[8] += force;
    a[PL_CURSOR][0] = (double)(used + 1);
    double q1 = Y[0], q12 = Y[0] + Y[1], w1 = Y[4], w12 = Y[4] + Y[5];
    double s1 = sin(q1), c1 = cos(q1), s12 = sin(q12), c12 = cos(q12), l1 = r->l1, l2 = r->l2;
    double signals[23] = {Y[0], Y[1], Y[4], Y[5], Y[2], Y[3], Y[6], Y[7],
                          l1 * c1 + l2 * c12, l1 * s1 + l2 * s12,
                          -l1 * s1 * w1 - l2 * s12 * w12, l1 * c1 * w1 + l2 * c12 * w12,
                          force, (double)contact,
                          m[0], m[1], m[2], m[3], m[4], m[5], m[6], m[7], m[8]};
    memcpy(out, signals, sizeof signals);
    return 0;
}

/* LQE.update after the first sample: the arm's filter on y = [q, q'],
 * u = v, then the force's on y = f, u = 0. */
static int lqe_step(fjr_fast_t *f, const double *in, double *out)
{
    double **arm = f->arg, **frc = f->arg + KF_SLOTS;
    int i;
    if (f->k == 0) return FJR_FAST_DECLINED;  /* the first sample starts the filters */
    for (i = 0; i < 4; i++) arm[KF_Y][i] = in[i];
    arm[KF_U][0] = in[9];
    arm[KF_U][1] = in[10];
    fjr_kf_update(4, 2, 2, arm[KF_A], arm[KF_B], arm[KF_QD], arm[KF_R], arm[KF_Y], arm[KF_U],
                  arm[KF_X], arm[KF_P], arm[KF_L]);
    frc[KF_Y][0] = in[8];
    frc[KF_U][0] = 0.0;
    fjr_kf_update(2, 1, 1, frc[KF_A], frc[KF_B], frc[KF_QD], frc[KF_R], frc[KF_Y], frc[KF_U],
                  frc[KF_X], frc[KF_P], frc[KF_L]);
    for (i = 0; i < 8; i++) out[i] = arm[KF_X][i];
    out[8] = frc[KF_X][0];
    out[9] = frc[KF_X][1];
    return 0;
}

/* Transform.update: y = the nine measured inputs, in their order. */
static int transform_step(fjr_fast_t *f, const double *in, double *out)
{
    double **a = f->arg;
    memcpy(a[TR_Y], in, 9 * sizeof(double));
    fjr_transform(a[TR_PARAMS], a[TR_Y], a[TR_OUT]);
    memcpy(out, a[TR_OUT], 8 * sizeof(double));
    out[8] = in[8];
    out[9] = a[TR_OUT][8];
    return 0;
}

/* FjrController.advance with unchanged gains (a new gain reaches Python
 * first: the shim forwards setting a parameter). Declines a refusal. */
static int controller_step(fjr_fast_t *f, double t, const double *in, double *out)
{
    double **a = f->arg, *o = a[CT_OUT];
    int ndir = ((const ctrl_t *)a[CT_PARAMS])->wall != 0.0 ? 1 : 2;
    memcpy(a[CT_X], in, 8 * sizeof(double));
    if (fjr_controller_update(a[CT_PARAMS], a[CT_STATE], t, a[CT_X], in[8], in[9], o))
        return FJR_FAST_DECLINED;
    double signals[10] = {o[0], o[1], o[2], o[3], o[4], o[5], o[6 + ndir - 1], o[8],
                          o[9 + ndir - 1], o[11]};
    memcpy(out, signals, sizeof signals);
    return 0;
}

/* One communication step from t (fmi.Component._step): the same checks
 * of the communication point and the inputs, then the component's step.
 * The outputs are written only when the step is taken. */
int fjr_fast_step(fjr_fast_t *f, double t, double h)
{
    double in[16], out[32], expected = f->t0 + (double)f->k * f->h;
    int i, declined;
    if (f->n_in > 16 || f->n_out > 32) return FJR_FAST_DECLINED;
    if (fabs(h - f->h) > 1e-9 * f->h || fabs(t - expected) > 1e-9 * fmax(1.0, fabs(expected)))
        return FJR_FAST_DECLINED;
    for (i = 0; i < f->n_in; i++) {
        in[i] = f->reals[f->in_vr[i]];
        if (!isfinite(in[i])) return FJR_FAST_DECLINED;
    }
    /* the samplers' first inputs are link angles: a stretched arm (an
       unconnected q = 0) is Python's to refuse (fmi.stretched) */
    if (f->component != FJR_PLANT && f->n_in >= 2 && sin(in[1]) == 0.0) return FJR_FAST_DECLINED;
    switch (f->component) {
    case FJR_PLANT: declined = plant_step(f, in, out, h); break;
    case FJR_LQE: declined = lqe_step(f, in, out); break;
    case FJR_TRANSFORM: declined = transform_step(f, in, out); break;
    case FJR_CONTROLLER: declined = controller_step(f, t, in, out); break;
    default: declined = FJR_FAST_DECLINED;
    }
    if (declined) return declined;
    for (i = 0; i < f->n_out; i++) f->reals[f->out_vr[i]] = out[i];
    f->k++;
    return 0;
}

/* sizeof(fjr_fast_t), for native.Fast to check its mirror against. */
int fjr_fast_size(void) { return (int)sizeof(fjr_fast_t); }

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
