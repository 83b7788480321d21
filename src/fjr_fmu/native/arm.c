/* The arm's kernels in C (the companion of kernels.c, compiled with it):
 * the controller's sample (controller.Controller.update) and the transform
 * estimator (estimator.transform, eq 19), both on the jets of the arm
 * (model/arm.py's X, J, D, C, W), spelled out in floats. See kernels.c for
 * how the two stand to the Python reference.
 */
#include <math.h>
#include <string.h>

#include "fjr_math.h"
#include "kernels.h"
#include "small.h"

typedef fjr_robot_t robot_t;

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
        jet[k] = (end - start) * s / fjr_powi(T, k);
    }
    jet[0] += start;
}

static void sin_cos_jet(const double *u, int n, double *s, double *c)
{
    fjr_sincos(u[0], &s[0], &c[0]);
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
    double tm = t - task->t_rest;                                 /* time into the task */
    if (tm < task->T_move) move(c, tm, task->y_A, task->y_B, 4, P);  /* trajectory.X_d */
    else move(c, tm - task->T_move, task->y_B, task->y_A, 4, P);
    for (k = 0; k < 5; k++) {
        Xd[k][0] = k == 0 ? c->wall.x_w : 0.0;
        Xd[k][1] = P[k];
    }
    for (k = 0; k < 4; k++)
        for (j = 0; j < ndir; j++)
            z[k][j] = (Xd[k][0] - a.X[k][0]) * dirs[j][0] + (Xd[k][1] - a.X[k][1]) * dirs[j][1];
    if (contact) {
        move(c, tm, task->f0, task->f_max, 2, fdj);
        z_f[0] = fdj[0] - f;
        z_f[1] = fdj[1] - fd;
    }
    if (tm < 0.0) {                     /* the rest at A: the preload held open loop */
        out->tau[0] = c->hold[0];
        out->tau[1] = c->hold[1];
        out->v[0] = out->v[1] = 0.0;
        out->P_d = Xd[0][0] * tg[0] + Xd[0][1] * tg[1];
        out->P_d_dot = Xd[1][0] * tg[0] + Xd[1][1] * tg[1];
        out->f_d = fdj[0];
        out->S_p[0] = out->S_p[1] = out->S_f = 0.0;
        out->e_P[0] = z[0][0];
        out->e_P[1] = ndir > 1 ? z[0][1] : 0.0;
        out->e_f = z_f[0];
        return 0;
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
        S_p[j] = (z[3][j] + 4 * kp * z[2][j] + 6 * fjr_powi(kp, 2) * z[1][j] + 4 * fjr_powi(kp, 3) * z[0][j]
                  + fjr_powi(kp, 4) * s->I_p[j]);
        P4 = (Xd[4][0] * dirs[j][0] + Xd[4][1] * dirs[j][1] + 4 * kp * z[3][j] + 6 * fjr_powi(kp, 2) * z[2][j]
              + 4 * fjr_powi(kp, 3) * z[1][j] + fjr_powi(kp, 4) * z[0][j] + g->Kd_p * sat(S_p[j] / g->phi_p));
        X4[0] += dirs[j][0] * P4;
        X4[1] += dirs[j][1] * P4;
    }
    S_f = z_f[1] + 2 * kf * z_f[0] + fjr_powi(kf, 2) * s->I_f;
    f2 = fdj[2] + 2 * kf * z_f[1] + fjr_powi(kf, 2) * z_f[0] + g->Kd_f * sat(S_f / g->phi_f);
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

/* FjrController.outputs_held: before its first sample the controller shows
 * the torque that holds the arm at A (c->hold), v = 0, and the desired
 * position, rate and force at t; its surfaces and errors are 0. */
void fjr_controller_held(const fjr_controller_t *c, double t, fjr_sample_t *out)
{
    const fjr_task_t *task = &c->task;
    const double *tg = c->wall.t;
    double tm = t - task->t_rest, P[5], fdj[3] = {0.0, 0.0, 0.0};
    if (tm < task->T_move) move(c, tm, task->y_A, task->y_B, 1, P);   /* trajectory.X_d */
    else move(c, tm - task->T_move, task->y_B, task->y_A, 1, P);
    if (c->wall.model != FJR_NONE) move(c, tm, task->f0, task->f_max, 0, fdj);
    memset(out, 0, sizeof *out);
    out->tau[0] = c->hold[0];
    out->tau[1] = c->hold[1];
    out->P_d = c->wall.x_w * tg[0] + P[0] * tg[1];
    out->P_d_dot = 0.0 * tg[0] + P[1] * tg[1];
    out->f_d = fdj[0];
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
