/* FMU states: handles the shim keeps per instance, so a freed state or
 * another FMU's is refused without being touched, and a deserialised
 * state is checked by the instance before its handle is handed out. */
#include "shim.h"

/* --- FMU states: handles of this instance ------------------------------------- */

/* The link that holds state s in c's list, or NULL: s is compared, never
   read, so a freed state or another FMU's is refused safely. */
static state_t **find_state(instance_t *c, fmi2FMUstate s)
{
    for (state_t **p = &c->states; *p; p = &(*p)->next)
        if ((fmi2FMUstate)*p == s) return p;
    return NULL;
}

static state_t **known_state(fmi2Component c, fmi2FMUstate s, const char *call)
{
    state_t **p = s ? find_state(c, s) : NULL;
    if (!p)
        shim_log(c, fmi2Error, "%s: %s: %p is not a live FMU state of this instance (freed, "
                 "of another instance or FMU, or never made)", ((instance_t *)c)->name, call, s);
    return p;
}

static void free_py_state(fmi2Component c, fmi2FMUstate py)
{
    RESOLVE(fmi2FreeFMUstate, )
    fn(PY(c), &py);
}

/* Put pythonfmu's state py in c's list and give the host its handle. */
static fmi2Status hand_out(instance_t *c, fmi2FMUstate py, fmi2FMUstate *s, fmi2Status status)
{
    state_t *n = calloc(1, sizeof *n);
    if (!n) {
        free_py_state(c, py);
        return fmi2Error;
    }
    n->py = py;
    n->next = c->states;
    c->states = n;
    *s = n;
    return status;
}

INTERNAL void free_states(instance_t *c)
{
    while (c->states) {
        state_t *n = c->states;
        c->states = n->next;
        free_py_state(c, n->py);
        free(n);
    }
}

FMI2_Export fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s)
{
    RESOLVE(fmi2GetFMUstate, fmi2Error)
    if (!c || !s) return fmi2Error;
    state_t **old = NULL;
    if (*s && !(old = known_state(c, *s, "fmi2GetFMUstate"))) return fmi2Error;
    fmi2FMUstate py = NULL;
    fmi2Status status = fn(PY(c), &py);
    if (status > fmi2Warning || !py) return status > fmi2Warning ? status : fmi2Error;
    if (old) {                                   /* the host reuses its state: overwrite */
        free_py_state(c, (*old)->py);
        (*old)->py = py;
        return status;
    }
    return hand_out(c, py, s, status);
}

FMI2_Export fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s)
{
    RESOLVE(fmi2SetFMUstate, fmi2Error)
    if (!c) return fmi2Error;
    state_t **p = known_state(c, s, "fmi2SetFMUstate");
    if (!p) return fmi2Error;
    to_python(c);
    return checked(c, fn(PY(c), (*p)->py));
}

FMI2_Export fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s)
{
    if (!c) return fmi2Error;
    if (!s || !*s) return fmi2OK;                /* FMI 2.0: nothing to free */
    state_t **p = known_state(c, *s, "fmi2FreeFMUstate");
    if (!p) return fmi2Error;
    state_t *n = *p;
    *p = n->next;
    free_py_state(c, n->py);
    free(n);
    *s = NULL;
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *size)
{
    RESOLVE(fmi2SerializedFMUstateSize, fmi2Error)
    if (!c || !size) return fmi2Error;
    state_t **p = known_state(c, s, "fmi2SerializedFMUstateSize");
    return p ? fn(PY(c), (*p)->py, size) : fmi2Error;
}

FMI2_Export fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n)
{
    RESOLVE(fmi2SerializeFMUstate, fmi2Error)
    if (!c || (!b && n)) return fmi2Error;
    state_t **p = known_state(c, s, "fmi2SerializeFMUstate");
    return p ? fn(PY(c), (*p)->py, b, n) : fmi2Error;
}

/* pythonfmu makes the state from the bytes without looking at them; the
   instance checks them (its _set_fmu_state on an unchecked state only
   checks) before the host gets a handle. */
FMI2_Export fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n,
                                               fmi2FMUstate *s)
{
    RESOLVE(fmi2DeSerializeFMUstate, fmi2Error)
    static fmi2SetFMUstateTYPE *check = NULL;
    if (!check && !(check = (fmi2SetFMUstateTYPE *)dlsym(real, "fmi2SetFMUstate"))) return fmi2Error;
    if (!c || !s || (!b && n)) return fmi2Error;
    fmi2FMUstate py = NULL;
    fmi2Status status = fn(PY(c), b, n, &py);
    if (status > fmi2Warning || !py) return status > fmi2Warning ? status : fmi2Error;
    to_python(c);
    if (checked(c, check(PY(c), py)) > fmi2Warning) {
        free_py_state(c, py);
        return fmi2Error;
    }
    return hand_out(c, py, s, fmi2OK);
}
