/* The three components' part of a standalone FMU instance (instance.h):
 * the slaves of fmus/ in C. This file: their parameters into the kernels'
 * structs (by name, as layout.pack), the model each builds, and the
 * controller's tunable gains packed anew. component_step.c: the compiled
 * step's view of the model and the components' outputs (at start, held,
 * and of a sample the compiled step declined); component.h what the two
 * share. instance.c is the part every component shares (fmi.Component).
 */
#include <math.h>
#include <string.h>

#include "component.h"
#include "noise.h"

/* --- parameters into the kernels' structs (layout.pack, by name) ------------ */

/* each field by name, as layout.pack fills it (a reordered struct moves nothing) */
void robot_of(const fjr_instance_t *s, fjr_robot_t *r)
{
    r->l1 = fjr_value(s, "robot.l1"), r->l2 = fjr_value(s, "robot.l2");
    r->d1 = fjr_value(s, "robot.d1"), r->d2 = fjr_value(s, "robot.d2"), r->d3 = fjr_value(s, "robot.d3");
    r->bl1 = fjr_value(s, "robot.bl1"), r->bl2 = fjr_value(s, "robot.bl2");
    r->bm1 = fjr_value(s, "robot.bm1"), r->bm2 = fjr_value(s, "robot.bm2");
    r->k1 = fjr_value(s, "robot.k1"), r->k2 = fjr_value(s, "robot.k2");
    r->Im1 = fjr_value(s, "robot.Im1"), r->Im2 = fjr_value(s, "robot.Im2");
}

/* parameters.Robot.with_payload: Payload.inertia_increments added */
static void with_payload(const fjr_instance_t *s, fjr_robot_t *r)
{
    double m = fjr_value(s, "payload.m"), a2 = fjr_value(s, "payload.a2"), side = fjr_value(s, "payload.side");
    double Ib = m * (side * side) / 6.0;
    double dd1 = m * (r->l1 * r->l1 + a2 * a2) + Ib, dd2 = m * r->l1 * a2, dd3 = m * (a2 * a2) + Ib;
    r->d1 = r->d1 + dd1;
    r->d2 = r->d2 + dd2;
    r->d3 = r->d3 + dd3;
}

static void wall_of(const fjr_instance_t *s, fjr_wall_t *w)
{
    w->model = fjr_choice(s, "wall.model");
    w->x_w = fjr_value(s, "wall.x_w");
    w->k_w = fjr_value(s, "wall.k_w");
    w->c_w = fjr_value(s, "wall.c_w");
    w->n[0] = 1.0, w->n[1] = 0.0;           /* parameters.Wall.n, t */
    w->t[0] = 0.0, w->t[1] = 1.0;
}

static void task_of(const fjr_instance_t *s, fjr_task_t *t)
{
    t->y_A = fjr_value(s, "task.y_A");
    t->y_B = fjr_value(s, "task.y_B");
    t->T_move = fjr_value(s, "task.T_move");
    t->f0 = fjr_value(s, "task.f0");
    t->f_max = fjr_value(s, "task.f_max");
    t->t_rest = fjr_value(s, "task.t_rest");
}

const char *const FJR_GAINS[6] = {"gains.kp", "gains.kf", "gains.phi_p", "gains.phi_f",
                                     "gains.Kd_p", "gains.Kd_f"};

/* the gains by the value references found once (they are read every step) */
static void gains_of(const fjr_instance_t *s, fjr_gains_t *g)
{
    double v[6];
    int i;
    for (i = 0; i < 6; i++) v[i] = s->gain_vr[i] < 0 ? NAN : s->values[s->gain_vr[i]];
    g->kp = v[0], g->kf = v[1], g->phi_p = v[2], g->phi_f = v[3], g->Kd_p = v[4], g->Kd_f = v[5];
}

/* The rest state at A of (robot, wall, task): Setup's checks first, as
   Setup(...) makes them in Python. */
int rest(fjr_instance_t *s, const char *what, const fjr_robot_t *r, int payload,
         double Y[8], double *contact)
{
    char msg[1024];
    fjr_wall_t w;
    fjr_task_t t;
    if (fjr_check_setup(s->d, s->values, (const char *const *)s->strings, payload, msg, sizeof msg))
        return fjr_fail(s, what, "%s", msg);
    wall_of(s, &w);
    task_of(s, &t);
    if (fjr_rest_state(r, &w, &t, Y, contact, msg, sizeof msg))
        return fjr_fail(s, what, "ValueError: %s", msg);
    return OK;
}

/* --- building the model (the slaves' build) ---------------------------------- */

static int build_plant(fjr_instance_t *s, const char *what)
{
    fjr_plant_model_t *m = &s->core.m.plant;
    static const char *const sigma[9] = {"noise.sigma_q", "noise.sigma_q", "noise.sigma_qd",
                                         "noise.sigma_qd", "noise.sigma_qm", "noise.sigma_qm",
                                         "noise.sigma_qmd", "noise.sigma_qmd", "noise.sigma_f"};
    int i;
    memset(m, 0, sizeof *m);
    robot_of(s, &m->params.robot);
    with_payload(s, &m->params.robot);
    if (rest(s, what, &m->params.robot, 1, m->Y, m->contact)) return FAILED;
    wall_of(s, &m->params.wall);
    m->params.integration.substeps = fjr_value(s, "integration.substeps");
    m->params.integration.alpha = fjr_value(s, "integration.alpha");
    m->params.integration.beta = fjr_value(s, "integration.beta");
    m->params.integration.omega_max = fjr_value(s, "integration.omega_max");
    for (i = 0; i < 9; i++) m->scale[i] = fjr_value(s, sigma[i]);
    fjr_rng_seed(m->rng, (unsigned long long)fjr_value(s, "noise.seed"));
    m->cursor[0] = m->cursor[1] = FJR_NOISE_BLOCK;       /* drawn at the first reading */
    s->core.kind = FJR_PLANT;
    return OK;
}

/* ChainKF.__init__: A, B, Qd per channel, R and the prior, from the chain of
   `order` measured to order p, for m channels of densities q[c]. */
static void chain(int order, int p, int m, double h, const double *q, const double *r_std,
                  const double *prior_std, double *A, double *B, double *Qd, double *R, double *prior)
{
    double unit[16];
    int c, i, j, n = order;
    fjr_chain_matrices(order, h, A, B, unit);
    for (c = 0; c < m; c++)
        for (i = 0; i < n * n; i++) Qd[c * n * n + i] = q[c] * unit[i];
    for (i = 0; i < p; i++)
        for (j = 0; j < p; j++) R[i * p + j] = i == j ? r_std[i] * r_std[i] : 0.0;      /* numpy's ** 2: x * x */
    for (i = 0; i < n; i++)
        for (j = 0; j < n; j++) prior[i * n + j] = i == j ? prior_std[i] * prior_std[i] : 0.0;
}

static int build_estimator(fjr_instance_t *s)
{
    double h = fjr_value(s, "sampling.h");
    if (fjr_choice(s, "estimation.mode") == 0) {              /* transform */
        fjr_transform_model_t *m = &s->core.m.transform;
        memset(m, 0, sizeof *m);
        robot_of(s, &m->params.robot);
        wall_of(s, &m->params.wall);
        s->core.kind = FJR_TRANSFORM;
    } else {                                              /* lqe */
        fjr_lqe_model_t *m = &s->core.m.lqe;
        double q_arm[2] = {fjr_value(s, "estimation.q_f1"), fjr_value(s, "estimation.q_f2")};
        double r_arm[2] = {fjr_value(s, "estimation.r_q"), fjr_value(s, "estimation.r_qd")};
        double prior_arm[4] = {r_arm[0], r_arm[1], fjr_value(s, "estimation.prior_qdd"),
                               fjr_value(s, "estimation.prior_qddd")};
        double q_force = fjr_value(s, "estimation.q_force"), r_f = fjr_value(s, "estimation.r_f");
        double prior_force[2] = {r_f, fjr_value(s, "estimation.prior_fd")};
        memset(m, 0, sizeof *m);
        chain(4, 2, 2, h, q_arm, r_arm, prior_arm, m->arm.A, m->arm.B, m->arm.Qd, m->arm.R,
              m->arm.prior);
        chain(2, 1, 1, h, &q_force, &r_f, prior_force, m->force.A, m->force.B, m->force.Qd,
              m->force.R, m->force.prior);
        s->core.kind = FJR_LQE;
    }
    return OK;
}

static int build_controller(fjr_instance_t *s, const char *what)
{
    fjr_controller_model_t *m = &s->core.m.controller;
    fjr_controller_t *c = &m->params;
    double Y[8], contact;
    memset(m, 0, sizeof *m);
    robot_of(s, &c->robot);
    if (rest(s, what, &c->robot, 0, Y, &contact)) return FAILED;
    wall_of(s, &c->wall);
    task_of(s, &c->task);
    gains_of(s, &c->gains);
    c->sampling.h = fjr_value(s, "sampling.h");
    c->cond_max = s->io->cond_max;
    c->hold[0] = c->robot.k1 * (Y[2] - Y[0]);           /* hold_torque: K (qm0 - q0) */
    c->hold[1] = c->robot.k2 * (Y[3] - Y[1]);
    memcpy(c->s9, s->io->s9, sizeof c->s9);
    s->core.kind = FJR_CONTROLLER;
    return OK;
}

/* lifecycle.Lifecycle._built: every group checked in order, then the model. */
int fjr_build(fjr_instance_t *s, const char *what)
{
    char msg[1024];
    s->core.kind = -1;
    if (fjr_check_groups(s->d, s->values, (const char *const *)s->strings, msg, sizeof msg))
        return fjr_fail(s, what, "%s", msg);
    if (!strcmp(s->d->name, "plant")) return build_plant(s, what);
    if (!strcmp(s->d->name, "estimator")) return build_estimator(s);
    return build_controller(s, what);
}

/* FjrController.advance: gains changed since the last step are checked
   and packed first (they are tunable). */
int fjr_new_gains(fjr_instance_t *s, const char *what)
{
    fjr_gains_t g;
    char msg[1024];
    gains_of(s, &g);
    if (!memcmp(&g, &s->core.m.controller.params.gains, sizeof g)) return OK;
    if (fjr_check_groups(s->d, s->values, (const char *const *)s->strings, msg, sizeof msg))
        return fjr_fail(s, what, "%s", msg);
    s->core.m.controller.params.gains = g;
    return OK;
}
