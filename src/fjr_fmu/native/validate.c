/* Parameter validation in C with the Python's messages (description.h).
 *
 * The reference is the Python the pythonfmu FMU runs when it builds its
 * model: model/validated.py (Validated.__post_init__, fail, Range.__str__,
 * _number), model/parameters.py (Robot.check, Robot.with_payload,
 * Robot.a2_consistent_range, Payload.inertia_increments, Setup.check) and
 * fmu/lifecycle.py (Lifecycle._built) and fmu/fmi.py (Component._check_finite,
 * _guard, _fmu_names).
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
 *
 * In three files (validate.h what they share): this one the checks of
 * each field against its range or choices and the API; validate_text.c
 * Python's numbers and strings as text and the FMU's names in a message;
 * validate_classes.c the checks over more than one field (Robot.check,
 * Setup.check, Robot.with_payload) and the Python arithmetic they use.
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "validate.h"

/* --- messages as the Python raises them ----------------------------------------- */

int find_group(const fjr_description_t *d, const char *name)
{
    int g;
    for (g = 0; g < d->n_groups; g++)
        if (strcmp(d->groups[g], name) == 0)
            return g;
    return -1;
}

int find_field(const fjr_description_t *d, int group, const char *field)
{
    int vr;
    for (vr = 0; vr < d->n_vars; vr++)
        if (d->vars[vr].group == group && strcmp(d->vars[vr].field, field) == 0)
            return vr;
    return -1;
}

/* str of a Range (validated.Range.__str__, _number) */
void range_into(double lo, double hi, int lo_open, int hi_open, int lo_int, int hi_int,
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
void fail_real(text_t *t, const char *owner, const char *name, double x)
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

double value_of(const view_t *v, int vr)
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
int check_field(const fjr_description_t *d, const view_t *v, int vr, text_t *t)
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
