/* A standalone FMU instance's variables (instance.h): found by name for the
 * components (fjr_find, fjr_value, fjr_text, fjr_choice), and read and set
 * through FMI as fmi.Component does it (fjr_get, fjr_set and their String
 * twins): an unknown value reference or one of another type refused, a
 * fixed parameter refused once initialised (_check_settable), a Real
 * parameter set to NaN or an infinity refused (_check_finite), an output
 * read in initialisation mode computed first.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "instance.h"
#include "instance_internal.h"

/* --- variables ------------------------------------------------------------- */

int fjr_find(const fjr_description_t *d, const char *name)
{
    int vr;
    for (vr = 0; vr < d->n_vars; vr++)
        if (!strcmp(d->vars[vr].name, name)) return vr;
    return -1;
}

/* the value of parameter or input `name` (a name the description lacks is
   a build error that the tests catch: NaN fails every check) */
double fjr_value(const fjr_instance_t *s, const char *name)
{
    int vr = fjr_find(s->d, name);
    return vr < 0 ? NAN : s->values[vr];
}

const char *fjr_text(const fjr_instance_t *s, const char *name)
{
    int vr = fjr_find(s->d, name);
    return vr < 0 || !s->strings[vr] ? "" : s->strings[vr];
}

int fjr_choice(const fjr_instance_t *s, const char *name)
{
    int vr = fjr_find(s->d, name), i;
    const char *const *c = vr < 0 ? NULL : s->d->vars[vr].choices;
    for (i = 0; c && c[i]; i++)
        if (!strcmp(c[i], fjr_text(s, name))) return i;
    return -1;
}

/* --- reading and setting variables ---------------------------------------------- */

static int known(fjr_instance_t *s, int type, const unsigned *vr, size_t n, const char *what)
{
    static const char *const names[] = {"Real", "Integer", "Boolean", "String"};
    size_t i;
    for (i = 0; i < n; i++)
        if (vr[i] >= (unsigned)s->d->n_vars || s->d->vars[vr[i]].type != type) {
            snprintf(s->message, sizeof s->message, "%s: %s failed: no %s variable has the value "
                     "reference %u", s->name, what, names[type], vr[i]);
            if (s->log) s->log(s, 3, s->message);
            return 0;
        }
    return 1;
}

int fjr_get(fjr_instance_t *s, int type, const unsigned *vr, size_t n, double *out)
{
    size_t i;
    if (!known(s, type, vr, n, "reading variables")) return FAILED;
    if (s->initialising)
        for (i = 0; i < n; i++)
            if (s->d->vars[vr[i]].causality == FJR_C_OUTPUT) {
                void (*log)(fjr_instance_t *, int, const char *) = s->log;
                double status = s->values[s->d->status_vr];
                s->log = NULL;              /* reported by exitInitializationMode */
                initialise(s);
                s->log = log;
                s->values[s->d->status_vr] = status;
                break;
            }
    for (i = 0; i < n; i++) out[i] = s->values[vr[i]];
    return OK;
}

int fjr_get_string(fjr_instance_t *s, const unsigned *vr, size_t n, const char **out)
{
    size_t i;
    if (!known(s, FJR_T_STRING, vr, n, "reading variables")) return FAILED;
    for (i = 0; i < n; i++) out[i] = s->strings[vr[i]] ? s->strings[vr[i]] : "";
    return OK;
}

/* Component._check_settable: a fixed parameter may not change once
   initialised. */
static int settable(fjr_instance_t *s, const unsigned *vr, size_t n)
{
    char fixed[1024] = "";
    size_t i;
    int bad = 0;
    if (s->core.kind < 0 || s->initialising) return 1;
    for (i = 0; i < n; i++) {
        const fjr_variable_t *v = &s->d->vars[vr[i]];
        if (v->causality != FJR_C_PARAMETER || v->tunable) continue;
        if (bad++) strncat(fixed, ", ", sizeof fixed - strlen(fixed) - 1);
        strncat(fixed, v->name, sizeof fixed - strlen(fixed) - 1);
    }
    if (!bad) return 1;
    fjr_fail(s, "setting variables", "%s cannot change after initialisation: fixed parameters "
         "(tunable: %s)", fixed, !strcmp(s->d->name, "controller") ? "gains.*" : "none");
    return 0;
}

int fjr_set(fjr_instance_t *s, int type, const unsigned *vr, size_t n, const double *in_)
{
    size_t i;
    if (!known(s, type, vr, n, "setting variables") || !settable(s, vr, n)) return FAILED;
    if (type == FJR_T_REAL)
        for (i = 0; i < n; i++)
            if (s->d->vars[vr[i]].causality == FJR_C_PARAMETER && !isfinite(in_[i]))
                return fjr_fail(s, "setting variables", "%s = %s: not a finite number",
                            s->d->vars[vr[i]].name, fjr_r(in_[i]));
    for (i = 0; i < n; i++) s->values[vr[i]] = in_[i];
    return ok(s);
}

int fjr_set_string(fjr_instance_t *s, const unsigned *vr, size_t n, const char *const *in_)
{
    size_t i;
    if (!known(s, FJR_T_STRING, vr, n, "setting variables") || !settable(s, vr, n)) return FAILED;
    for (i = 0; i < n; i++) {
        char *copy = strdup(in_[i] ? in_[i] : "");
        if (!copy) return fjr_fail(s, "setting variables", "out of memory");
        free(s->strings[vr[i]]);
        s->strings[vr[i]] = copy;
    }
    return ok(s);
}
