/* Parameter validation in C with the Python's messages (description.h).
 *
 * The reference is the Python the pythonfmu FMU runs when it builds its
 * model: model/validated.py (Validated.__post_init__, fail, Range.__str__,
 * _number), model/parameters.py (Robot.check, Robot.with_payload,
 * Robot.a2_consistent_range, Payload.inertia_increments, Setup.check) and
 * fmu/fmi.py (Component._built, _check_finite, _guard, _fmu_names).
 * Every message is first written as the Python raises it ("Robot.l1 = ...")
 * and then renamed as _fmu_names does ("robot.l1 = ..."); numbers are
 * printed as Python prints them (repr, f"{x:g}", str of an int) and
 * computed with the Python's operations in its order: x ** 2 is libm's
 * pow (as CPython's float_pow, which is not always x * x), math.hypot is
 * correctly rounded (as CPython's; libm's hypot is not).
 *
 * Compile with -ffp-contract=off (as all the project's C): a fused
 * multiply-add would round d1 d3 - d3^2 otherwise than Python does.
 *
 * Differences that remain: Python's "not a number" (a field holding no
 * int or float) has no C twin, values[] holds numbers only (FMI gives
 * the Python no other either). With unusual strings set into a String
 * parameter: repr of a string escapes the non-printable characters as
 * Python does for ASCII and the common non-ASCII ones only
 * (fjr_repr_string), and _fmu_names's \b and \w take every byte >= 0x80
 * for a letter.
 */
#if defined(__MINGW32__) && !defined(__USE_MINGW_ANSI_STDIO)
#define __USE_MINGW_ANSI_STDIO 1     /* C99 printf and strtod, correctly rounded */
#endif
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "description.h"

/* --- a growing message ------------------------------------------------------ */

typedef struct { char *s; size_t len, cap; int broken; } text_t;

static void add_n(text_t *t, const char *s, size_t n)
{
    if (t->broken)
        return;
    if (t->len + n + 1 > t->cap) {
        size_t cap = 2 * (t->len + n + 1);
        char *s2 = realloc(t->s, cap);
        if (s2 == NULL) {
            t->broken = 1;
            return;
        }
        t->s = s2;
        t->cap = cap;
    }
    memcpy(t->s + t->len, s, n);
    t->len += n;
    t->s[t->len] = '\0';
}

static void add(text_t *t, const char *s) { add_n(t, s, strlen(s)); }

/* --- Python's numbers as text ------------------------------------------------- */

/* The decimal digits of |x| (finite, nonzero) that Python's repr shows:
   the shortest that read back as x, the nearest to x of those. Returns
   their count; x = 0.d1d2... * 10^decpt. */
static int shortest_digits(double x, char digits[20], int *decpt)
{
    char buf[40];
    int p, e, n;
    x = fabs(x);
    for (p = 1; p <= 17; p++) {
        unsigned long long m, top, low, candidate[3];
        int exponent[3], i;
        snprintf(buf, sizeof buf, "%.*e", p - 1, x);     /* the nearest p digits */
        m = 0;
        for (i = 0; buf[i] != 'e'; i++)
            if (buf[i] != '.')
                m = 10 * m + (unsigned long long)(buf[i] - '0');
        e = atoi(buf + i + 1);
        /* Where x is a power of 2 the doubles below lie closer than those
           above: the nearest p digits may miss x while the next ones up
           read back as x. Try the nearest, then both neighbours. */
        for (top = 1, i = 0; i < p; i++)
            top *= 10;
        low = top / 10;
        candidate[0] = m, exponent[0] = e;
        candidate[1] = m + 1, exponent[1] = e;
        candidate[2] = m - 1, exponent[2] = e;
        if (candidate[1] == top)
            candidate[1] = low, exponent[1] = e + 1;
        if (candidate[2] < low)
            candidate[2] = top - 1, exponent[2] = e - 1;
        for (i = 0; i < 3; i++) {
            snprintf(buf, sizeof buf, "%llue%d", candidate[i], exponent[i] - (p - 1));
            if (strtod(buf, NULL) == x) {
                n = snprintf(digits, 20, "%llu", candidate[i]);
                while (n > 1 && digits[n - 1] == '0')
                    digits[--n] = '\0';
                *decpt = exponent[i] + 1;
                return n;
            }
        }
    }
    /* unreachable: 17 digits always read back */
    n = snprintf(digits, 20, "%.0f", 0.0);
    *decpt = 1;
    return n;
}

static void copy_out(const char *s, char *out, int size)
{
    size_t n;
    if (size <= 0)
        return;
    n = strlen(s);
    if (n > (size_t)size - 1)
        n = (size_t)size - 1;
    memcpy(out, s, n);
    out[n] = '\0';
}

static void repr_into(double x, text_t *t)
{
    char digits[20], buf[48];
    int n, decpt, i, k = 0;
    if (isnan(x)) {
        add(t, "nan");
        return;
    }
    if (signbit(x))
        buf[k++] = '-';
    if (isinf(x) || x == 0.0) {
        strcpy(buf + k, isinf(x) ? "inf" : "0.0");
        add(t, buf);
        return;
    }
    n = shortest_digits(x, digits, &decpt);
    if (decpt <= -4 || decpt > 16) {            /* Python's repr: exponent notation */
        buf[k++] = digits[0];
        if (n > 1) {
            buf[k++] = '.';
            for (i = 1; i < n; i++)
                buf[k++] = digits[i];
        }
        snprintf(buf + k, sizeof buf - (size_t)k, "e%c%02d", decpt - 1 < 0 ? '-' : '+',
                 abs(decpt - 1));
    } else if (decpt <= 0) {                    /* 0.000ddd */
        buf[k++] = '0', buf[k++] = '.';
        for (i = 0; i < -decpt; i++)
            buf[k++] = '0';
        for (i = 0; i < n; i++)
            buf[k++] = digits[i];
        buf[k] = '\0';
    } else {                                    /* ddd.ddd, ddd00.0 */
        for (i = 0; i < (n > decpt ? n : decpt); i++) {
            if (i == decpt)
                buf[k++] = '.';
            buf[k++] = i < n ? digits[i] : '0';
        }
        if (n <= decpt)
            buf[k++] = '.', buf[k++] = '0';
        buf[k] = '\0';
    }
    add(t, buf);
}

static void g_into(double x, text_t *t)
{
    char buf[40];
    if (isnan(x))
        add(t, "nan");                          /* Python ignores a NaN's sign */
    else if (isinf(x))
        add(t, x > 0 ? "inf" : "-inf");
    else {
        snprintf(buf, sizeof buf, "%g", x);    /* Python's 'g' is C's */
        add(t, buf);
    }
}

/* str of a Python int held exactly in a double */
static void int_into(double x, text_t *t)
{
    char buf[400];
    snprintf(buf, sizeof buf, "%.0f", x == 0.0 ? 0.0 : x);
    add(t, buf);
}

/* --- Python's repr of a string ------------------------------------------------- */

/* The code point of the UTF-8 sequence at s (its length in *n), or -1 if
   it is none. */
static long utf8_point(const unsigned char *s, int *n)
{
    long cp;
    int i, len = s[0] >= 0xF0 && s[0] < 0xF5 ? 4 : s[0] >= 0xE0 ? 3 : s[0] >= 0xC2 ? 2 : 0;
    static const long least[5] = {0, 0, 0x80, 0x800, 0x10000};
    *n = 1;
    if (len == 0)
        return -1;
    cp = s[0] & (0x7F >> len);
    for (i = 1; i < len; i++) {
        if ((s[i] & 0xC0) != 0x80)
            return -1;
        cp = (cp << 6) | (s[i] & 0x3F);
    }
    if (cp < least[len] || cp > 0x10FFFF || (cp >= 0xD800 && cp < 0xE000))
        return -1;
    *n = len;
    return cp;
}

/* Python's str.isprintable, for the characters this file knows: not the
   controls, the spaces but ' ', the line and paragraph separators, the
   usual format characters (Cf) and private use (Co). */
static int printable(long cp)
{
    static const long hidden[][2] = {
        {0x0, 0x1F}, {0x7F, 0xA0}, {0xAD, 0xAD}, {0x600, 0x605}, {0x61C, 0x61C},
        {0x6DD, 0x6DD}, {0x70F, 0x70F}, {0x180E, 0x180E}, {0x1680, 0x1680},
        {0x2000, 0x200F}, {0x2028, 0x202F}, {0x205F, 0x2064}, {0x2066, 0x206F},
        {0x3000, 0x3000}, {0xE000, 0xF8FF}, {0xFEFF, 0xFEFF}, {0xFFF9, 0xFFFB},
        {0xE0001, 0xE0001}, {0xE0020, 0xE007F}, {0xF0000, 0x10FFFF}};
    size_t i;
    for (i = 0; i < sizeof hidden / sizeof hidden[0]; i++)
        if (cp >= hidden[i][0] && cp <= hidden[i][1])
            return 0;
    return 1;
}

static void string_into(const char *s, text_t *t)
{
    const unsigned char *u = (const unsigned char *)(s ? s : "");
    char quote = strchr((const char *)u, '\'') && !strchr((const char *)u, '"') ? '"' : '\'';
    char buf[16];
    add_n(t, &quote, 1);
    while (*u) {
        int n = 1;
        long cp = *u < 0x80 ? (long)*u : utf8_point(u, &n);
        if (cp == '\\' || cp == quote)
            snprintf(buf, sizeof buf, "\\%c", (char)cp);
        else if (cp == '\t' || cp == '\n' || cp == '\r')
            snprintf(buf, sizeof buf, "\\%c", cp == '\t' ? 't' : cp == '\n' ? 'n' : 'r');
        else if (cp < 0)                            /* no UTF-8: Python never sees it */
            snprintf(buf, sizeof buf, "\\x%02x", *u);
        else if (printable(cp)) {
            add_n(t, (const char *)u, (size_t)n);
            u += n;
            continue;
        } else if (cp < 0x100)
            snprintf(buf, sizeof buf, "\\x%02lx", cp);
        else if (cp < 0x10000)
            snprintf(buf, sizeof buf, "\\u%04lx", cp);
        else
            snprintf(buf, sizeof buf, "\\U%08lx", cp);
        add(t, buf);
        u += n;
    }
    add_n(t, &quote, 1);
}

void fjr_repr(double x, char *out, int size)
{
    text_t t = {NULL, 0, 0, 0};
    repr_into(x, &t);
    copy_out(t.broken ? "" : t.s, out, size);
    free(t.s);
}

void fjr_format_g(double x, char *out, int size)
{
    text_t t = {NULL, 0, 0, 0};
    g_into(x, &t);
    copy_out(t.broken ? "" : t.s, out, size);
    free(t.s);
}

void fjr_repr_string(const char *s, char *out, int size)
{
    text_t t = {NULL, 0, 0, 0};
    string_into(s, &t);
    copy_out(t.broken ? "" : t.s, out, size);
    free(t.s);
}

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

/* --- messages as the Python raises them ----------------------------------------- */

static int find_group(const fjr_description_t *d, const char *name)
{
    int g;
    for (g = 0; g < d->n_groups; g++)
        if (strcmp(d->groups[g], name) == 0)
            return g;
    return -1;
}

static int find_field(const fjr_description_t *d, int group, const char *field)
{
    int vr;
    for (vr = 0; vr < d->n_vars; vr++)
        if (d->vars[vr].group == group && strcmp(d->vars[vr].field, field) == 0)
            return vr;
    return -1;
}

/* str of a Range (validated.Range.__str__, _number) */
static void range_into(double lo, double hi, int lo_open, int hi_open, int lo_int, int hi_int,
                       text_t *t)
{
    add(t, lo_open || lo == -INFINITY ? "(" : "[");
    (lo_int ? int_into : g_into)(lo, t);
    add(t, ", ");
    (hi_int ? int_into : g_into)(hi, t);
    add(t, hi_open || hi == INFINITY ? ")" : "]");
}

static void choices_into(const char *const *choices, text_t *t)
{
    int i;
    add(t, "(");
    for (i = 0; choices[i]; i++) {
        if (i > 0)
            add(t, ", ");
        string_into(choices[i], t);
    }
    add(t, i == 1 ? ",)" : ")");
}

/* validated.fail up to its value: "Owner.name = " (the caller adds the
   value, then " is outside the allowed range ", the range, fail_why) */
static void fail_start(text_t *t, const char *owner, const char *name)
{
    add(t, owner);
    add(t, ".");
    add(t, name);
    add(t, " = ");
}

/* validated.fail up to the range, of a float value */
static void fail_real(text_t *t, const char *owner, const char *name, double x)
{
    fail_start(t, owner, name);
    repr_into(x, t);
    add(t, " is outside the allowed range ");
}

static void fail_why(text_t *t, const char *why)
{
    if (why && *why) {
        add(t, ": ");
        add(t, why);
    }
}

/* The values a check reads: values[] and strings[], but for up to three
   value references that hold other values (the arm with its payload). */
typedef struct {
    const double *values;
    const char *const *strings;
    int n;
    int vr[3];
    double x[3];
} view_t;

static double value_of(const view_t *v, int vr)
{
    int i;
    for (i = 0; i < v->n; i++)
        if (v->vr[i] == vr)
            return v->x[i];
    return v->values[vr];
}

static void value_into(const fjr_variable_t *var, const view_t *v, int vr, text_t *t)
{
    double x = value_of(v, vr);
    if (var->type == FJR_T_STRING)
        string_into(v->strings ? v->strings[vr] : NULL, t);
    else if (var->type == FJR_T_REAL)
        repr_into(x, t);
    else if (var->type == FJR_T_BOOLEAN)
        add(t, x != 0.0 ? "True" : "False");
    else
        int_into(x, t);
}

/* Whether a String is one of its choices (an int or a float is none) */
static int chosen(const fjr_variable_t *var, const view_t *v, int vr)
{
    const char *s = v->strings && v->strings[vr] ? v->strings[vr] : "";
    int i;
    for (i = 0; var->choices[i]; i++)
        if (var->type == FJR_T_STRING && strcmp(s, var->choices[i]) == 0)
            return 1;
    return 0;
}

/* Range.__contains__ */
static int inside(const fjr_variable_t *var, double x)
{
    int above = var->lo_open ? x > var->lo : x >= var->lo;
    int below = var->hi_open ? x < var->hi : x <= var->hi;
    return above && below;
}

/* One field against its metadata (Validated.__post_init__'s loop body) */
static int check_field(const fjr_description_t *d, const view_t *v, int vr, text_t *t)
{
    const fjr_variable_t *var = &d->vars[vr];
    const char *why = var->doc;
    double x = value_of(v, vr);
    if (var->choices ? chosen(var, v, vr) : isfinite(x) && inside(var, x))
        return 0;
    if (!var->choices && !isfinite(x))
        why = "not a finite number";
    fail_start(t, var->owner, var->field);
    value_into(var, v, vr, t);
    add(t, " is outside the allowed range ");
    if (var->choices)
        choices_into(var->choices, t);
    else
        range_into(var->lo, var->hi, var->lo_open, var->hi_open, var->lo_int, var->hi_int, t);
    fail_why(t, why);
    return 1;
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

static int check_group(const fjr_description_t *d, const view_t *v, int g, text_t *t)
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

static int setup_check(const fjr_description_t *d, const view_t *v, int payload, text_t *t)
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

/* --- the FMU's names (fmi.Component._fmu_names) ---------------------------------- */

static int word(unsigned char c)
{
    return c == '_' || (c >= '0' && c <= '9') || (c >= 'A' && c <= 'Z') ||
           (c >= 'a' && c <= 'z') || c >= 0x80;
}

/* re.sub(rf"\b{owner}\.(?=\w)", f"{group}.", message) for each group in
   order, into out. */
void fjr_fmu_names(const fjr_description_t *d, const char *message, char *out, int size)
{
    text_t a = {NULL, 0, 0, 0}, b = {NULL, 0, 0, 0};
    int g;
    add(&a, message);
    for (g = 0; g < d->n_groups && !a.broken; g++) {
        const char *owner = d->owners[g], *s = a.s;
        size_t n = strlen(owner), i = 0;
        b.len = 0;
        add(&b, "");
        while (s[i]) {
            if ((i == 0 || !word((unsigned char)s[i - 1])) && strncmp(s + i, owner, n) == 0 &&
                s[i + n] == '.' && word((unsigned char)s[i + n + 1])) {
                add(&b, d->groups[g]);
                add(&b, ".");
                i += n + 1;
            } else
                add_n(&b, s + i++, 1);
        }
        {
            text_t swap = a;
            a = b, b = swap;
        }
    }
    copy_out(a.broken ? "out of memory while writing the message" : a.s, out, size);
    free(a.s);
    free(b.s);
}

/* The result of a check: the message renamed into msg. */
static int report(const fjr_description_t *d, int failed, text_t *t, char *msg, int size)
{
    if (failed)
        fjr_fmu_names(d, t->broken ? "out of memory while writing the message" : t->s, msg, size);
    else
        copy_out("", msg, size);
    free(t->s);
    return failed;
}

/* --- the API ------------------------------------------------------------------ */

int fjr_check_groups(const fjr_description_t *d, const double *values,
                     const char *const *strings, char *msg, int size)
{
    view_t v = {values, strings, 0, {0, 0, 0}, {0, 0, 0}};
    text_t t = {NULL, 0, 0, 0};
    int g, failed = 0;
    for (g = 0; g < d->n_groups && !failed; g++)
        failed = check_group(d, &v, g, &t);
    return report(d, failed, &t, msg, size);
}

int fjr_check_setup(const fjr_description_t *d, const double *values,
                    const char *const *strings, int payload, char *msg, int size)
{
    view_t v = {values, strings, 0, {0, 0, 0}, {0, 0, 0}};
    text_t t = {NULL, 0, 0, 0};
    return report(d, setup_check(d, &v, payload, &t), &t, msg, size);
}

int fjr_check_finite_parameters(const fjr_description_t *d, const unsigned int *vrs,
                                const double *values, int n, char *msg, int size)
{
    text_t t = {NULL, 0, 0, 0};
    int i;
    for (i = 0; i < n; i++) {
        const fjr_variable_t *var;
        if (vrs[i] >= (unsigned int)d->n_vars)
            continue;
        var = &d->vars[vrs[i]];
        if (var->causality == FJR_C_PARAMETER && var->type == FJR_T_REAL && !isfinite(values[i])) {
            add(&t, var->name);
            add(&t, " = ");
            repr_into(values[i], &t);
            add(&t, ": not a finite number");
            return report(d, 1, &t, msg, size);
        }
    }
    return report(d, 0, &t, msg, size);
}
