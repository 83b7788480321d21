/* One instance of a standalone FMU, whichever of the three components it
 * is: what fmi.Component and the slaves in fmus/ do in Python, in C
 * (instance.c, instance_variables.c, component.c, component_step.c,
 * instance_state.c), over the component's description (description.h,
 * generated from the declarations) and the same kernels the pythonfmu FMUs
 * run (kernels.c, arm.c, setup.c, fast.c). fmi2.c puts the FMI 2.0
 * functions in front of it, once for all three.
 */
#ifndef FJR_INSTANCE_H
#define FJR_INSTANCE_H

#include "description.h"
#include "fast.h"
#include "kernels.h"

#ifndef FJR_NOISE_BLOCK
#define FJR_NOISE_BLOCK 1000        /* sensors.BLOCK; the build passes it */
#endif
#define FJR_MESSAGE 2048
#define FJR_MAX_SAMPLES 1e7          /* lifecycle.MAX_SAMPLES: a sampler's samples in one step */

/* The component's step variables (kernels.h's _in_t, _out_t) by value
   reference, and the inputs its start outputs use: generated with the
   description (fjr_fmu.fmu.standalone). */
typedef struct {
    int n_in, n_out;
    const int *in_vr, *out_vr;      /* in the order of the _in_t, _out_t doubles */
    int n_start;
    const int *start_vr;            /* the declaration's start_inputs */
    const double (*s9)[10];         /* controller: trajectory.S9_DERIVATIVES[:5], padded */
    double cond_max;                /* controller.COND_MAX */
} fjr_io_t;

typedef struct {
    fjr_plant_t params;
    double Y[8], contact[1];
    double scale[9], rows[FJR_NOISE_BLOCK * 9], cursor[2], rng[8];
} fjr_plant_model_t;

/* ChainKF.ws of the arm (order 4, q and q' measured, 2 joints) and of the
   force (order 2, f measured, 1 channel), numpy's C order */
typedef struct { double A[16], B[4], Qd[32], R[4], y[4], u[2], x[8], P[32], L[16], prior[16]; } fjr_kf_arm_t;
typedef struct { double A[4], B[2], Qd[4], R[1], y[1], u[1], x[2], P[4], L[2], prior[4]; } fjr_kf_force_t;
typedef struct { fjr_kf_arm_t arm; fjr_kf_force_t force; double started; } fjr_lqe_model_t;
typedef struct { fjr_transform_t params; fjr_measurement_t y; fjr_estimate_t out; } fjr_transform_model_t;
typedef struct {
    fjr_controller_t params;
    fjr_controller_state_t state;
    double x[8];
    fjr_sample_t out;
} fjr_controller_model_t;

/* Everything a saved FMU state holds besides the variables' values
   (snapshot.Snapshots: t0, k, h, held, the model) */
typedef struct {
    int kind;                       /* fast.h: FJR_PLANT ... FJR_CONTROLLER; -1: no model */
    double t0, h;                   /* h = 0 until the first doStep fixed it */
    long long k, held;
    union {
        fjr_plant_model_t plant;
        fjr_lqe_model_t lqe;
        fjr_transform_model_t transform;
        fjr_controller_model_t controller;
    } m;
} fjr_core_t;

typedef struct fjr_instance fjr_instance_t;
typedef void fjr_log_t(fjr_instance_t *s, int status, const char *message);

struct fjr_instance {
    const fjr_description_t *d;
    const fjr_io_t *io;
    const char *name;               /* the instance name, in every message */
    double *values;                 /* every Real, Integer, Boolean by value reference */
    char **strings;                 /* every String by value reference, else NULL */
    fjr_core_t core;
    int initialising;
    double step_t;                  /* the communication point of the step being taken */
    int h_vr, gain_vr[6];           /* sampling.h, gains.* (-1: none), found once */
    int start_valid;                /* the start outputs belong to start_values (Python's _start) */
    double *start_values;
    char **start_strings;
    fjr_log_t *log;
    void *host;                     /* fmi2.c's */
    fjr_fast_t fast;
    union { fjr_plant_args_t plant; fjr_lqe_args_t lqe; fjr_transform_args_t transform;
            fjr_controller_args_t controller; } args;
    char message[FJR_MESSAGE];
};

fjr_instance_t *fjr_instance_new(const fjr_description_t *d, const fjr_io_t *io, const char *name,
                                 fjr_log_t *log, void *host);
void fjr_instance_free(fjr_instance_t *s);
void fjr_instance_reset(fjr_instance_t *s);

/* What the instance's functions return (the calls below and those of its sources) */
enum { OK = 0, FAILED = 1 };

/* Within the instance's sources: instance.c and instance_variables.c (what
   every component shares) */
int fjr_fail(fjr_instance_t *s, const char *what, const char *fmt, ...);
int fjr_find(const fjr_description_t *d, const char *name);
double fjr_value(const fjr_instance_t *s, const char *name);
const char *fjr_text(const fjr_instance_t *s, const char *name);
int fjr_choice(const fjr_instance_t *s, const char *name);
const char *fjr_r(double x);                /* Python's repr, in a rotating buffer */
/* component.c, component_step.c (the three components) */
extern const char *const FJR_GAINS[6];
int fjr_build(fjr_instance_t *s, const char *what);
void fjr_arm_fast(fjr_instance_t *s);
double fjr_in(const fjr_instance_t *s, int i);
const char *fjr_stretched(fjr_instance_t *s);
int fjr_outputs_held(fjr_instance_t *s);
int fjr_outputs_at_start(fjr_instance_t *s);
int fjr_new_gains(fjr_instance_t *s, const char *what);
int fjr_sample(fjr_instance_t *s, double t, double h, const char *what);

/* The FMI calls: 0 ok, 1 failed (logged as an error, the status variable 3) */
int fjr_setup_experiment(fjr_instance_t *s, double start);
int fjr_enter_initialisation(fjr_instance_t *s);
int fjr_exit_initialisation(fjr_instance_t *s);
int fjr_do_step(fjr_instance_t *s, double t, double h);
int fjr_get(fjr_instance_t *s, int type, const unsigned *vr, size_t n, double *out);
int fjr_get_string(fjr_instance_t *s, const unsigned *vr, size_t n, const char **out);
int fjr_set(fjr_instance_t *s, int type, const unsigned *vr, size_t n, const double *in);
int fjr_set_string(fjr_instance_t *s, const unsigned *vr, size_t n, const char *const *in);

/* FMU states: a copy of the values and the core, and its bytes */
typedef struct {
    const fjr_description_t *d;
    double *values;
    char **strings;
    fjr_core_t core;
} fjr_saved_t;
fjr_saved_t *fjr_state_save(fjr_instance_t *s, fjr_saved_t *into);
int fjr_state_restore(fjr_instance_t *s, const fjr_saved_t *saved);
void fjr_state_free(fjr_saved_t *saved);
size_t fjr_state_size(const fjr_saved_t *saved);
void fjr_state_bytes(const fjr_saved_t *saved, unsigned char *out, size_t size);
fjr_saved_t *fjr_state_from_bytes(fjr_instance_t *s, const unsigned char *in, size_t size);

#endif
