/* The master's fixed-step loop (master.h): what cosim/algorithm.py and
 * cosim/transfer.py do per step, in C, so that a step costs the FMUs' own
 * calls and little more. Bit for bit the Python loop: the same calls in
 * the same order with the same arguments, the same time arithmetic. */
#include <math.h>
#include <time.h>

#include "master.h"

#define FMI2_WARNING 1

/* for plan->spent (benchmarks): the time now, and its sum per phase */
static double clock_now(const fjr_plan_t *p)
{
    struct timespec ts;
    if (!p->spent) return 0.0;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static void spent(const fjr_plan_t *p, int phase, double since)
{
    if (p->spent) p->spent[phase] += clock_now(p) - since;
}

static double time_at(const fjr_plan_t *p, long long k)
{
    if (p->nanoseconds) return (double)(p->t0_ns + k * p->h_ns) / 1e9;
    return p->t0 + (double)k * p->h;
}

static int failed(fjr_stop_t *stop, int slave, int phase, int status)
{
    stop->slave = slave;
    stop->call = 0;
    stop->phase = phase;
    stop->status = status;
    return 1;
}

/* The inputs of slave i for the step: identity feeds, then transformed ones. */
static int feed(const fjr_plan_t *p, int i, fjr_stop_t *stop)
{
    const fjr_slave_t *s = &p->slaves[i];
    int f, j, status, pass;
    double since = clock_now(p);
    stop->current = i;                /* for guard.c */
    for (pass = 0; pass < 2; pass++)
        for (f = 0; f < s->n_feeds; f++) {
            const fjr_feed_t *d = &s->feeds[f];
            const double *values = d->source;
            if ((d->factor != NULL) != pass) continue;
            if (pass) {
                for (j = 0; j < d->n; j++) {
                    d->scratch[j] = d->source[j] * d->factor[j];
                    d->scratch[j] = d->scratch[j] + d->offset[j];
                }
                values = d->scratch;
            }
            status = s->set_real(s->component, d->vr, (size_t)d->n, values);
            if (status > FMI2_WARNING) return failed(stop, i, FJR_FEEDING, status);
        }
    spent(p, FJR_FEEDING, since);
    return 0;
}

static int step(const fjr_plan_t *p, int i, double t, double h, fjr_stop_t *stop)
{
    const fjr_slave_t *s = &p->slaves[i];
    double since = clock_now(p);
    stop->current = i;                /* for guard.c */
    int status = s->do_step(s->component, t, h, 1);
    spent(p, FJR_STEPPING, since);
    return status > FMI2_WARNING ? failed(stop, i, FJR_STEPPING, status) : 0;
}

/* Slave i's values at the new communication point, checked finite. */
static int read_outputs(const fjr_plan_t *p, int i, fjr_stop_t *stop)
{
    const fjr_slave_t *s = &p->slaves[i];
    int r, j, status;
    double since = clock_now(p);
    stop->current = i;                /* for guard.c */
    if (s->n_read) {
        status = s->get_real(s->component, s->read_vr, (size_t)s->n_read, s->read_into);
        if (status > FMI2_WARNING) return failed(stop, i, FJR_READING, status);
    }
    for (r = 0; r < s->n_other_reads; r++) {
        const fjr_other_read_t *o = &s->other_reads[r];
        status = o->get(s->component, o->vr, (size_t)o->n, o->got);
        if (status > FMI2_WARNING) {
            failed(stop, i, FJR_READING_OTHERS, status);
            stop->call = r;
            return 1;
        }
        for (j = 0; j < o->n; j++) o->into[o->slot[j]] = (double)o->got[j];
    }
    for (j = 0; j < s->n_read; j++)
        if (!isfinite(s->read_into[j])) return failed(stop, i, FJR_NOT_FINITE, 0);
    spent(p, FJR_READING, since);
    return 0;
}

static int communication_step(const fjr_plan_t *p, long long k, fjr_stop_t *stop)
{
    double t = time_at(p, k), t1 = time_at(p, k + 1);
    double h = p->nanoseconds ? t1 - t : p->h;
    int i;
    if (p->jacobi) {
        for (i = 0; i < p->n_slaves; i++) if (feed(p, i, stop)) return 1;
        for (i = 0; i < p->n_slaves; i++) if (step(p, i, t, h, stop)) return 1;
        for (i = 0; i < p->n_slaves; i++) if (read_outputs(p, i, stop)) return 1;
        return 0;
    }
    for (i = 0; i < p->n_slaves; i++)
        if (feed(p, i, stop) || step(p, i, t, h, stop) || read_outputs(p, i, stop)) return 1;
    return 0;
}

int fjr_master_run(const fjr_plan_t *p, long long k_end, double *block, int capacity,
                   fjr_stop_t *stop)
{
    int j;
    stop->slave = -1;
    while (stop->k < k_end && stop->rows < capacity) {
        double *row = block + (size_t)stop->rows * (size_t)(1 + p->n_record);
        if (communication_step(p, stop->k, stop)) return 1;
        stop->current = -1;
        stop->k++;
        row[0] = time_at(p, stop->k);
        for (j = 0; j < p->n_record; j++) row[1 + j] = p->values[p->record[j]];
        stop->rows++;
    }
    return 0;
}
