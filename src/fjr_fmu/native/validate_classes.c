/* The checks a parameter class adds over more than one field, in C with the
 * Python's messages (validate.c's header says how): Robot.check (D(q)
 * positive definite), a group's fields and then its class's check
 * (check_group), Setup.check (the task's points within reach) with
 * Robot.with_payload (the payload's a2 range, the arm with its inertia
 * checked again), and the Python arithmetic they compute with (x * x,
 * math.hypot correctly rounded).
 */
#include <math.h>
#include <string.h>

#include "validate.h"

/* --- Python's arithmetic ------------------------------------------------------- */

/* x squared as model/parameters.py spells it, x * x (x ** 2 would be the
   platform's pow, which differs from x * x in the last bit for some x on
   glibc and not on mingw-w64: one spelling, the same bits everywhere). */
static double squared(double x) { return x * x; }

/* a * a exactly as p + q (Dekker's product with Veltkamp's split) */
static void exact_square(double a, double *p, double *q)
{
    double t = 134217729.0 * a, hi = t - (t - a), lo = a - hi;
    *p = a * a;
    *q = ((hi * hi - *p) + 2.0 * hi * lo) + lo * lo;
}

/* math.hypot(x, y) for finite x, y: correctly rounded (CPython's
   vector_norm is; libm's hypot is not always). x^2 + y^2 is summed
   exactly to about 2^-106 in a power-of-2 scale, its square root
   corrected once by Newton's step. */
static double py_hypot(double x, double y)
{
    double big, small, scale, pa, qa, pb, qb, s, e, bb, h, ph, qh, r;
    int exponent;
    x = fabs(x), y = fabs(y);
    big = x > y ? x : y, small = x > y ? y : x;
    if (small == 0.0)
        return big;
    frexp(big, &exponent);
    if (exponent < -1023)                       /* 2^-exponent would overflow: as CPython */
        return 2.2250738585072014e-308 * py_hypot(x / 2.2250738585072014e-308,
                                                  y / 2.2250738585072014e-308);
    scale = ldexp(1.0, -exponent);
    exact_square(big * scale, &pa, &qa);
    exact_square(small * scale, &pb, &qb);
    s = pa + pb;                                /* two-sum of the leading parts */
    bb = s - pa;
    e = ((pa - (s - bb)) + (pb - bb)) + (qa + qb);
    h = sqrt(s + e);
    exact_square(h, &ph, &qh);
    r = (((s - ph) - qh) + e);
    return (h + r / (2.0 * h)) / scale;
}

/* --- Robot.check ------------------------------------------------------------ */

typedef struct { double l1, l2, d1, d2, d3; } robot_t;

static int read_robot(const fjr_description_t *d, const view_t *v, int g, robot_t *r, text_t *t)
{
    static const char *const names[] = {"l1", "l2", "d1", "d2", "d3"};
    double *to[5];
    int i;
    to[0] = &r->l1, to[1] = &r->l2, to[2] = &r->d1, to[3] = &r->d2, to[4] = &r->d3;
    for (i = 0; i < 5; i++) {
        int vr = find_field(d, g, names[i]);
        if (vr < 0) {
            add(t, "the description's group ");
            add(t, d->groups[g]);
            add(t, " has no field ");
            add(t, names[i]);
            return 1;
        }
        *to[i] = value_of(v, vr);
    }
    return 0;
}

/* det D(q) = d1 d3 - d3^2 - d2^2 > 0 at cos^2 q2 = 1 */
static int robot_check(const robot_t *r, text_t *t)
{
    double d3_2 = squared(r->d3), d2_2 = squared(r->d2);
    double det_min = r->d1 * r->d3 - d3_2 - d2_2;
    if (!(det_min <= 0))
        return 0;
    fail_real(t, "Robot", "d1", r->d1);
    add(t, "((");
    g_into(d3_2 + d2_2, t);
    add(t, ")/d3, inf): D(q) must be positive definite for every q2: d1 d3 - d3^2 - d2^2 = ");
    g_into(det_min, t);
    add(t, " <= 0");
    return 1;
}

static int check_robot_group(const fjr_description_t *d, const view_t *v, int g, text_t *t)
{
    robot_t r;
    return read_robot(d, v, g, &r, t) || robot_check(&r, t);
}

/* The classes whose check() adds rules of more than one field. */
static const struct {
    const char *owner;
    int (*check)(const fjr_description_t *d, const view_t *v, int g, text_t *t);
} class_checks[] = {{"Robot", check_robot_group}};

int check_group(const fjr_description_t *d, const view_t *v, int g, text_t *t)
{
    size_t i;
    int vr;
    for (vr = 0; vr < d->n_vars; vr++)
        if (d->vars[vr].group == g && check_field(d, v, vr, t))
            return 1;
    for (i = 0; i < sizeof class_checks / sizeof class_checks[0]; i++)
        if (strcmp(class_checks[i].owner, d->owners[g]) == 0)
            return class_checks[i].check(d, v, g, t);
    return 0;
}

/* --- Setup.check ----------------------------------------------------------- */

static int reach_check(const robot_t *r, double x_w, double y, const char *name, text_t *t)
{
    double r_in = fabs(r->l1 - r->l2), r_out = r->l1 + r->l2, dist = py_hypot(x_w, y);
    if (r_in < dist && dist < r_out)
        return 0;
    fail_real(t, "Wall", "x_w", x_w);
    range_into(r_in, r_out, 1, 1, 0, 0, t);
    add(t, ": task point (");
    g_into(x_w, t);
    add(t, ", ");
    g_into(y, t);
    add(t, ") (");
    add(t, name);
    add(t, ") is at distance ");
    g_into(dist, t);
    add(t, " m from the base, out of reach of the arm");
    return 1;
}

/* Robot.with_payload: the a2 range, then the arm with the payload's
   inertia validated as dataclasses.replace builds it. */
static int payload_check(const fjr_description_t *d, const view_t *v, int g_robot,
                         const robot_t *r, double m, double a2, double side, text_t *t)
{
    static const char *const changed[] = {"d1", "d2", "d3"};
    double lo = r->d1 > r->d3 ? r->d2 * r->l1 / (r->d1 - r->d3) : INFINITY;
    double hi = r->d2 > 0 ? r->d3 * r->l1 / r->d2 : INFINITY;
    double Ib, dd[3];
    int i;
    view_t w = *v;
    if (m > 0 && !(lo < a2 && a2 < hi)) {
        fail_real(t, "Payload", "a2", a2);
        range_into(lo, hi, 1, 1, 0, 0, t);
        add(t, ": link 2 centre of mass must give I2 > 0 and a positive link-1 inertia "
               "for this robot");
        return 1;
    }
    Ib = m * squared(side) / 6.0;            /* Payload.inertia_increments */
    dd[0] = m * (squared(r->l1) + squared(a2)) + Ib;
    dd[1] = m * r->l1 * a2;
    dd[2] = m * squared(a2) + Ib;
    w.n = 3;
    for (i = 0; i < 3; i++) {
        w.vr[i] = find_field(d, g_robot, changed[i]);
        w.x[i] = (i == 0 ? r->d1 : i == 1 ? r->d2 : r->d3) + dd[i];
    }
    return check_group(d, &w, g_robot, t);
}

int setup_check(const fjr_description_t *d, const view_t *v, int payload, text_t *t)
{
    static const char *const needed[] = {"robot", "wall", "task"};
    int g[3], i, g_payload = payload ? find_group(d, "payload") : -1;
    int vr_x_w, vr_y_A, vr_y_B;
    double m = 0.0, a2 = 0.0, side = 0.0;     /* NO_PAYLOAD: with m = 0 its a2, side count not */
    robot_t r;
    for (i = 0; i < 3; i++) {
        g[i] = find_group(d, needed[i]);
        if (g[i] < 0) {
            add(t, "Setup needs the group ");
            add(t, needed[i]);
            add(t, ", which this component has not");
            return 1;
        }
    }
    vr_x_w = find_field(d, g[1], "x_w");
    vr_y_A = find_field(d, g[2], "y_A"), vr_y_B = find_field(d, g[2], "y_B");
    if (read_robot(d, v, g[0], &r, t))
        return 1;
    if (vr_x_w < 0 || vr_y_A < 0 || vr_y_B < 0) {
        add(t, "the description lacks wall.x_w, task.y_A or task.y_B");
        return 1;
    }
    if (reach_check(&r, value_of(v, vr_x_w), value_of(v, vr_y_A), "y_A", t) ||
        reach_check(&r, value_of(v, vr_x_w), value_of(v, vr_y_B), "y_B", t))
        return 1;
    if (g_payload >= 0) {
        int vr_m = find_field(d, g_payload, "m"), vr_a2 = find_field(d, g_payload, "a2");
        int vr_side = find_field(d, g_payload, "side");
        if (vr_m < 0 || vr_a2 < 0 || vr_side < 0) {
            add(t, "the description lacks payload.m, payload.a2 or payload.side");
            return 1;
        }
        m = value_of(v, vr_m), a2 = value_of(v, vr_a2), side = value_of(v, vr_side);
    }
    return payload_check(d, v, g[0], &r, m, a2, side, t);
}
