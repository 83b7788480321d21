/* The co-simulation master's fixed-step loop in C (master.c), for any FMI
 * 2.0 co-simulation FMUs: the plan Python makes before the first step
 * (fjr_fmu.cosim.compiled, from the transfer plan of fjr_fmu.cosim.transfer)
 * and where a run of steps stopped. Python fills these structs by field
 * name (fjr_fmu.native.layout) and owns every array they point to.
 *
 * Per slave and step, as the Python loop does it (cosim/algorithm.py):
 * the feeds (one fmi2SetReal each: first the identity feeds straight from
 * the value buffer, then the transformed ones through their scratch
 * copies, value = factor * source + offset), fmi2DoStep, then one
 * fmi2GetReal into the slave's slice of the value buffer, the recorded
 * Integers and Booleans, and the check that every Real read is finite.
 */
#ifndef FJR_MASTER_H
#define FJR_MASTER_H

#include <stddef.h>

enum { FJR_FEEDING, FJR_STEPPING, FJR_READING, FJR_READING_OTHERS, FJR_NOT_FINITE };

typedef struct {                  /* one fmi2SetReal of a slave's inputs */
    int n;
    const unsigned *vr;
    const double *source;          /* n values in the value buffer */
    const double *factor, *offset; /* NULL: the identity */
    double *scratch;               /* n: the transformed values */
} fjr_feed_t;

typedef struct {                  /* one fmi2GetInteger or fmi2GetBoolean (both C ints) */
    int (*get)(void *component, const unsigned *vr, size_t n, int *value);
    int n;
    const unsigned *vr;
    int *got;                      /* n */
    double *into;                  /* the value buffer */
    const long long *slot;         /* n: where each value goes in it, as a double */
} fjr_other_read_t;

typedef struct {
    void *component;
    int (*get_real)(void *component, const unsigned *vr, size_t n, double *value);
    int (*set_real)(void *component, const unsigned *vr, size_t n, const double *value);
    int (*do_step)(void *component, double t, double h, int no_set_fmu_state_prior);
    int n_read;
    const unsigned *read_vr;
    double *read_into;             /* n_read: the slave's slice of the value buffer */
    int n_feeds;
    const fjr_feed_t *feeds;
    int n_other_reads;
    const fjr_other_read_t *other_reads;
} fjr_slave_t;

typedef struct {
    int n_slaves;
    const fjr_slave_t *slaves;     /* in stepping order (Gauss-Seidel) or listed (Jacobi) */
    int jacobi;                    /* 1: every feed from the values at t_k, then the steps */
    int nanoseconds;               /* 1: t_k = (t0_ns + k h_ns) / 1e9, else t0 + k h */
    double t0, h;
    long long t0_ns, h_ns;
    const double *values;          /* the value buffer */
    int n_record;
    const long long *record;       /* the recorded slots of the value buffer */
    double *spent;                 /* NULL, or seconds spent feeding, stepping, reading (3 sums) */
} fjr_plan_t;

typedef struct {                  /* where fjr_master_run stopped */
    long long k;                   /* communication steps done */
    int rows;                      /* rows in the block */
    int slave;                     /* index into plan->slaves of the failed one, else -1 */
    int phase;                     /* FJR_FEEDING ... FJR_NOT_FINITE */
    int status;                    /* the fmi2Status of the failed call */
    int call;                      /* FJR_READING_OTHERS: which of the slave's other_reads */
    int current;                   /* the slave whose FMI call runs now, else -1 (guard.c) */
} fjr_stop_t;

/* Steps from stop->k until k_end, a row (time, then the recorded slots)
 * appended to `block` (rows of 1 + n_record doubles, at most `capacity`)
 * after each one; returns at k_end, at a full block, or at the first call
 * that returns more than fmi2Warning or a Real that is not finite (then
 * stop->slave, phase and status say which, and the step is not counted).
 * Returns 0 if no call failed. */
int fjr_master_run(const fjr_plan_t *plan, long long k_end, double *block, int capacity,
                   fjr_stop_t *stop);

/* guard.c: while armed, an FMU that ends the process from inside a call
 * (exit(), a crash) leaves one line on stderr naming the component
 * names[at->current] and the step's time t0 + k h; after exit() the
 * process ends with code FJR_EXITED_CODE once kept() (the rows so far
 * kept) has run, a crash is re-raised with its default action. */
#define FJR_EXITED_CODE 70
int fjr_guard_arm(const fjr_stop_t *at, const char *const *names, double t0, double h,
                  void (*kept)(void));
void fjr_guard_disarm(void);

#endif
