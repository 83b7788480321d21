/* The plant in C (plant.py's twin, compiled with kernels.c): its right-hand
 * side, contact force, end effector and RK4 step. Its whole communication
 * step with the contact events located and handled (fjr_plant_advance:
 * plant.advance) is plant_advance.c's; plant.h is what the two share.
 *
 * The same formulas in the same order of operations as plant.py, which
 * writes them in plain floats (no jets), so the two agree to the bit; the
 * one exception is the plastic impact, which plant.py writes on the arm's
 * jets and numpy's solve and this file on the 2x2 solve of small.h (the
 * two agree to rounding). tests/test_kernels.py and
 * tests/test_plant_advance.py hold them together. See kernels.c for how
 * the kernels stand to the Python reference.
 */
#include "fjr_math.h"
#include "kernels.h"
#include "plant.h"
#include "small.h"

typedef fjr_robot_t robot_t;

/* --- plant (plant.py: Plant._terms, _force, rhs, guard; rk4) ---------------- */

void terms(const fjr_plant_t *p, const double *Y, terms_t *o)
{
    const robot_t *r = &p->robot;
    double nx = p->wall.n[0], ny = p->wall.n[1];
    double q1 = Y[0], q2 = Y[1], qm1 = Y[2], qm2 = Y[3], w1 = Y[4], w2 = Y[5];
    double s1, c1, s2, c2, s12, c12;
    fjr_sincos(q1, &s1, &c1);
    fjr_sincos(q2, &s2, &c2);
    fjr_sincos(q1 + q2, &s12, &c12);
    double D11 = r->d1 + 2 * r->d2 * c2, D12 = r->d3 + r->d2 * c2, D22 = r->d3;
    double h1a = r->k1 * (qm1 - q1) + r->d2 * s2 * (2 * w1 * w2 + w2 * w2) - r->bl1 * w1;
    double h1b = r->k2 * (qm2 - q2) - r->d2 * s2 * w1 * w1 - r->bl2 * w2;
    double J11 = -r->l1 * s1 - r->l2 * s12, J12 = -r->l2 * s12;
    double J21 = r->l1 * c1 + r->l2 * c12, J22 = r->l2 * c12;
    double w12 = w1 + w2;
    o->Jn[0] = J11 * nx + J21 * ny;
    o->Jn[1] = J12 * nx + J22 * ny;
    o->pen = nx * (r->l1 * c1 + r->l2 * c12) + ny * (r->l1 * s1 + r->l2 * s12) - p->wall.x_w;
    o->pen_d = o->Jn[0] * w1 + o->Jn[1] * w2;
    o->pen_dd0 = -(nx * (r->l1 * c1 * w1 * w1 + r->l2 * c12 * w12 * w12)
                   + ny * (r->l1 * s1 * w1 * w1 + r->l2 * s12 * w12 * w12));
    solve_D(D11, D12, D22, h1a, h1b, o->Dh1);
    solve_D(D11, D12, D22, o->Jn[0], o->Jn[1], o->DJn);
}

static double force(const fjr_plant_t *p, const terms_t *t, int contact)
{
    if (!contact || p->wall.model == FJR_NONE) return 0.0;
    if (p->wall.model == FJR_COMPLIANT) {
        double f = p->wall.k_w * t->pen + p->wall.c_w * t->pen_d;
        return f > 0.0 ? f : 0.0;
    }
    double a = p->integration.alpha, b = p->integration.beta;
    return ((t->Jn[0] * t->Dh1[0] + t->Jn[1] * t->Dh1[1] + t->pen_dd0 + 2 * a * t->pen_d + b * b * t->pen)
            / (t->Jn[0] * t->DJn[0] + t->Jn[1] * t->DJn[1]));
}

static void rhs(const fjr_plant_t *p, const double *Y, const double *tau, int contact, double *dY)
{
    const robot_t *r = &p->robot;
    terms_t t;
    terms(p, Y, &t);
    double f = force(p, &t, contact);
    dY[0] = Y[4];
    dY[1] = Y[5];
    dY[2] = Y[6];
    dY[3] = Y[7];
    dY[4] = t.Dh1[0] - t.DJn[0] * f;
    dY[5] = t.Dh1[1] - t.DJn[1] * f;
    dY[6] = (tau[0] - r->bm1 * Y[6] - r->k1 * (Y[2] - Y[0])) / r->Im1;
    dY[7] = (tau[1] - r->bm2 * Y[7] - r->k2 * (Y[3] - Y[1])) / r->Im2;
}

double guard(const fjr_plant_t *p, const double *Y, int contact)
{
    terms_t t;
    if (p->wall.model == FJR_NONE) return -1.0;
    terms(p, Y, &t);
    if (p->wall.model == FJR_RIGID && contact) return -force(p, &t, 1);
    return contact ? -t.pen : t.pen;
}

/* Normal force f the end effector exerts on the wall in state Y
 * (Plant.contact_force). */
double fjr_plant_force(const fjr_plant_t *p, const double *Y, int contact)
{
    terms_t t;
    terms(p, Y, &t);
    return force(p, &t, contact);
}

/* [[x, y], [x', y']] of the end effector in state Y (Plant.end_effector:
 * model.X to order 1, X' = J q'), row-major into X. */
void fjr_plant_end_effector(const fjr_plant_t *p, const double *Y, double *X)
{
    const robot_t *r = &p->robot;
    double q1 = Y[0], q12 = Y[0] + Y[1], w1 = Y[4], w12 = Y[4] + Y[5];
    double s1, c1, s12, c12, l1 = r->l1, l2 = r->l2;
    fjr_sincos(q1, &s1, &c1);
    fjr_sincos(q12, &s12, &c12);
    X[0] = l1 * c1 + l2 * c12;
    X[1] = l1 * s1 + l2 * s12;
    X[2] = -l1 * s1 * w1 - l2 * s12 * w12;
    X[3] = l1 * c1 * w1 + l2 * c12 * w12;
}

/* One classical RK4 step of length h in a fixed contact mode (plant.rk4);
 * writes the new state to out and returns the guard there (Plant.guard). */
double fjr_plant_rk4(const fjr_plant_t *p, const double *Y, const double *tau, int contact,
                     double h, double *out)
{
    double k1[8], k2[8], k3[8], k4[8], Yt[8];
    int i;
    rhs(p, Y, tau, contact, k1);
    for (i = 0; i < 8; i++) Yt[i] = Y[i] + 0.5 * h * k1[i];
    rhs(p, Yt, tau, contact, k2);
    for (i = 0; i < 8; i++) Yt[i] = Y[i] + 0.5 * h * k2[i];
    rhs(p, Yt, tau, contact, k3);
    for (i = 0; i < 8; i++) Yt[i] = Y[i] + h * k3[i];
    rhs(p, Yt, tau, contact, k4);
    for (i = 0; i < 8; i++) out[i] = Y[i] + (h / 6.0) * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i]);
    return guard(p, out, contact);
}

