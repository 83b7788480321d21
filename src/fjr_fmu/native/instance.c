/* A standalone FMU's instance (instance.h): fmi.Component in C, call for
 * call, so the standalone FMUs answer as the pythonfmu FMUs do, bit for bit
 * and message for message. Every number comes from the same kernels
 * (kernels.c, plant.c, arm.c, setup.c, fast.c), each component's part from
 * component.c and component_step.c (the slaves of fmus/); what is here is
 * the bookkeeping every component shares: the checks of each FMI call,
 * when the model is built and the start outputs computed, the first-step
 * hold, the n samples of a step, and the errors. The variables (by name,
 * read and set) are instance_variables.c's; instance_internal.h is what
 * the two share.
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "instance.h"
#include "instance_internal.h"
#include "noise.h"

int fjr_fast_step(fjr_fast_t *f, double t, double h);

/* --- messages ---------------------------------------------------------------- */

/* Python's repr of a float, as a C string in a rotating buffer (for a few
   in one message) */
const char *fjr_r(double x)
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
        snprintf(step_at, sizeof step_at, "step at t = %s s", fjr_r(s->step_t));
        what = step_at;
    }
    snprintf(whole, sizeof whole, "%s: %s failed: %s", s->name, what, text_);
    fjr_fmu_names(s->d, whole, s->message, sizeof s->message);
    s->values[s->d->status_vr] = 3;
    if (s->log) s->log(s, 3, s->message);
    return FAILED;
}

int ok(fjr_instance_t *s)
{
    s->values[s->d->status_vr] = 0;
    return OK;
}

/* --- initialisation (lifecycle.Lifecycle._initialise) ------------------------------- */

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
int initialise(fjr_instance_t *s)
{
    int fresh = s->core.kind < 0 || !s->start_valid || parameters_changed(s);
    if (!fresh && !start_inputs_changed(s)) return OK;
    s->start_valid = 0;
    if (fresh && fjr_build(s, "initialisation")) return FAILED;
    fjr_arm_fast(s);
    if (fjr_stretched(s) ? fjr_outputs_held(s) : fjr_outputs_at_start(s)) return FAILED;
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

/* --- a communication step (lifecycle.Lifecycle._step and the slaves' advance) ------- */

static int advance(fjr_instance_t *s, double t, double h, const char *what)
{
    fjr_core_t *c = &s->core;
    if (c->kind == FJR_CONTROLLER && fjr_new_gains(s, what)) return FAILED;
    /* ChainKF.update: the filters' first call starts them (a model built again after a
       state restored in initialisation too, whatever k) */
    if (!(c->kind == FJR_LQE && c->m.lqe.started == 0.0)) {
        fjr_arm_fast(s);
        if (!fjr_fast_step(&s->fast, t, h)) return OK;
    }
    return fjr_sample(s, t, h, what);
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
        strncat(reprs, fjr_r(s->values[vr]), sizeof reprs - strlen(reprs) - 1);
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
                        "this component was designed for", fjr_r(h), fjr_r(h_param));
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
                        "%s s, h = %s s (fixed steps from t0 = %s s)", fjr_r(t), fjr_r(h), fjr_r(expected),
                        fjr_r((double)n * c->h), fjr_r(c->t0));
    if (check_inputs(s, what)) return FAILED;
    if (fjr_stretched(s)) {
        if (c->k != 0) return fjr_fail(s, what, "%s", fjr_stretched(s));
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
    s->h_vr = fjr_find(d, "sampling.h");
    for (vr = 0; vr < 6; vr++) s->gain_vr[vr] = fjr_find(d, FJR_GAINS[vr]);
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
