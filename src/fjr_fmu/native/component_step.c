/* The three components' outputs in a standalone FMU instance (instance.h),
 * over the model component.c built: the compiled step's view of it
 * (fjr_arm_fast, fast.h), the outputs at start and held before the first
 * sample (the slaves' outputs_at_start, outputs_held), fmi.stretched, and
 * the samples the compiled step declined (fjr_sample: the estimator's
 * first, the plant's failure, the controller's errors as the Python words
 * them).
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "component.h"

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

double fjr_in(const fjr_instance_t *s, int i) { return s->values[s->io->in_vr[i]]; }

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
    for (i = 0; i < s->io->n_in; i++) ((double *)&in_)[i] = fjr_in(s, i);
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
    for (i = 0; i < s->io->n_in; i++) ((double *)&in_)[i] = fjr_in(s, i);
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
    snprintf(out, sizeof out, "[%s, %s]", fjr_r(a), fjr_r(b));
    return out;
}

/* Controller.update at t on `m`: the outputs, or the ControllerError. */
static int controller_now(fjr_instance_t *s, fjr_controller_model_t *m, double t, const char *what)
{
    fjr_controller_in_t in_;
    int i, refused;
    for (i = 0; i < s->io->n_in; i++) ((double *)&in_)[i] = fjr_in(s, i);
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
                    "f' = %s", x, fjr_r(in_.f_meas), fjr_r(in_.fd_hat));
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
const char *fjr_stretched(fjr_instance_t *s)
{
    static char why[512];
    const char *name;
    double q1, q2;
    if (!strcmp(s->d->name, "plant")) return NULL;
    name = !strcmp(s->d->name, "estimator") ? "q_meas" : "q_hat";
    q1 = fjr_in(s, 0), q2 = fjr_in(s, 1);
    if (sin(q2) != 0.0) return NULL;
    snprintf(why, sizeof why, "input %s[1], %s[2] = %s, %s rad is a stretched arm (J(q) "
             "singular): is %s unconnected, or wrong?", name, name, fjr_r(q1), fjr_r(q2), name);
    return why;
}

/* The slaves' outputs_held: before the first sample, from the parameters. */
int fjr_outputs_held(fjr_instance_t *s)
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
        f0 = fjr_choice(s, "wall.model") != FJR_NONE ? fjr_value(s, "task.f0") : 0.0;
        zero[0] = Y[0], zero[1] = Y[1];
        estimate_outputs(s, zero, f0, 0.0);
    }
    return OK;
}

/* The slaves' outputs_at_start: from the start values of the inputs; the
   samplers on a copy of the model, which stays as built. */
int fjr_outputs_at_start(fjr_instance_t *s)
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

/* The slaves' advance for a sample the compiled step declined (fast.h):
   the estimator's first, the plant's failure, named as the Python names it. */
int fjr_sample(fjr_instance_t *s, double t, double h, const char *what)
{
    fjr_core_t *c = &s->core;
    char msg[1024];
    switch (c->kind) {
    case FJR_PLANT: {             /* declined: the failure, named as the Python names it */
        fjr_plant_model_t *m = &c->m.plant;
        double tau[2] = {fjr_in(s, 0), fjr_in(s, 1)};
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

