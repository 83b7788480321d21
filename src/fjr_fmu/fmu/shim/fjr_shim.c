/* The binary of each fjr-cosim FMU (linux64): a thin shim in front of
 * pythonfmu's library, which ships next to it as <id>_pythonfmu.so.
 *
 * 1. pythonfmu's library uses libpython's symbols but does not list
 *    libpython as a dependency, so a host that is not Python fails with
 *    "undefined symbol: _Py_NoneStruct". Unless the process already has
 *    Python's symbols, the shim loads libpython with RTLD_GLOBAL first: the
 *    one beside the first python3 on PATH (<prefix>/lib/LIBPYTHON), else
 *    LIBPYTHON from the system's library path.
 * 2. pythonfmu maps a failed Python call to fmi2Discard (do_step returning
 *    False) or fmi2Fatal (an exception). The slaves never raise; they log
 *    and set the Integer variable STATUS_VR to 3. After the calls that can
 *    fail, the shim reads it and returns fmi2Error.
 * 3. pythonfmu's library empties its static PyState pointer from an ELF
 *    destructor, which runs after the C++ destructor of that pointer: a
 *    use after free at process exit (valgrind: invalid read in
 *    finalizePythonInterpreter) that corrupts the heap, and aborts the
 *    host in some later free ("corrupted unsorted chunks"). The shim calls
 *    that finalizePythonInterpreter first, from an exit handler
 *    registered after the library is loaded (so it runs before the
 *    library's own): both then find the pointer empty.
 * 4. The fast path (fast.h): while the instance's Python has handed it a
 *    ready fjr_fast_t, the shim serves fmi2GetReal, fmi2SetReal of inputs
 *    and fmi2DoStep in C; a Python call per variable and step costs more
 *    than the step's maths. Everything else, and every step the C
 *    declines, goes to Python, which stays the authority.
 * 5. What a host from elsewhere needs (docs/fmus-in-other-tools.md; host.c):
 *    fmi2Error and fmi2Fatal messages reach the host's logger whether or
 *    not logging is on (pythonfmu gets logging on; the shim filters the
 *    rest); the resource URI is decoded here (pythonfmu strips only
 *    "file://" and decodes only %20); a python3 without numpy is one
 *    logged line and NULL from fmi2Instantiate; FMU states are handles
 *    the shim keeps per instance, so a freed state or another FMU's is
 *    refused without being touched, and a deserialised state is checked
 *    by the instance before its handle is handed out.
 *
 * Compiled by fjr_fmu.build with -DLIBPYTHON="..." -DREAL_LIB="..."
 * -DSTATUS_VR=n, fast.h and the FMI 2.0 headers that fmpy ships.
 */
#include "shim.h"

INTERNAL void *real = NULL;
INTERNAL char python_exe[PATH_MAX + 16];
INTERNAL char load_error[PATH_MAX + 512];

static void release_pystate(void)
{
    void (*release)(void) = (void (*)(void))dlsym(real, "finalizePythonInterpreter");
    if (release) release();
}

INTERNAL int load(void)
{
    if (real) return 1;
    load_libpython();
    Dl_info self;
    char lib[PATH_MAX + 256];
    if (!dladdr((void *)&load, &self) || !self.dli_fname) return 0;
    const char *slash = strrchr(self.dli_fname, '/');
    int dir_len = slash ? (int)(slash - self.dli_fname) + 1 : 0;   /* keeps the '/' */
    snprintf(lib, sizeof lib, "%.*s%s", dir_len, self.dli_fname, REAL_LIB);
    real = dlopen(lib, RTLD_NOW | RTLD_LOCAL);
    if (!real) {
        if (!load_error[0])
            snprintf(load_error, sizeof load_error, "cannot load %s: %s", lib, dlerror());
        return 0;
    }
    atexit(release_pystate);
    return 1;
}

/* Python will see this call: C may not serve the instance until Python
   says so again (after a step it took). */
INTERNAL void to_python(fmi2Component c)
{
    if (((instance_t *)c)->fast) ((instance_t *)c)->fast->ready = 0;
}

static fjr_fast_t *ready(fmi2Component c)
{
    fjr_fast_t *f = c ? ((instance_t *)c)->fast : NULL;
    return f && f->ready ? f : NULL;
}

INTERNAL fmi2Status checked(fmi2Component c, fmi2Status s)
{
    RESOLVE(fmi2GetInteger, fmi2Error)
    if (s == fmi2Fatal) return s;
    fmi2ValueReference vr = STATUS_VR;
    fmi2Integer status = 0;
    if (fn(PY(c), &vr, 1, &status) == fmi2OK && status >= fmi2Error) return fmi2Error;
    return s == fmi2Discard ? fmi2Error : s;   /* the slaves return False only on error */
}

/* A call with an instance: to Python, unwrapped. READ: one that changes
   nothing, so the fast path stays ready. */
#define FORWARD_C(ret, name, fail, params, args)                          \
    FMI2_Export ret name params {                                        \
        RESOLVE(name, fail)                                              \
        if (!c) return fail;                                             \
        to_python(c);                                                    \
        return fn args;                                                  \
    }

#define FORWARD_READ(ret, name, fail, params, args)                      \
    FMI2_Export ret name params {                                        \
        RESOLVE(name, fail)                                              \
        if (!c) return fail;                                             \
        return fn args;                                                  \
    }

/* Whether every one of the n references is a variable of a kind from lo
   to hi (fast.h); if not, fmi2Error's message names the first that is not,
   and Python never sees the read (pythonfmu's getters would raise:
   fmi2Fatal). A good read leaves the slave's status variable alone, so a
   host can still read it after a failed call. Without the table (a slave
   that never handed one over) Python's own check logs the error. */
static int kind_of(const fjr_fast_t *f, fmi2ValueReference vr)
{
    return vr < (fmi2ValueReference)f->n_vars ? f->kind[vr] : FJR_NO_VARIABLE;
}

static int readable(fmi2Component c, const fmi2ValueReference vr[], size_t n, int lo, int hi,
                    const char *type)
{
    const fjr_fast_t *f = ((instance_t *)c)->fast;
    size_t i;
    for (i = 0; f && i < n; i++) {
        int kind = kind_of(f, vr[i]);
        if (kind < lo || kind > hi) {
            shim_log((instance_t *)c, fmi2Error, "%s: reading variables failed: no %s variable "
                     "has the value reference %u", ((instance_t *)c)->name, type, vr[i]);
            return 0;
        }
    }
    return 1;
}

#define FORWARD_READ_CHECKED(name, kind, type, params, args)             \
    FMI2_Export fmi2Status name params {                                 \
        RESOLVE(name, fmi2Error)                                         \
        if (!c) return fmi2Error;                                        \
        if (!readable(c, vr, n, kind, kind, type)) return fmi2Error;      \
        return fn args;                                                  \
    }

#define FORWARD_CHECKED(name, params, args)                              \
    FMI2_Export fmi2Status name params {                                 \
        RESOLVE(name, fmi2Error)                                         \
        if (!c) return fmi2Error;                                        \
        to_python(c);                                                    \
        return checked(c, fn args);                                      \
    }

FMI2_Export const char *fmi2GetTypesPlatform(void)
{
    RESOLVE(fmi2GetTypesPlatform, "default")
    return fn();
}

FMI2_Export const char *fmi2GetVersion(void)
{
    RESOLVE(fmi2GetVersion, "2.0")
    return fn();
}

FMI2_Export fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid,
                                          fmi2String resources, const fmi2CallbackFunctions *cb,
                                          fmi2Boolean visible, fmi2Boolean logging)
{
    static fmi2InstantiateTYPE *fn = NULL;
    instance_t *c = calloc(1, sizeof *c);
    if (!c) return NULL;
    if (cb) c->host = *cb;
    c->logging = logging;
    snprintf(c->name, sizeof c->name, "%s", name ? name : "");
    if (!fn && (!load() || !(fn = (fmi2InstantiateTYPE *)dlsym(real, "fmi2Instantiate")))) {
        shim_log(c, fmi2Error, "%s: %s", c->name, load_error[0] ? load_error : "fmi2Instantiate not found");
        free(c);
        return NULL;
    }
    char path[PATH_MAX + 1];
    const char *why = NULL, *folder = NULL;
    if (!resources || !(folder = resource_path(resources, path, sizeof path, &why))) {
        shim_log(c, fmi2Error, "%s: the resource location %s %s", c->name,
                 resources ? resources : "(NULL)", resources ? why : "is missing: the FMU runs "
                 "the Python code in its resources folder");
        free(c);
        return NULL;
    }
    if (!python_has_numpy(c)) {
        free(c);
        return NULL;
    }
    c->wrapped = c->host;
    c->wrapped.logger = filtered_logger;
    c->wrapped.componentEnvironment = c;
    take_fast();                                              /* nothing stale */
    c->py = fn(name, type, guid, folder, &c->wrapped, visible, fmi2True);
    c->fast = take_fast();
    if (!c->py) {
        free(c);
        return NULL;
    }
    return c;
}

/* pythonfmu resets by making a new Python instance, which attaches its own
   fast path (the old one goes with the old instance). */
FMI2_Export fmi2Status fmi2Reset(fmi2Component c)
{
    RESOLVE(fmi2Reset, fmi2Error)
    if (!c) return fmi2Error;
    instance_t *inst = c;
    inst->fast = NULL;
    take_fast();
    fmi2Status s = fn(inst->py);
    inst->fast = take_fast();
    return s;
}

FMI2_Export void fmi2FreeInstance(fmi2Component c)
{
    RESOLVE(fmi2FreeInstance, )
    if (!c) return;
    free_states(c);
    fn(PY(c));
    free(c);
}

/* pythonfmu gets logging on (the shim filters), so its category filter
   is left at "all". */
FMI2_Export fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n,
                                           const fmi2String cats[])
{
    RESOLVE(fmi2SetDebugLogging, fmi2Error)
    if (!c) return fmi2Error;
    ((instance_t *)c)->logging = on;
    (void)n; (void)cats;
    return fn(PY(c), fmi2True, 0, NULL);
}

FORWARD_CHECKED(fmi2SetupExperiment,
        (fmi2Component c, fmi2Boolean tol_defined, fmi2Real tol, fmi2Real start,
         fmi2Boolean stop_defined, fmi2Real stop), (PY(c), tol_defined, tol, start, stop_defined, stop))
FORWARD_CHECKED(fmi2EnterInitializationMode, (fmi2Component c), (PY(c)))
FORWARD_CHECKED(fmi2ExitInitializationMode, (fmi2Component c), (PY(c)))
FORWARD_C(fmi2Status, fmi2Terminate, fmi2Error, (fmi2Component c), (PY(c)))
FORWARD_READ_CHECKED(fmi2GetInteger, FJR_INTEGER, "Integer",
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]), (PY(c), vr, n, v))
FORWARD_READ_CHECKED(fmi2GetBoolean, FJR_BOOLEAN, "Boolean",
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]), (PY(c), vr, n, v))
FORWARD_READ_CHECKED(fmi2GetString, FJR_STRING, "String",
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]), (PY(c), vr, n, v))
FORWARD_CHECKED(fmi2SetInteger,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]), (PY(c), vr, n, v))
FORWARD_CHECKED(fmi2SetBoolean,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]), (PY(c), vr, n, v))
FORWARD_CHECKED(fmi2SetString,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]), (PY(c), vr, n, v))
FORWARD_READ(fmi2Status, fmi2GetDirectionalDerivative, fmi2Error,
        (fmi2Component c, const fmi2ValueReference u[], size_t nu, const fmi2ValueReference z[],
         size_t nz, const fmi2Real dz[], fmi2Real dv[]), (PY(c), u, nu, z, nz, dz, dv))
FORWARD_C(fmi2Status, fmi2SetRealInputDerivatives, fmi2Error,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer o[],
         const fmi2Real v[]), (PY(c), vr, n, o, v))
FORWARD_READ(fmi2Status, fmi2GetRealOutputDerivatives, fmi2Error,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer o[],
         fmi2Real v[]), (PY(c), vr, n, o, v))
FORWARD_C(fmi2Status, fmi2CancelStep, fmi2Error, (fmi2Component c), (PY(c)))
FORWARD_READ(fmi2Status, fmi2GetStatus, fmi2Error,
        (fmi2Component c, const fmi2StatusKind k, fmi2Status *v), (PY(c), k, v))
FORWARD_READ(fmi2Status, fmi2GetRealStatus, fmi2Error,
        (fmi2Component c, const fmi2StatusKind k, fmi2Real *v), (PY(c), k, v))
FORWARD_READ(fmi2Status, fmi2GetIntegerStatus, fmi2Error,
        (fmi2Component c, const fmi2StatusKind k, fmi2Integer *v), (PY(c), k, v))
FORWARD_READ(fmi2Status, fmi2GetBooleanStatus, fmi2Error,
        (fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v), (PY(c), k, v))
FORWARD_READ(fmi2Status, fmi2GetStringStatus, fmi2Error,
        (fmi2Component c, const fmi2StatusKind k, fmi2String *v), (PY(c), k, v))

/* --- the fast path ---------------------------------------------------------- */

FMI2_Export fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                   fmi2Real v[])
{
    RESOLVE(fmi2GetReal, fmi2Error)
    if (!c) return fmi2Error;
    if (!readable(c, vr, n, FJR_REAL_INPUT, FJR_REAL, "Real")) return fmi2Error;
    fjr_fast_t *f = ready(c);
    if (!f) return fn(PY(c), vr, n, v);
    for (size_t i = 0; i < n; i++) v[i] = f->reals[vr[i]];
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                   const fmi2Real v[])
{
    RESOLVE(fmi2SetReal, fmi2Error)
    if (!c) return fmi2Error;
    fjr_fast_t *f = ready(c);
    size_t i;
    for (i = 0; f && i < n; i++)
        if (kind_of(f, vr[i]) != FJR_REAL_INPUT) f = NULL;
    if (!f) {                                  /* a parameter: Python sees it before the next step */
        to_python(c);
        return checked(c, fn(PY(c), vr, n, v));
    }
    for (i = 0; i < n; i++) f->reals[vr[i]] = v[i];
    return fmi2OK;
}

/* The slave's do_step returns False exactly when it failed, so an fmi2OK
   from Python needs no second look. */
FMI2_Export fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean no_prior)
{
    RESOLVE(fmi2DoStep, fmi2Error)
    if (!c) return fmi2Error;
    fjr_fast_t *f = ready(c);
    if (f && f->step(f, t, h) == 0) return fmi2OK;
    to_python(c);
    fmi2Status s = fn(PY(c), t, h, no_prior);
    return s == fmi2OK ? s : checked(c, s);
}

