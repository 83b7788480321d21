/* The FMI 2.0 co-simulation functions of the standalone FMUs, written once
 * for all three components: each binary is this file (and fmi2_states.c),
 * the instance (instance.c, instance_variables.c, component.c,
 * component_step.c, instance_state.c), the kernels, and its component's
 * generated description (fjr_description, fjr_io, fjr_guid). Nothing here
 * knows a robot; everything a call does is the instance's.
 *
 * What a host from elsewhere needs (the same as the pythonfmu FMUs' shim):
 * fmi2Error and fmi2Fatal messages reach the host's logger whether or not
 * logging is on, handed on whole with a % written %% (the message is a
 * format string); FMU states are handles the instance keeps, so a freed
 * state or another instance's is refused without being touched; a
 * deserialised state is checked before its handle is handed out.
 *
 * The FMU states' functions are fmi2_states.c's; fmi2_host.h is what the
 * two share.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2_host.h"

extern const fjr_description_t fjr_description;
extern const fjr_io_t fjr_io;
extern const char fjr_guid[];

void emit(const fmi2CallbackFunctions *cb, const char *name, int logging, fmi2Status status,
          const char *text)
{
    char out[2 * FJR_MESSAGE + 8];
    size_t k = 0;
    if (!cb || !cb->logger || (status < fmi2Error && !logging)) return;
    for (; *text && k + 2 < sizeof out; text++) {
        if (*text == '%') out[k++] = '%';
        out[k++] = *text;
    }
    out[k] = '\0';
    cb->logger(cb->componentEnvironment, name, status,
               status >= fmi2Error ? "logStatusError" : "logAll", out);
}

static void log_instance(fjr_instance_t *s, int status, const char *message)
{
    host_t *h = s->host;
    emit(&h->cb, s->name, h->logging, (fmi2Status)status, message);
}

fmi2Status status(int failed) { return failed ? fmi2Error : fmi2OK; }

FMI2_Export const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
FMI2_Export const char *fmi2GetVersion(void) { return fmi2Version; }

FMI2_Export fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid,
                                          fmi2String resources, const fmi2CallbackFunctions *cb,
                                          fmi2Boolean visible, fmi2Boolean logging)
{
    host_t *h;
    char why[512];
    (void)resources, (void)visible;
    if (!name || !*name) name = fjr_description.identifier;
    if (type != fmi2CoSimulation) {
        snprintf(why, sizeof why, "%s: %s is a co-simulation FMU only (fmi2CoSimulation)", name,
                 fjr_description.identifier);
        emit(cb, name, 1, fmi2Error, why);
        return NULL;
    }
    if (!guid || strcmp(guid, fjr_guid)) {
        snprintf(why, sizeof why, "%s: the GUID %s is not this FMU's (%s): a model description "
                 "of another build?", name, guid ? guid : "(none)", fjr_guid);
        emit(cb, name, 1, fmi2Error, why);
        return NULL;
    }
    h = calloc(1, sizeof *h);
    if (!h) return NULL;
    if (cb) h->cb = *cb;
    h->logging = logging != fmi2False;
    h->s = fjr_instance_new(&fjr_description, &fjr_io, name, log_instance, h);
    if (!h->s) {
        free(h);
        return NULL;
    }
    return h;
}

FMI2_Export void fmi2FreeInstance(fmi2Component c)
{
    if (!c) return;
    free_states(c);
    fjr_instance_free(S(c));
    free(c);
}

FMI2_Export fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n,
                                           const fmi2String categories[])
{
    (void)n, (void)categories;
    if (!c) return fmi2Error;
    ((host_t *)c)->logging = on != fmi2False;
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolerance_defined,
                                           fmi2Real tolerance, fmi2Real start,
                                           fmi2Boolean stop_defined, fmi2Real stop)
{
    (void)tolerance_defined, (void)tolerance, (void)stop_defined, (void)stop;
    return c ? status(fjr_setup_experiment(S(c), start)) : fmi2Error;
}

FMI2_Export fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    return c ? status(fjr_enter_initialisation(S(c))) : fmi2Error;
}

FMI2_Export fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    return c ? status(fjr_exit_initialisation(S(c))) : fmi2Error;
}

FMI2_Export fmi2Status fmi2Terminate(fmi2Component c) { return c ? fmi2OK : fmi2Error; }

FMI2_Export fmi2Status fmi2Reset(fmi2Component c)
{
    if (!c) return fmi2Error;
    fjr_instance_reset(S(c));
    return fmi2OK;
}

/* --- variables ------------------------------------------------------------------- */

#define GETTER(fn, ctype, TYPE)                                                          \
    FMI2_Export fmi2Status fn(fmi2Component c, const fmi2ValueReference vr[], size_t n,  \
                              ctype v[])                                                \
    {                                                                                    \
        double buffer[64];                                                               \
        size_t done = 0, i;                                                              \
        if (!c || (n && (!vr || !v))) return fmi2Error;                                  \
        while (done < n) {                                                               \
            size_t part = n - done < 64 ? n - done : 64;                                 \
            if (fjr_get(S(c), TYPE, vr + done, part, buffer)) return fmi2Error;          \
            for (i = 0; i < part; i++) v[done + i] = (ctype)buffer[i];                   \
            done += part;                                                                \
        }                                                                                \
        return fmi2OK;                                                                   \
    }

#define SETTER(fn, ctype, TYPE)                                                          \
    FMI2_Export fmi2Status fn(fmi2Component c, const fmi2ValueReference vr[], size_t n,  \
                              const ctype v[])                                          \
    {                                                                                    \
        double buffer[64];                                                               \
        size_t done = 0, i;                                                              \
        if (!c || (n && (!vr || !v))) return fmi2Error;                                  \
        while (done < n) {                                                               \
            size_t part = n - done < 64 ? n - done : 64;                                 \
            for (i = 0; i < part; i++) buffer[i] = (double)v[done + i];                  \
            if (fjr_set(S(c), TYPE, vr + done, part, buffer)) return fmi2Error;          \
            done += part;                                                                \
        }                                                                                \
        return fmi2OK;                                                                   \
    }

GETTER(fmi2GetReal, fmi2Real, FJR_T_REAL)
GETTER(fmi2GetInteger, fmi2Integer, FJR_T_INTEGER)
GETTER(fmi2GetBoolean, fmi2Boolean, FJR_T_BOOLEAN)
SETTER(fmi2SetReal, fmi2Real, FJR_T_REAL)
SETTER(fmi2SetInteger, fmi2Integer, FJR_T_INTEGER)
SETTER(fmi2SetBoolean, fmi2Boolean, FJR_T_BOOLEAN)

FMI2_Export fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                     fmi2String v[])
{
    if (!c || (n && (!vr || !v))) return fmi2Error;
    return status(fjr_get_string(S(c), vr, n, v));
}

FMI2_Export fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                     const fmi2String v[])
{
    if (!c || (n && (!vr || !v))) return fmi2Error;
    return status(fjr_set_string(S(c), vr, n, v));
}

/* --- stepping ---------------------------------------------------------------------- */

FMI2_Export fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean no_prior)
{
    (void)no_prior;
    return c ? status(fjr_do_step(S(c), t, h)) : fmi2Error;
}

/* Steps are never asynchronous here: there is nothing to cancel. */
FMI2_Export fmi2Status fmi2CancelStep(fmi2Component c)
{
    (void)c;
    return fmi2Error;
}

static fmi2Status refuse(fmi2Component c, const char *what)
{
    if (c) fjr_fail(S(c), what, "not supported by this FMU");
    return fmi2Error;
}

FMI2_Export fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status *v)
{
    (void)k, (void)v;
    return refuse(c, "fmi2GetStatus");
}

FMI2_Export fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v)
{
    (void)k, (void)v;
    return refuse(c, "fmi2GetRealStatus");
}

FMI2_Export fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k,
                                            fmi2Integer *v)
{
    (void)k, (void)v;
    return refuse(c, "fmi2GetIntegerStatus");
}

FMI2_Export fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k,
                                            fmi2Boolean *v)
{
    (void)k, (void)v;
    return refuse(c, "fmi2GetBooleanStatus");
}

FMI2_Export fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String *v)
{
    (void)k, (void)v;
    return refuse(c, "fmi2GetStringStatus");
}

FMI2_Export fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                                   size_t n, const fmi2Integer order[],
                                                   const fmi2Real v[])
{
    (void)vr, (void)n, (void)order, (void)v;
    return refuse(c, "fmi2SetRealInputDerivatives (canInterpolateInputs is false)");
}

FMI2_Export fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                                    size_t n, const fmi2Integer order[],
                                                    fmi2Real v[])
{
    (void)vr, (void)n, (void)order, (void)v;
    return refuse(c, "fmi2GetRealOutputDerivatives (maxOutputDerivativeOrder is 0)");
}

FMI2_Export fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[],
                                                    size_t nu, const fmi2ValueReference z[],
                                                    size_t nz, const fmi2Real du[], fmi2Real dz[])
{
    (void)u, (void)nu, (void)z, (void)nz, (void)du, (void)dz;
    return refuse(c, "fmi2GetDirectionalDerivative");
}
