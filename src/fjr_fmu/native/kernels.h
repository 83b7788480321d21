/* The named interface between the Python and the compiled maths (kernels.c)
 * and step (fjr_fast_step, fast.h).
 *
 * Python fills every struct here by field name, never by position
 * (fjr_fmu.native.layout reads this file):
 * - a parameter group's struct carries every field of the dataclass of the
 *   same name (fjr_robot_t: parameters.Robot, ...); a choice is its index
 *   (the enums below);
 * - a component's _in_t and _out_t carry its FMU inputs and outputs by
 *   name (a double q[2] holds the FMU variables q[1], q[2]);
 * - an _args_t points at the Python's arrays of the same names.
 * Reordering a dataclass or an FMU's variables moves nothing; a field the
 * Python has no value for, or a dataclass field missing here, is an error
 * when the struct is filled. tests/test_kernels.py checks every field's
 * offset against the compiler's.
 */
#ifndef FJR_KERNELS_H
#define FJR_KERNELS_H

/* parameters.Wall.model, in the order of parameters.CONTACT_MODELS */
enum fjr_contact_model { FJR_RIGID, FJR_COMPLIANT, FJR_NONE };

/* --- parameter groups (fjr_fmu.parameters) --------------------------------- */

typedef struct { double l1, l2, d1, d2, d3, bl1, bl2, bm1, bm2, k1, k2, Im1, Im2; } fjr_robot_t;
typedef struct { double model, x_w, k_w, c_w, n[2], t[2]; } fjr_wall_t;   /* n, t: normal, tangent */
typedef struct { double y_A, y_B, T_move, f0, f_max, t_rest; } fjr_task_t;
typedef struct { double kp, kf, phi_p, phi_f, Kd_p, Kd_f; } fjr_gains_t;
typedef struct { double h; } fjr_sampling_t;
typedef struct { double substeps, alpha, beta, omega_max; } fjr_integration_t;

/* --- each kernel's parameters, state and results ---------------------------- */

typedef struct { fjr_robot_t robot; fjr_wall_t wall; fjr_integration_t integration; } fjr_plant_t;
typedef struct { double t, contact; } fjr_event_t;   /* plant.Event: t from the step's start, flag after */

typedef struct { fjr_robot_t robot; fjr_wall_t wall; } fjr_transform_t;
typedef struct { double q[2], qd[2], qm[2], qmd[2], f; } fjr_measurement_t;   /* sensors.Measurement */
typedef struct { double x[4][2], fd; } fjr_estimate_t;    /* x = [q, q', q'', q'''], f' */

typedef struct {
    fjr_robot_t robot;         /* the controller's ("hat") model */
    fjr_wall_t wall;
    fjr_task_t task;
    fjr_gains_t gains;
    fjr_sampling_t sampling;
    double cond_max;           /* controller.COND_MAX */
    double hold[2];            /* the torque that holds the arm at A with the preload (the rest) */
    double s9[5][10];          /* Horner coefficients of s9 and its first 4 derivatives */
} fjr_controller_t;
/* the integrals (trapezoid rule), the last sample's errors, 1 once there was one */
typedef struct { double I_p[2], I_f, z_p[2], z_f, started; } fjr_controller_state_t;
typedef struct {
    double tau[2], v[2], P_d, f_d, S_p[2], S_f, e_P[2], e_f, P_d_dot;
    double cond;               /* cond(J): why a sample was refused */
} fjr_sample_t;

/* --- the FMUs' variables, by name (fmus/) ----------------------------------- */

typedef struct { double tau[2]; } fjr_plant_in_t;
typedef struct {
    double q[2], qd[2], qm[2], qmd[2], x, y, xd, yd, f, contact;
    double q_meas[2], qd_meas[2], qm_meas[2], qmd_meas[2], f_meas;
} fjr_plant_out_t;
typedef struct { double q_meas[2], qd_meas[2], qm_meas[2], qmd_meas[2], f_meas, v[2]; } fjr_estimator_in_t;
typedef struct { double q_hat[2], qd_hat[2], qdd_hat[2], qddd_hat[2], f_hat, fd_hat; } fjr_estimator_out_t;
typedef struct { double q_hat[2], qd_hat[2], qdd_hat[2], qddd_hat[2], f_meas, fd_hat; } fjr_controller_in_t;
typedef struct { double tau[2], v[2], P_d, f_d, S_p, S_f, e_P, e_f, P_d_dot; } fjr_controller_out_t;

/* --- the arrays a component's compiled step works on ------------------------- */

typedef struct {
    fjr_plant_t *params;
    double *Y, *contact;       /* PlantState: Y = [q, qm, q', qm'], the contact flag */
    double *scale, *rows, *cursor;   /* Sensors.draws: std, a block of normals, [used, size], */
    double *rng;                     /* and the noise generator's state (noise.h) */
} fjr_plant_args_t;
typedef struct { double *A, *B, *Qd, *R, *y, *u, *x, *P, *L; } fjr_kf_args_t;   /* ChainKF.ws */
typedef struct { fjr_kf_args_t arm, force; } fjr_lqe_args_t;
typedef struct { fjr_transform_t *params; fjr_measurement_t *y; fjr_estimate_t *out; } fjr_transform_args_t;
typedef struct {
    fjr_controller_t *params;
    fjr_controller_state_t *state;
    double *x;                 /* [q, q', q'', q'''] (4, 2) */
    fjr_sample_t *out;
} fjr_controller_args_t;

/* --- the kernels (plant.c, plant_advance.c, kernels.c, arm.c), as fast.c and
   fjr_fmu.native call them */

double fjr_plant_force(const fjr_plant_t *p, const double *Y, int contact);
void fjr_plant_end_effector(const fjr_plant_t *p, const double *Y, double *X);
double fjr_plant_rk4(const fjr_plant_t *p, const double *Y, const double *tau, int contact,
                     double h, double *out);
int fjr_plant_advance(const fjr_plant_t *p, double Y[8], double *contact, const double tau[2],
                      double h, fjr_event_t *events, int max_events, int *n_events, char *msg,
                      int msg_size);
void fjr_kf_update(int n, int p, int m, const double *A, const double *B, const double *Qd,
                   const double *R, const double *y, const double *u, double *x, double *P,
                   double *L);
int fjr_controller_update(const fjr_controller_t *c, fjr_controller_state_t *s, double t,
                          const double *x, double f, double fd, fjr_sample_t *out);
void fjr_transform(const fjr_transform_t *p, const fjr_measurement_t *y, fjr_estimate_t *out);
void fjr_controller_held(const fjr_controller_t *c, double t, fjr_sample_t *out);

/* --- the parts of an FMU step (fast.c), which the standalone FMUs' instance
   (instance.c) shares with fjr_fast_step ------------------------------------- */

void fjr_plant_signals(const fjr_plant_args_t *a, fjr_plant_out_t *o);
int fjr_plant_noise_ok(const fjr_plant_args_t *a);
void fjr_estimate_out(const double *x, double f, double fd, fjr_estimator_out_t *o);
void fjr_controller_out(const fjr_controller_t *c, const fjr_sample_t *s, fjr_controller_out_t *o);

/* --- the set-up (setup.c) ------------------------------------------------------ */

int fjr_rest_state(const fjr_robot_t *r, const fjr_wall_t *w, const fjr_task_t *task,
                   double Y[8], double *contact, char *msg, int size);
void fjr_chain_matrices(int order, double h, double *A, double *B, double *Qd);

#endif
