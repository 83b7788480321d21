/* What an FMU instance shares between its C shim (shim/fjr_shim.c), its
 * compiled step (kernels.c, fjr_fast_step) and its Python (fmi.Component,
 * which owns every array here and reads this struct as fjr_fmu.layout does).
 *
 * While `ready` is 1 the shim serves fmi2GetReal, fmi2SetReal of inputs
 * and fmi2DoStep itself, from `reals`, without entering Python. The shim
 * clears `ready` before it forwards any other call to Python; Python sets
 * it again after a step it took itself. A step the C cannot take exactly
 * as the Python would (new noise to draw, the first sample, a bad input or
 * communication point) or that fails (a diverged plant, a refused sample:
 * the Python names the failure) it declines, untouched, and Python takes
 * it.
 */
#ifndef FJR_FAST_H
#define FJR_FAST_H

#define FJR_FAST_MAX 32       /* inputs, outputs: at most this many Reals */
#define FJR_FAST_DECLINED 1

enum { FJR_PLANT, FJR_LQE, FJR_TRANSFORM, FJR_CONTROLLER };

/* What a value reference is (fjr_fast_t.kind): the shim checks a host's
   reads against it before Python sees them. */
enum { FJR_NO_VARIABLE, FJR_REAL_INPUT, FJR_REAL, FJR_INTEGER, FJR_BOOLEAN, FJR_STRING };

typedef struct fjr_fast fjr_fast_t;
struct fjr_fast {
    int ready;                     /* 1: the shim may serve this instance */
    int n_vars;                    /* value references 0 .. n_vars - 1 */
    double *reals;                 /* every Real variable, by value reference */
    const signed char *kind;       /* per reference: FJR_REAL_INPUT ... FJR_STRING */
    int (*step)(fjr_fast_t *f, double t, double h);   /* 0: done; else Python's to take */
    /* what the step needs (set by Python, fjr_fmu.fmu.fast) */
    int component;                 /* FJR_PLANT ... */
    int n_in, n_out;
    const int *in_vr, *out_vr;     /* the Reals of the component's _in_t and _out_t (kernels.h) */
    double t0, h;                  /* communication points t0 + k h */
    long long k;                   /* steps done */
    void *args;                    /* the component's _args_t (kernels.h) */
};

#endif
