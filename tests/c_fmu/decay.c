/* Decay: an FMI 2.0 co-simulation FMU written in plain C (no Python), for
 * the master's tests: x' = -k x + u by explicit Euler over each step,
 * x(0) = x0. Variables (modelDescription.xml beside this file):
 * Real k (0), x0 (1), u (2, input), x (3, output), x_max (4), u_max (5),
 * n_unreadable (6); Integer n (0, output: steps taken). Faults, each an
 * fmi2Error that the logger explains: a step that would take x past x_max;
 * after initialisation, an input u above u_max; n read once it reaches
 * n_unreadable. Compiled with -DMISBEHAVE=<statement>, the fourth step
 * runs that statement instead (hangs, exits, crashes, returns fmi2Pending). */
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

#ifdef MISBEHAVE
#include <signal.h>
#include <unistd.h>
#endif

typedef struct {
    fmi2CallbackFunctions cb;
    fmi2String name;
    double r[7];
    int n, initialised;
} Decay;

#define N_REALS 7
static const double START[N_REALS] = {2.0, 1.0, 0.0, 1.0, 1e300, 1e300, 1e300};

static fmi2Status fault(Decay *d, const char *why)
{
    d->cb.logger(d->cb.componentEnvironment, d->name, fmi2Error, "logError", why);
    return fmi2Error;
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[])
{
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String location,
                              const fmi2CallbackFunctions *cb, fmi2Boolean visible, fmi2Boolean log)
{
    Decay *d;
    if (type != fmi2CoSimulation || strcmp(guid, "{5c7a1e2e-decay-0001}")) return NULL;
    d = calloc(1, sizeof *d);
    if (!d) return NULL;
    d->cb = *cb;
    d->name = name;
    memcpy(d->r, START, sizeof START);
    return d;
}

void fmi2FreeInstance(fmi2Component c) { free(c); }

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tol_on, fmi2Real tol, fmi2Real t0,
                               fmi2Boolean stop_on, fmi2Real stop)
{
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) { return fmi2OK; }

fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    Decay *d = c;
    d->r[3] = d->r[1];
    d->initialised = 1;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) { return fmi2OK; }

fmi2Status fmi2Reset(fmi2Component c)
{
    Decay *d = c;
    memcpy(d->r, START, sizeof START);
    d->n = d->initialised = 0;
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[])
{
    Decay *d = c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= N_REALS) return fmi2Error;
        v[i] = d->r[vr[i]];
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[])
{
    Decay *d = c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= N_REALS || vr[i] == 3) return fmi2Error;
        if (vr[i] == 2 && d->initialised && v[i] > d->r[5]) return fault(d, "u exceeds u_max");
        d->r[vr[i]] = v[i];
    }
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[])
{
    Decay *d = c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] != 0) return fmi2Error;
        if (d->n >= d->r[6]) return fault(d, "n is unreadable");
        v[i] = d->n;
    }
    return fmi2OK;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean no_prior)
{
    Decay *d = c;
    double x = d->r[3] + h * (-d->r[0] * d->r[3] + d->r[2]);
    if (x > d->r[4]) return fault(d, "x would pass x_max");
#ifdef MISBEHAVE          /* a hostile variant (test_hostile_fmus.py): the fourth step */
    if (d->n == 3) MISBEHAVE;
#endif
    d->r[3] = x;
    d->n++;
    return fmi2OK;
}

/* what the master does not call */
#define UNSUPPORTED(f, ...) fmi2Status f(__VA_ARGS__) { return fmi2Error; }
UNSUPPORTED(fmi2GetBoolean, fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[])
UNSUPPORTED(fmi2GetString, fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[])
UNSUPPORTED(fmi2SetInteger, fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[])
UNSUPPORTED(fmi2SetBoolean, fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[])
UNSUPPORTED(fmi2SetString, fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[])
UNSUPPORTED(fmi2GetFMUstate, fmi2Component c, fmi2FMUstate *s)
UNSUPPORTED(fmi2SetFMUstate, fmi2Component c, fmi2FMUstate s)
UNSUPPORTED(fmi2FreeFMUstate, fmi2Component c, fmi2FMUstate *s)
UNSUPPORTED(fmi2SerializedFMUstateSize, fmi2Component c, fmi2FMUstate s, size_t *n)
UNSUPPORTED(fmi2SerializeFMUstate, fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n)
UNSUPPORTED(fmi2DeSerializeFMUstate, fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s)
UNSUPPORTED(fmi2GetDirectionalDerivative, fmi2Component c, const fmi2ValueReference u[], size_t nu,
            const fmi2ValueReference z[], size_t nz, const fmi2Real du[], fmi2Real dz[])
UNSUPPORTED(fmi2SetRealInputDerivatives, fmi2Component c, const fmi2ValueReference vr[], size_t n,
            const fmi2Integer order[], const fmi2Real v[])
UNSUPPORTED(fmi2GetRealOutputDerivatives, fmi2Component c, const fmi2ValueReference vr[], size_t n,
            const fmi2Integer order[], fmi2Real v[])
fmi2Status fmi2CancelStep(fmi2Component c) { return fmi2Error; }
UNSUPPORTED(fmi2GetStatus, fmi2Component c, const fmi2StatusKind s, fmi2Status *v)
UNSUPPORTED(fmi2GetRealStatus, fmi2Component c, const fmi2StatusKind s, fmi2Real *v)
UNSUPPORTED(fmi2GetIntegerStatus, fmi2Component c, const fmi2StatusKind s, fmi2Integer *v)
UNSUPPORTED(fmi2GetBooleanStatus, fmi2Component c, const fmi2StatusKind s, fmi2Boolean *v)
UNSUPPORTED(fmi2GetStringStatus, fmi2Component c, const fmi2StatusKind s, fmi2String *v)
