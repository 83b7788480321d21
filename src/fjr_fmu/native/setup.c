/* What each component computes once, when it is built or before its first
 * sample (the set-up), in C: the one production spelling of it, which the
 * pythonfmu FMUs (through fjr_fmu.native's twins) and the standalone FMUs
 * both run. The Python reference stays in model/ (plant.initial_state,
 * estimator.chain_matrices, the slaves' held outputs); tests hold the two
 * to rounding over random parameters. (numpy's own arccos, arctan2 and
 * power differ from the C library's in the last bit for some arguments:
 * one spelling for production keeps both FMU flavours equal to the bit,
 * and fjr_math's functions keep linux64 and win64 equal.)
 */
#include <math.h>
#include <stdio.h>

#include "fjr_math.h"
#include "kernels.h"

/* plant.initial_state: at rest at A pressing the wall with the preload f0
 * (notes 2): q0 by inverse kinematics (elbow up), qm0 = q0 + K^-1 J^T n f0,
 * velocities 0. A compliant wall is entered by f0 / k_w; no wall, no
 * preload. Returns 0, or 1 with `msg` (arm.inverse_kinematics's ValueError)
 * if the point is out of reach. */
int fjr_rest_state(const fjr_robot_t *r, const fjr_wall_t *w, const fjr_task_t *task,
                   double Y[8], double *contact, char *msg, int size)
{
    double f0 = w->model != FJR_NONE ? task->f0 : 0.0;
    double depth = w->model == FJR_COMPLIANT ? f0 / w->k_w : 0.0;
    double x = w->x_w + depth, y = task->y_A;
    double c2 = (x * x + y * y - fjr_powi(r->l1, 2) - fjr_powi(r->l2, 2)) / (2 * r->l1 * r->l2);
    double q1, q2, s1, c1, s12, c12, Jn[2];
    int i;
    if (!(-1.0 <= c2 && c2 <= 1.0)) {
        snprintf(msg, size, "point (%g, %g) m is out of reach of the arm", x, y);
        return 1;
    }
    q2 = fjr_acos(c2);
    q1 = fjr_atan2(y, x) - fjr_atan2(r->l2 * fjr_sin(q2), r->l1 + r->l2 * c2);
    fjr_sincos(q1, &s1, &c1);
    fjr_sincos(q1 + q2, &s12, &c12);
    Jn[0] = (-r->l1 * s1 - r->l2 * s12) * w->n[0] + (r->l1 * c1 + r->l2 * c12) * w->n[1];
    Jn[1] = (-r->l2 * s12) * w->n[0] + (r->l2 * c12) * w->n[1];
    Y[0] = q1;
    Y[1] = q2;
    Y[2] = q1 + Jn[0] * f0 / r->k1;
    Y[3] = q2 + Jn[1] * f0 / r->k2;
    for (i = 4; i < 8; i++) Y[i] = 0.0;
    *contact = w->model != FJR_NONE && (w->model == FJR_RIGID || depth > 0) ? 1.0 : 0.0;
    return 0;
}

static double factorial(int k)
{
    double f = 1.0;
    int i;
    for (i = 2; i <= k; i++) f *= i;
    return f;
}

/* estimator.chain_matrices at q_psd = 1: the integrator chain of `order`
 * discretised exactly over h. A (order x order), B (order), Qd (order x
 * order), row-major. */
void fjr_chain_matrices(int order, double h, double *A, double *B, double *Qd)
{
    int i, j, n = order;
    for (i = 0; i < n; i++) {
        int a = n - 1 - i;
        B[i] = fjr_powi(h, a + 1) / factorial(a + 1);
        for (j = 0; j < n; j++) {
            int b = n - 1 - j;
            A[i * n + j] = j >= i ? fjr_powi(h, j - i) / factorial(j - i) : 0.0;
            Qd[i * n + j] = 1.0 * fjr_powi(h, a + b + 1) / ((a + b + 1) * factorial(a) * factorial(b));
        }
    }
}
