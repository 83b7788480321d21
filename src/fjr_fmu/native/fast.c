/* The FMUs' fast path, the compiled step (fast.h has its rules): one whole
 * FMU step, what the slaves in fmus/ do in Python, made of the kernels of
 * kernels.c, with the same checks of the communication point and the
 * inputs as fjr_fmu.fmu.lifecycle.Lifecycle._step. The FMU variables it reads
 * and writes are kernels.h's _in_t and _out_t, mapped by name
 * (fjr_fmu.fmu.fast); its arrays are the _args_t.
 *
 * Compiled with kernels.c, plant.c, plant_advance.c, arm.c into one library
 * (fjr_fmu.native).
 */
#include <math.h>
#include <string.h>

#include "fast.h"
#include "fjr_math.h"
#include "kernels.h"
#include "master.h"
#include "noise.h"

/* --- a whole FMU step: the C shim's fast path (fast.h) ---------------------- */

/* The step's inputs and outputs as the FMU's variables (kernels.h), read
 * and written through fjr_fast_t.in_vr, out_vr by fjr_fast_step. */
typedef union {
    fjr_plant_in_t plant;
    fjr_estimator_in_t estimator;
    fjr_controller_in_t controller;
    double v[FJR_FAST_MAX];
} fast_in_t;
typedef union {
    fjr_plant_out_t plant;
    fjr_estimator_out_t estimator;
    fjr_controller_out_t controller;
    double v[FJR_FAST_MAX];
} fast_out_t;

static const int AS_MEASURED[8] = {0, 1, 4, 5, 2, 3, 6, 7};   /* sensors._AS_MEASURED */

/* FjrPlant._signals: Plant.contact_force, Sensors.measure (which draws
 * the next block of noise when one is used up, Sensors.draw) and
 * Plant.end_effector, at the state in a. The cursor and, for a new block,
 * the generator's state must have been checked. */
void fjr_plant_signals(const fjr_plant_args_t *a, fjr_plant_out_t *o)
{
    const fjr_plant_t *p = a->params;
    const double *Y = a->Y;
    int contact = a->contact[0] != 0.0, i;
    long used = (long)a->cursor[0], size = (long)a->cursor[1];
    double m[9], X[4], force = fjr_plant_force(p, Y, contact);
    const double *z;
    if (used == size) {                      /* Sensors.draw: the next block */
        fjr_rng_normals(a->rng, a->rows, 9 * size);
        used = 0;
    }
    z = a->rows + 9 * used;                  /* in sensors.Measurement order */
    for (i = 0; i < 9; i++) m[i] = a->scale[i] * z[i];
    for (i = 0; i < 8; i++) m[i] += Y[AS_MEASURED[i]];
    m[8] += force;
    a->cursor[0] = (double)(used + 1);
    fjr_plant_end_effector(p, Y, X);
    for (i = 0; i < 2; i++) {
        o->q[i] = Y[i];
        o->qm[i] = Y[2 + i];
        o->qd[i] = Y[4 + i];
        o->qmd[i] = Y[6 + i];
        o->q_meas[i] = m[i];
        o->qd_meas[i] = m[2 + i];
        o->qm_meas[i] = m[4 + i];
        o->qmd_meas[i] = m[6 + i];
    }
    o->x = X[0];
    o->y = X[1];
    o->xd = X[2];
    o->yd = X[3];
    o->f = force;
    o->contact = (double)contact;
    o->f_meas = m[8];
}

/* Whether the noise of a can be read: the cursor within the block, and
 * for a new block the generator's state (Sensors.check_state). A restored
 * state was checked: here it is a guard, not the rule. */
int fjr_plant_noise_ok(const fjr_plant_args_t *a)
{
    if (!(a->cursor[0] >= 0.0 && a->cursor[0] <= a->cursor[1] && a->cursor[0] == floor(a->cursor[0])))
        return 0;
    return !(a->cursor[0] == a->cursor[1] && fjr_rng_check(a->rng));
}

/* FjrPlant.advance: plant.advance (its contact events included), then its
 * signals. Declines a failed step (Python takes it again and names the
 * failure) and noise it cannot read, before it changes anything. */
static int plant_step(fjr_fast_t *f, const fjr_plant_in_t *in, fjr_plant_out_t *o, double h)
{
    const fjr_plant_args_t *a = f->args;
    if (!fjr_plant_noise_ok(a)) return FJR_FAST_DECLINED;
    if (fjr_plant_advance(a->params, a->Y, a->contact, in->tau, h, NULL, 0, NULL, NULL, 0))
        return FJR_FAST_DECLINED;            /* a->Y, a->contact untouched */
    fjr_plant_signals(a, o);
    return 0;
}

/* ChainKF.update after the first call, on the arrays of a->. */
static void kf_update(const fjr_kf_args_t *kf, int n, int p, int m)
{
    fjr_kf_update(n, p, m, kf->A, kf->B, kf->Qd, kf->R, kf->y, kf->u, kf->x, kf->P, kf->L);
}

/* x_hat of the estimate's (4, 2) row-major jet, as the FMU's outputs */
void fjr_estimate_out(const double *x, double f, double fd, fjr_estimator_out_t *o)
{
    int i;
    for (i = 0; i < 2; i++) {
        o->q_hat[i] = x[i];
        o->qd_hat[i] = x[2 + i];
        o->qdd_hat[i] = x[4 + i];
        o->qddd_hat[i] = x[6 + i];
    }
    o->f_hat = f;
    o->fd_hat = fd;
}

/* LQE.update after the first sample: the arm's filter on y = [q, q'],
 * u = v, then the force's on y = f, u = 0. */
static int lqe_step(fjr_fast_t *f, const fjr_estimator_in_t *in, fjr_estimator_out_t *o)
{
    const fjr_lqe_args_t *a = f->args;
    int i;
    if (f->k == 0) return FJR_FAST_DECLINED;  /* the first sample starts the filters */
    for (i = 0; i < 2; i++) {                 /* y (2 orders, 2 joints) row-major */
        a->arm.y[i] = in->q_meas[i];
        a->arm.y[2 + i] = in->qd_meas[i];
        a->arm.u[i] = in->v[i];
    }
    kf_update(&a->arm, 4, 2, 2);
    a->force.y[0] = in->f_meas;
    a->force.u[0] = 0.0;
    kf_update(&a->force, 2, 1, 1);
    fjr_estimate_out(a->arm.x, a->force.x[0], a->force.x[1], o);
    return 0;
}

/* Transform.update on the measured inputs. */
static int transform_step(fjr_fast_t *f, const fjr_estimator_in_t *in, fjr_estimator_out_t *o)
{
    const fjr_transform_args_t *a = f->args;
    int i;
    for (i = 0; i < 2; i++) {
        a->y->q[i] = in->q_meas[i];
        a->y->qd[i] = in->qd_meas[i];
        a->y->qm[i] = in->qm_meas[i];
        a->y->qmd[i] = in->qmd_meas[i];
    }
    a->y->f = in->f_meas;
    fjr_transform(a->params, a->y, a->out);
    fjr_estimate_out(&a->out->x[0][0], in->f_meas, a->out->fd, o);
    return 0;
}

/* controller_signals: a sample's outputs, S_p and e_P along the path (the
 * last position direction: the tangent, also in free motion). */
void fjr_controller_out(const fjr_controller_t *c, const fjr_sample_t *s, fjr_controller_out_t *o)
{
    int ndir = c->wall.model != FJR_NONE ? 1 : 2;
    memcpy(o->tau, s->tau, sizeof o->tau);
    memcpy(o->v, s->v, sizeof o->v);
    o->P_d = s->P_d;
    o->f_d = s->f_d;
    o->S_p = s->S_p[ndir - 1];
    o->S_f = s->S_f;
    o->e_P = s->e_P[ndir - 1];
    o->e_f = s->e_f;
    o->P_d_dot = s->P_d_dot;
}

/* FjrController.advance with unchanged gains (a new gain reaches Python
 * first: the shim forwards setting a parameter). Declines a refusal. */
static int controller_step(fjr_fast_t *f, double t, const fjr_controller_in_t *in,
                           fjr_controller_out_t *o)
{
    const fjr_controller_args_t *a = f->args;
    const fjr_sample_t *s = a->out;
    int i;
    for (i = 0; i < 2; i++) {
        a->x[i] = in->q_hat[i];
        a->x[2 + i] = in->qd_hat[i];
        a->x[4 + i] = in->qdd_hat[i];
        a->x[6 + i] = in->qddd_hat[i];
    }
    if (fjr_controller_update(a->params, a->state, t, a->x, in->f_meas, in->fd_hat, a->out))
        return FJR_FAST_DECLINED;
    fjr_controller_out(a->params, s, o);
    return 0;
}

/* One communication step from t (lifecycle.Lifecycle._step): the same checks
 * of the communication point and the inputs, then the component's step.
 * The outputs are written only when the step is taken. */
int fjr_fast_step(fjr_fast_t *f, double t, double h)
{
    fast_in_t in;
    fast_out_t out;
    double expected = f->t0 + (double)f->k * f->h;
    int i, declined;
    if (f->n_in > FJR_FAST_MAX || f->n_out > FJR_FAST_MAX) return FJR_FAST_DECLINED;
    if (fabs(h - f->h) > 1e-9 * f->h || fabs(t - expected) > 1e-9 * fmax(1.0, fabs(expected)))
        return FJR_FAST_DECLINED;
    for (i = 0; i < f->n_in; i++) {
        in.v[i] = f->reals[f->in_vr[i]];
        if (!isfinite(in.v[i])) return FJR_FAST_DECLINED;
    }
    /* the samplers' link angles: a stretched arm (an unconnected q = 0) is
       Python's to refuse (fmi.stretched) */
    if ((f->component == FJR_LQE || f->component == FJR_TRANSFORM) && fjr_sin(in.estimator.q_meas[1]) == 0.0)
        return FJR_FAST_DECLINED;
    if (f->component == FJR_CONTROLLER && fjr_sin(in.controller.q_hat[1]) == 0.0) return FJR_FAST_DECLINED;
    for (i = 0; i < f->n_out; i++) out.v[i] = NAN;   /* an output the step forgets shows */
    switch (f->component) {
    case FJR_PLANT: declined = plant_step(f, &in.plant, &out.plant, h); break;
    case FJR_LQE: declined = lqe_step(f, &in.estimator, &out.estimator); break;
    case FJR_TRANSFORM: declined = transform_step(f, &in.estimator, &out.estimator); break;
    case FJR_CONTROLLER: declined = controller_step(f, t, &in.controller, &out.controller); break;
    default: declined = FJR_FAST_DECLINED;
    }
    if (declined) return declined;
    for (i = 0; i < f->n_out; i++) f->reals[f->out_vr[i]] = out.v[i];
    f->k++;
    return 0;
}

/* sizeof each struct of kernels.h, fast.h and master.h, for fjr_fmu.layout to check
 * its reading of them against; 0 for a name it does not know. */
size_t fjr_sizeof(const char *name)
{
#define SIZE(type) if (!strcmp(name, #type)) return sizeof(type)
    SIZE(fjr_robot_t); SIZE(fjr_wall_t); SIZE(fjr_task_t); SIZE(fjr_gains_t);
    SIZE(fjr_sampling_t); SIZE(fjr_integration_t); SIZE(fjr_plant_t); SIZE(fjr_event_t);
    SIZE(fjr_transform_t);
    SIZE(fjr_measurement_t); SIZE(fjr_estimate_t); SIZE(fjr_controller_t);
    SIZE(fjr_controller_state_t); SIZE(fjr_sample_t); SIZE(fjr_plant_in_t); SIZE(fjr_plant_out_t);
    SIZE(fjr_estimator_in_t); SIZE(fjr_estimator_out_t); SIZE(fjr_controller_in_t);
    SIZE(fjr_controller_out_t); SIZE(fjr_plant_args_t); SIZE(fjr_kf_args_t);
    SIZE(fjr_lqe_args_t); SIZE(fjr_transform_args_t); SIZE(fjr_controller_args_t);
    SIZE(fjr_fast_t); SIZE(fjr_feed_t); SIZE(fjr_other_read_t); SIZE(fjr_slave_t);
    SIZE(fjr_plan_t); SIZE(fjr_stop_t);
#undef SIZE
    return 0;
}

