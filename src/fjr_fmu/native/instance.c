/* A standalone FMU's instance (instance.h): fmi.Component and the slaves
 * of fmus/ in C, call for call, so the standalone FMUs answer as the
 * pythonfmu FMUs do, bit for bit and message for message. Every number
 * comes from the same kernels (kernels.c, arm.c, setup.c, fast.c); what is
 * here is the bookkeeping Python does around them: the variables, the
 * checks of each FMI call, when the model is built and the start outputs
 * computed, the first-step hold, the first sample, and the errors.
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "instance.h"
#include "noise.h"

int fjr_fast_step(fjr_fast_t *f, double t, double h);

enum { OK = 0, FAILED = 1 };

/* --- variables ------------------------------------------------------------- */

static int find(const fjr_description_t *d, const char *name)
{
    int vr;
    for (vr = 0; vr < d->n_vars; vr++)
        if (!strcmp(d->vars[vr].name, name)) return vr;
    return -1;
}

/* the value of parameter or input `name` (a name the description lacks is
   a build error that the tests catch: NaN fails every check) */
static double value(const fjr_instance_t *s, const char *name)
{
    int vr = find(s->d, name);
    return vr < 0 ? NAN : s->values[vr];
}

static const char *text(const fjr_instance_t *s, const char *name)
{
    int vr = find(s->d, name);
    return vr < 0 || !s->strings[vr] ? "" : s->strings[vr];
}

static int choice(const fjr_instance_t *s, const char *name)
{
    int vr = find(s->d, name), i;
    const char *const *c = vr < 0 ? NULL : s->d->vars[vr].choices;
    for (i = 0; c && c[i]; i++)
        if (!strcmp(c[i], text(s, name))) return i;
    return -1;
}

/* --- messages ---------------------------------------------------------------- */

/* Python's repr of a float, as a C string in a rotating buffer (for a few
   in one message) */
static const char *R(double x)
{
    static char buffers[8][40];
    static int next;
    char *b = buffers[next++ % 8];
    fjr_repr(x, b, 40);
    return b;
}

/* The error of a failed call, as fmi.Component._guard logs it:
   "<instance>: <what> failed: <message>"; the status variable 3. */
/* What a failed doStep is called ("step at t = ... s"), written only when
   one fails: Python's repr of t costs more than a step. */
static const char STEP[] = "a step";

int fjr_fail(fjr_instance_t *s, const char *what, const char *fmt, ...)
{
    char text_[FJR_MESSAGE - 256], step_at[96], whole[FJR_MESSAGE];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(text_, sizeof text_, fmt, ap);
    va_end(ap);
    if (what == STEP) {
        snprintf(step_at, sizeof step_at, "step at t = %s s", R(s->step_t));
        what = step_at;
    }
    snprintf(whole, sizeof whole, "%s: %s failed: %s", s->name, what, text_);
    fjr_fmu_names(s->d, whole, s->message, sizeof s->message);
    s->values[s->d->status_vr] = 3;
    if (s->log) s->log(s, 3, s->message);
    return FAILED;
}

static int ok(fjr_instance_t *s)
{
    s->values[s->d->status_vr] = 0;
    return OK;
}

/* --- parameters into the kernels' structs (layout.pack, by name) ------------ */

/* each field by name, as layout.pack fills it (a reordered struct moves nothing) */
static void robot_of(const fjr_instance_t *s, fjr_robot_t *r)
{
    r->l1 = value(s, "robot.l1"), r->l2 = value(s, "robot.l2");
    r->d1 = value(s, "robot.d1"), r->d2 = value(s, "robot.d2"), r->d3 = value(s, "robot.d3");
    r->bl1 = value(s, "robot.bl1"), r->bl2 = value(s, "robot.bl2");
    r->bm1 = value(s, "robot.bm1"), r->bm2 = value(s, "robot.bm2");
    r->k1 = value(s, "robot.k1"), r->k2 = value(s, "robot.k2");
    r->Im1 = value(s, "robot.Im1"), r->Im2 = value(s, "robot.Im2");
}

/* parameters.Robot.with_payload: Payload.inertia_increments added */
static void with_payload(const fjr_instance_t *s, fjr_robot_t *r)
{
    double m = value(s, "payload.m"), a2 = value(s, "payload.a2"), side = value(s, "payload.side");
    double Ib = m * (side * side) / 6.0;
    double dd1 = m * (r->l1 * r->l1 + a2 * a2) + Ib, dd2 = m * r->l1 * a2, dd3 = m * (a2 * a2) + Ib;
    r->d1 = r->d1 + dd1;
    r->d2 = r->d2 + dd2;
    r->d3 = r->d3 + dd3;
}

static void wall_of(const fjr_instance_t *s, fjr_wall_t *w)
{
    w->model = choice(s, "wall.model");
    w->x_w = value(s, "wall.x_w");
    w->k_w = value(s, "wall.k_w");
    w->c_w = value(s, "wall.c_w");
    w->n[0] = 1.0, w->n[1] = 0.0;           /* parameters.Wall.n, t */
    w->t[0] = 0.0, w->t[1] = 1.0;
}

static void task_of(const fjr_instance_t *s, fjr_task_t *t)
{
    t->y_A = value(s, "task.y_A");
    t->y_B = value(s, "task.y_B");
    t->T_move = value(s, "task.T_move");
    t->f0 = value(s, "task.f0");
    t->f_max = value(s, "task.f_max");
    t->t_rest = value(s, "task.t_rest");
}

static const char *const GAINS[6] = {"gains.kp", "gains.kf", "gains.phi_p", "gains.phi_f",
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
static int rest(fjr_instance_t *s, const char *what, const fjr_robot_t *r, int payload,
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
    m->params.integration.substeps = value(s, "integration.substeps");
    m->params.integration.alpha = value(s, "integration.alpha");
    m->params.integration.beta = value(s, "integration.beta");
    m->params.integration.omega_max = value(s, "integration.omega_max");
    for (i = 0; i < 9; i++) m->scale[i] = value(s, sigma[i]);
    fjr_rng_seed(m->rng, (unsigned long long)value(s, "noise.seed"));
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
    double h = value(s, "sampling.h");
    if (choice(s, "estimation.mode") == 0) {              /* transform */
        fjr_transform_model_t *m = &s->core.m.transform;
        memset(m, 0, sizeof *m);
        robot_of(s, &m->params.robot);
        wall_of(s, &m->params.wall);
        s->core.kind = FJR_TRANSFORM;
    } else {                                              /* lqe */
        fjr_lqe_model_t *m = &s->core.m.lqe;
        double q_arm[2] = {value(s, "estimation.q_f1"), value(s, "estimation.q_f2")};
        double r_arm[2] = {value(s, "estimation.r_q"), value(s, "estimation.r_qd")};
        double prior_arm[4] = {r_arm[0], r_arm[1], value(s, "estimation.prior_qdd"),
                               value(s, "estimation.prior_qddd")};
        double q_force = value(s, "estimation.q_force"), r_f = value(s, "estimation.r_f");
        double prior_force[2] = {r_f, value(s, "estimation.prior_fd")};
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
    c->sampling.h = value(s, "sampling.h");
    c->cond_max = s->io->cond_max;
    c->hold[0] = c->robot.k1 * (Y[2] - Y[0]);           /* hold_torque: K (qm0 - q0) */
    c->hold[1] = c->robot.k2 * (Y[3] - Y[1]);
    memcpy(c->s9, s->io->s9, sizeof c->s9);
    s->core.kind = FJR_CONTROLLER;
    return OK;
}

/* fmi.Component._built: every group checked in order, then the model. */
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

/* --- the compiled step's view of the instance (fast.h) ------------------------ */

static void kf_args(fjr_kf_args_t *a, double *A, double *B, double *Qd, double *R, double *y,
                    double *u, double *x, double *P, double *L)
{
    a->A = A, a->B = B, a->Qd = Qd, a->R = R, a->y = y, a->u = u, a->x = x, a->P = P, a->L = L;
}

void fjr_arm_fast(fjr_instance_t *s)
{
    fjr_fast_t *f = &s->fast;
    fjr_core_t *c = &s->core;
    f->reals = s->values;
    f->n_vars = s->d->n_vars;
    f->component = c->kind;
    f->n_in = s->io->n_in, f->n_out = s->io->n_out;
    f->in_vr = s->io->in_vr, f->out_vr = s->io->out_vr;
    f->t0 = c->t0, f->h = c->h, f->k = c->k;
    switch (c->kind) {
    case FJR_PLANT: {
        fjr_plant_model_t *m = &c->m.plant;
        fjr_plant_args_t *a = &s->args.plant;
        a->params = &m->params, a->Y = m->Y, a->contact = m->contact;
        a->scale = m->scale, a->rows = m->rows, a->cursor = m->cursor, a->rng = m->rng;
        f->args = a;
        break;
    }
    case FJR_LQE: {
        fjr_lqe_model_t *m = &c->m.lqe;
        kf_args(&s->args.lqe.arm, m->arm.A, m->arm.B, m->arm.Qd, m->arm.R, m->arm.y, m->arm.u,
                m->arm.x, m->arm.P, m->arm.L);
        kf_args(&s->args.lqe.force, m->force.A, m->force.B, m->force.Qd, m->force.R, m->force.y,
                m->force.u, m->force.x, m->force.P, m->force.L);
        f->args = &s->args.lqe;
        break;
    }
    case FJR_TRANSFORM: {
        fjr_transform_model_t *m = &c->m.transform;
        s->args.transform.params = &m->params, s->args.transform.y = &m->y;
        s->args.transform.out = &m->out;
        f->args = &s->args.transform;
        break;
    }
    default: {
        fjr_controller_model_t *m = &c->m.controller;
        fjr_controller_args_t *a = &s->args.controller;
        a->params = &m->params, a->state = &m->state, a->x = m->x, a->out = &m->out;
        f->args = a;
    }
    }
}

/* The component's outputs from a block laid out as its _out_t (kernels.h). */
static void put_outputs(fjr_instance_t *s, const double *out)
{
    int i;
    for (i = 0; i < s->io->n_out; i++) s->values[s->io->out_vr[i]] = out[i];
}

static double in(const fjr_instance_t *s, int i) { return s->values[s->io->in_vr[i]]; }

/* --- the components' outputs -------------------------------------------------- */

/* A block laid out as an _out_t, every output NaN until the maths sets it:
   an output it forgets shows as NaN (the master stops on it), not as
   whatever the stack held. */
static void unset(double *out, int n)
{
    int i;
    for (i = 0; i < n; i++) out[i] = NAN;
}

/* FjrPlant._signals at the model's state (the compiled step's own). */
static int plant_signals(fjr_instance_t *s, const char *what)
{
    fjr_plant_out_t o;
    if (!fjr_plant_noise_ok(&s->args.plant))
        return fjr_fail(s, what, "the noise generator's state is damaged");
    unset((double *)&o, s->io->n_out);
    fjr_plant_signals(&s->args.plant, &o);
    put_outputs(s, (const double *)&o);
    return OK;
}

static void estimate_outputs(fjr_instance_t *s, const double *x, double f, double fd)
{
    fjr_estimator_out_t o;
    unset((double *)&o, s->io->n_out);
    fjr_estimate_out(x, f, fd, &o);
    put_outputs(s, (const double *)&o);
}

/* ChainKF.update's first call: x from y (orders 0 .. p-1), P the prior
   with R in its measured block, L = 0. */
static void kf_start(int n, int p, int m, const double *y, double *x, double *P, const double *prior,
                     const double *R, double *L)
{
    int c, i, j;
    for (i = 0; i < n * m; i++) x[i] = i < p * m ? y[i] : 0.0;
    for (c = 0; c < m; c++)
        for (i = 0; i < n; i++)
            for (j = 0; j < n; j++)
                P[(c * n + i) * n + j] = i < p && j < p ? R[i * p + j] : prior[i * n + j];
    for (i = 0; i < m * n * p; i++) L[i] = 0.0;
}

/* LQE.update at the first sample, on `m` (the model, or a copy of it). */
static void lqe_first(fjr_instance_t *s, fjr_lqe_model_t *m)
{
    fjr_estimator_in_t in_;
    int i;
    for (i = 0; i < s->io->n_in; i++) ((double *)&in_)[i] = in(s, i);
    for (i = 0; i < 2; i++) m->arm.y[i] = in_.q_meas[i], m->arm.y[2 + i] = in_.qd_meas[i];
    m->force.y[0] = in_.f_meas;
    kf_start(4, 2, 2, m->arm.y, m->arm.x, m->arm.P, m->arm.prior, m->arm.R, m->arm.L);
    kf_start(2, 1, 1, m->force.y, m->force.x, m->force.P, m->force.prior, m->force.R, m->force.L);
    m->started = 1.0;
    estimate_outputs(s, m->arm.x, m->force.x[0], m->force.x[1]);
}

static void transform_now(fjr_instance_t *s, fjr_transform_model_t *m)
{
    fjr_estimator_in_t in_;
    int i;
    for (i = 0; i < s->io->n_in; i++) ((double *)&in_)[i] = in(s, i);
    for (i = 0; i < 2; i++) {
        m->y.q[i] = in_.q_meas[i], m->y.qd[i] = in_.qd_meas[i];
        m->y.qm[i] = in_.qm_meas[i], m->y.qmd[i] = in_.qmd_meas[i];
    }
    m->y.f = in_.f_meas;
    fjr_transform(&m->params, &m->y, &m->out);
    estimate_outputs(s, &m->out.x[0][0], in_.f_meas, m->out.fd);
}

static void controller_outputs(fjr_instance_t *s, const fjr_controller_model_t *m)
{
    fjr_controller_out_t out;
    unset((double *)&out, s->io->n_out);
    fjr_controller_out(&m->params, &m->out, &out);
    put_outputs(s, (const double *)&out);
}

/* "[a, b]" as Python prints a list of floats */
static const char *list2(double a, double b)
{
    static char out[96];
    snprintf(out, sizeof out, "[%s, %s]", R(a), R(b));
    return out;
}

/* Controller.update at t on `m`: the outputs, or the ControllerError. */
static int controller_now(fjr_instance_t *s, fjr_controller_model_t *m, double t, const char *what)
{
    fjr_controller_in_t in_;
    int i, refused;
    for (i = 0; i < s->io->n_in; i++) ((double *)&in_)[i] = in(s, i);
    for (i = 0; i < 2; i++) {
        m->x[i] = in_.q_hat[i], m->x[2 + i] = in_.qd_hat[i];
        m->x[4 + i] = in_.qdd_hat[i], m->x[6 + i] = in_.qddd_hat[i];
    }
    refused = fjr_controller_update(&m->params, &m->state, t, m->x, in_.f_meas, in_.fd_hat, &m->out);
    if (refused == 2) {
        char x[512];
        snprintf(x, sizeof x, "[%s", list2(m->x[0], m->x[1]));
        for (i = 1; i < 4; i++) {
            strncat(x, ", ", sizeof x - strlen(x) - 1);
            strncat(x, list2(m->x[2 * i], m->x[2 * i + 1]), sizeof x - strlen(x) - 1);
        }
        return fjr_fail(s, what, "ControllerError: controller input is not finite: x = %s], f = %s, "
                    "f' = %s", x, R(in_.f_meas), R(in_.fd_hat));
    }
    if (refused)
        return fjr_fail(s, what, "ControllerError: Jacobian is singular at q = %s rad (cond(J) = "
                    "%.3g > %g): the arm is stretched or folded, the end effector cannot be "
                    "steered", list2(m->x[0], m->x[1]), m->out.cond, m->params.cond_max);
    controller_outputs(s, m);
    return OK;
}

/* fmi.stretched: why the sampler cannot take its link angles (input 0, 1
   of its _in_t: q_meas or q_hat), or NULL. */
static const char *stretched(fjr_instance_t *s)
{
    static char why[512];
    const char *name;
    double q1, q2;
    if (!strcmp(s->d->name, "plant")) return NULL;
    name = !strcmp(s->d->name, "estimator") ? "q_meas" : "q_hat";
    q1 = in(s, 0), q2 = in(s, 1);
    if (sin(q2) != 0.0) return NULL;
    snprintf(why, sizeof why, "input %s[1], %s[2] = %s, %s rad is a stretched arm (J(q) "
             "singular): is %s unconnected, or wrong?", name, name, R(q1), R(q2), name);
    return why;
}

/* The slaves' outputs_held: before the first sample, from the parameters. */
static int outputs_held(fjr_instance_t *s)
{
    if (s->core.kind == FJR_CONTROLLER) {
        fjr_controller_model_t *m = &s->core.m.controller;
        fjr_controller_held(&m->params, s->core.t0, &m->out);
        controller_outputs(s, m);
    } else {                                              /* the estimator: the rest at A */
        fjr_robot_t r;
        double Y[8], contact, zero[8] = {0.0}, f0;
        robot_of(s, &r);
        if (rest(s, "initialisation", &r, 0, Y, &contact)) return FAILED;
        f0 = choice(s, "wall.model") != FJR_NONE ? value(s, "task.f0") : 0.0;
        zero[0] = Y[0], zero[1] = Y[1];
        estimate_outputs(s, zero, f0, 0.0);
    }
    return OK;
}

/* The slaves' outputs_at_start: from the start values of the inputs; the
   samplers on a copy of the model, which stays as built. */
static int outputs_at_start(fjr_instance_t *s)
{
    fjr_core_t copy;
    switch (s->core.kind) {
    case FJR_PLANT: return plant_signals(s, "initialisation");
    case FJR_LQE:
        copy.m.lqe = s->core.m.lqe;
        lqe_first(s, &copy.m.lqe);
        return OK;
    case FJR_TRANSFORM:
        copy.m.transform = s->core.m.transform;
        transform_now(s, &copy.m.transform);
        return OK;
    default:
        copy.m.controller = s->core.m.controller;
        return controller_now(s, &copy.m.controller, s->core.t0, "initialisation");
    }
}

/* --- initialisation (fmi.Component._initialise) ------------------------------- */

static int changed(const fjr_instance_t *s, int vr)
{
    if (s->d->vars[vr].type == FJR_T_STRING) {
        const char *a = s->strings[vr] ? s->strings[vr] : "", *b = s->start_strings[vr];
        return !b || strcmp(a, b);
    }
    return memcmp(&s->values[vr], &s->start_values[vr], sizeof(double)) != 0;  /* the bytes */
}

static int parameters_changed(const fjr_instance_t *s)
{
    int vr;
    for (vr = 0; vr < s->d->n_vars; vr++)
        if (s->d->vars[vr].causality == FJR_C_PARAMETER && changed(s, vr)) return 1;
    return 0;
}

static int start_inputs_changed(const fjr_instance_t *s)
{
    int i;
    for (i = 0; i < s->io->n_start; i++)
        if (changed(s, s->io->start_vr[i])) return 1;
    return 0;
}

static void remember_start(fjr_instance_t *s)
{
    int vr;
    memcpy(s->start_values, s->values, sizeof(double) * s->d->n_vars);
    for (vr = 0; vr < s->d->n_vars; vr++) {
        free(s->start_strings[vr]);
        s->start_strings[vr] = s->strings[vr] ? strdup(s->strings[vr]) : NULL;
    }
}

/* The model, built again only when a parameter changed since it was; the
   start outputs, computed again only then or when an input they use
   changed. */
static int initialise(fjr_instance_t *s)
{
    int fresh = s->core.kind < 0 || !s->start_valid || parameters_changed(s);
    if (!fresh && !start_inputs_changed(s)) return OK;
    s->start_valid = 0;
    if (fresh && fjr_build(s, "initialisation")) return FAILED;
    fjr_arm_fast(s);
    if (stretched(s) ? outputs_held(s) : outputs_at_start(s)) return FAILED;
    remember_start(s);
    s->start_valid = 1;
    return OK;
}

int fjr_setup_experiment(fjr_instance_t *s, double start)
{
    s->core.t0 = start;
    return ok(s);
}

int fjr_enter_initialisation(fjr_instance_t *s)
{
    s->initialising = 1;
    return ok(s);
}

int fjr_exit_initialisation(fjr_instance_t *s)
{
    s->initialising = 0;
    return initialise(s) ? FAILED : ok(s);
}

/* --- a communication step (fmi.Component._step and the slaves' advance) ------- */

/* FjrController.advance: gains changed since the last step are checked
   and packed first (they are tunable). */
static int controller_gains(fjr_instance_t *s, const char *what)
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

static int advance(fjr_instance_t *s, double t, double h, const char *what)
{
    fjr_core_t *c = &s->core;
    char msg[1024];
    if (c->kind == FJR_CONTROLLER && controller_gains(s, what)) return FAILED;
    /* ChainKF.update: the filters' first call starts them (a model built again after a
       state restored in initialisation too, whatever k) */
    if (!(c->kind == FJR_LQE && c->m.lqe.started == 0.0)) {
        fjr_arm_fast(s);
        if (!fjr_fast_step(&s->fast, t, h)) return OK;
    }
    switch (c->kind) {
    case FJR_PLANT: {             /* declined: the failure, named as the Python names it */
        fjr_plant_model_t *m = &c->m.plant;
        double tau[2] = {in(s, 0), in(s, 1)};
        if (!fjr_plant_noise_ok(&s->args.plant))
            return fjr_fail(s, what, "the noise generator's state is damaged");
        if (fjr_plant_advance(&m->params, m->Y, m->contact, tau, h, NULL, 0, NULL, msg, sizeof msg))
            return fjr_fail(s, what, "PlantError: %s", msg);
        return plant_signals(s, what);
    }
    case FJR_LQE:
        if (c->m.lqe.started == 0.0) {
            lqe_first(s, &c->m.lqe);
            return OK;
        }
        return fjr_fail(s, what, "the estimator's compiled step declined a sample");
    case FJR_TRANSFORM:
        transform_now(s, &c->m.transform);
        return OK;
    default:
        return controller_now(s, &c->m.controller, t, what);
    }
}

static int check_inputs(fjr_instance_t *s, const char *what)
{
    char names[1024] = "", reprs[1024] = "";
    int i, bad = 0;
    for (i = 0; i < s->d->n_inputs; i++) {
        int vr = s->d->inputs[i];
        if (isfinite(s->values[vr])) continue;
        if (bad++) {
            strncat(names, ", ", sizeof names - strlen(names) - 1);
            strncat(reprs, ", ", sizeof reprs - strlen(reprs) - 1);
        }
        strncat(names, s->d->vars[vr].name, sizeof names - strlen(names) - 1);
        strncat(reprs, R(s->values[vr]), sizeof reprs - strlen(reprs) - 1);
    }
    return bad ? fjr_fail(s, what, "input %s is not finite (%s)", names, reprs) : OK;
}

/* Component._samples: a sampler takes a whole multiple n of its sample
   time sampling.h in one communication step (n samples, the inputs held);
   the plant one step of any size. */
static int samples(fjr_instance_t *s, double h, const char *what, long long *n)
{
    int vr = s->h_vr;
    double h_param;
    *n = 1;
    if (vr < 0) return OK;
    h_param = s->values[vr];
    if (isfinite(h) && h > 0 && h <= FJR_MAX_SAMPLES * h_param) {
        double m = nearbyint(h / h_param);           /* Python's round: half to even */
        *n = m < 1.0 ? 1 : (long long)m;
    }
    if (fabs(h - (double)*n * h_param) > 1e-9 * h_param)
        return fjr_fail(s, what, "step size %s s differs from the sample time sampling.h = %s s "
                        "this component was designed for", R(h), R(h_param));
    return OK;
}

static int step(fjr_instance_t *s, double t, double h, const char *what)
{
    fjr_core_t *c = &s->core;
    double expected;
    long long n, i;
    if (c->kind < 0) return fjr_fail(s, what, "doStep before initialisation finished");
    if (samples(s, h, what, &n)) return FAILED;
    if (c->h == 0.0) c->h = s->h_vr < 0 ? h / (double)n : s->values[s->h_vr];
    expected = c->t0 + (double)c->k * c->h;
    if (fabs(h - (double)n * c->h) > 1e-9 * c->h ||
        fabs(t - expected) > 1e-9 * fmax(1.0, fabs(expected)))
        return fjr_fail(s, what, "unexpected communication point t = %s s, h = %s s: expected t = "
                        "%s s, h = %s s (fixed steps from t0 = %s s)", R(t), R(h), R(expected),
                        R((double)n * c->h), R(c->t0));
    if (check_inputs(s, what)) return FAILED;
    if (stretched(s)) {
        if (c->k != 0) return fjr_fail(s, what, "%s", stretched(s));
        c->held += n;                     /* at t0 the host may not have passed every value yet */
        c->k += n;
        return OK;
    }
    for (i = 0; i < n; i++) {             /* n samples inside the step, the inputs held */
        if (advance(s, i == 0 ? t : c->t0 + (double)c->k * c->h, h / (double)n, what))
            return FAILED;
        c->k++;
    }
    return OK;
}

int fjr_do_step(fjr_instance_t *s, double t, double h)
{
    s->step_t = t;
    return step(s, t, h, STEP) ? FAILED : ok(s);
}

/* --- reading and setting variables ---------------------------------------------- */

static int known(fjr_instance_t *s, int type, const unsigned *vr, size_t n, const char *what)
{
    static const char *const names[] = {"Real", "Integer", "Boolean", "String"};
    size_t i;
    for (i = 0; i < n; i++)
        if (vr[i] >= (unsigned)s->d->n_vars || s->d->vars[vr[i]].type != type) {
            snprintf(s->message, sizeof s->message, "%s: %s failed: no %s variable has the value "
                     "reference %u", s->name, what, names[type], vr[i]);
            if (s->log) s->log(s, 3, s->message);
            return 0;
        }
    return 1;
}

int fjr_get(fjr_instance_t *s, int type, const unsigned *vr, size_t n, double *out)
{
    size_t i;
    if (!known(s, type, vr, n, "reading variables")) return FAILED;
    if (s->initialising)
        for (i = 0; i < n; i++)
            if (s->d->vars[vr[i]].causality == FJR_C_OUTPUT) {
                void (*log)(fjr_instance_t *, int, const char *) = s->log;
                double status = s->values[s->d->status_vr];
                s->log = NULL;              /* reported by exitInitializationMode */
                initialise(s);
                s->log = log;
                s->values[s->d->status_vr] = status;
                break;
            }
    for (i = 0; i < n; i++) out[i] = s->values[vr[i]];
    return OK;
}

int fjr_get_string(fjr_instance_t *s, const unsigned *vr, size_t n, const char **out)
{
    size_t i;
    if (!known(s, FJR_T_STRING, vr, n, "reading variables")) return FAILED;
    for (i = 0; i < n; i++) out[i] = s->strings[vr[i]] ? s->strings[vr[i]] : "";
    return OK;
}

/* Component._check_settable: a fixed parameter may not change once
   initialised. */
static int settable(fjr_instance_t *s, const unsigned *vr, size_t n)
{
    char fixed[1024] = "";
    size_t i;
    int bad = 0;
    if (s->core.kind < 0 || s->initialising) return 1;
    for (i = 0; i < n; i++) {
        const fjr_variable_t *v = &s->d->vars[vr[i]];
        if (v->causality != FJR_C_PARAMETER || v->tunable) continue;
        if (bad++) strncat(fixed, ", ", sizeof fixed - strlen(fixed) - 1);
        strncat(fixed, v->name, sizeof fixed - strlen(fixed) - 1);
    }
    if (!bad) return 1;
    fjr_fail(s, "setting variables", "%s cannot change after initialisation: fixed parameters "
         "(tunable: %s)", fixed, !strcmp(s->d->name, "controller") ? "gains.*" : "none");
    return 0;
}

int fjr_set(fjr_instance_t *s, int type, const unsigned *vr, size_t n, const double *in_)
{
    size_t i;
    if (!known(s, type, vr, n, "setting variables") || !settable(s, vr, n)) return FAILED;
    if (type == FJR_T_REAL)
        for (i = 0; i < n; i++)
            if (s->d->vars[vr[i]].causality == FJR_C_PARAMETER && !isfinite(in_[i]))
                return fjr_fail(s, "setting variables", "%s = %s: not a finite number",
                            s->d->vars[vr[i]].name, R(in_[i]));
    for (i = 0; i < n; i++) s->values[vr[i]] = in_[i];
    return ok(s);
}

int fjr_set_string(fjr_instance_t *s, const unsigned *vr, size_t n, const char *const *in_)
{
    size_t i;
    if (!known(s, FJR_T_STRING, vr, n, "setting variables") || !settable(s, vr, n)) return FAILED;
    for (i = 0; i < n; i++) {
        char *copy = strdup(in_[i] ? in_[i] : "");
        if (!copy) return fjr_fail(s, "setting variables", "out of memory");
        free(s->strings[vr[i]]);
        s->strings[vr[i]] = copy;
    }
    return ok(s);
}

/* --- instances --------------------------------------------------------------------- */

static void start_values(fjr_instance_t *s)
{
    int vr;
    for (vr = 0; vr < s->d->n_vars; vr++) {
        const fjr_variable_t *v = &s->d->vars[vr];
        s->values[vr] = v->type == FJR_T_STRING ? 0.0 : v->start;
        free(s->strings[vr]);
        s->strings[vr] = v->start_string ? strdup(v->start_string) : NULL;
    }
}

void fjr_instance_reset(fjr_instance_t *s)
{
    start_values(s);
    memset(&s->core, 0, sizeof s->core);
    s->core.kind = -1;
    s->initialising = 0;
    s->start_valid = 0;
}

fjr_instance_t *fjr_instance_new(const fjr_description_t *d, const fjr_io_t *io, const char *name,
                                 fjr_log_t *log, void *host)
{
    fjr_instance_t *s = calloc(1, sizeof *s);
    int vr;
    if (!s) return NULL;
    s->d = d, s->io = io, s->log = log, s->host = host;
    s->h_vr = find(d, "sampling.h");
    for (vr = 0; vr < 6; vr++) s->gain_vr[vr] = find(d, GAINS[vr]);
    s->name = strdup(name ? name : "");
    s->values = calloc(d->n_vars, sizeof *s->values);
    s->strings = calloc(d->n_vars, sizeof *s->strings);
    s->start_values = calloc(d->n_vars, sizeof *s->start_values);
    s->start_strings = calloc(d->n_vars, sizeof *s->start_strings);
    if (!s->name || !s->values || !s->strings || !s->start_values || !s->start_strings) {
        fjr_instance_free(s);
        return NULL;
    }
    fjr_instance_reset(s);
    return s;
}

void fjr_instance_free(fjr_instance_t *s)
{
    int vr;
    if (!s) return;
    for (vr = 0; s->strings && s->start_strings && vr < s->d->n_vars; vr++) {
        free(s->strings[vr]);
        free(s->start_strings[vr]);
    }
    free(s->strings);
    free(s->start_strings);
    free(s->values);
    free(s->start_values);
    free((char *)s->name);
    free(s);
}
