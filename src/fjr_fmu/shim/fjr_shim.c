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
 *
 * Compiled by fjr_fmu.build with -DLIBPYTHON="..." -DREAL_LIB="..."
 * -DSTATUS_VR=n, fast.h and the FMI 2.0 headers that fmpy ships.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <limits.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>
#include <wchar.h>

#include "fast.h"
#include "fmi2Functions.h"

static void *real = NULL;

/* What the host holds: pythonfmu's instance and its fast path (or NULL). */
typedef struct { fmi2Component py; fjr_fast_t *fast; } instance_t;

/* The instance's Python hands its fjr_fast_t over while fmi2Instantiate
 * runs it, on the instantiating thread (native.attach_shim). */
static __thread fjr_fast_t *attaching = NULL;

FMI2_Export void fjr_shim_attach(fjr_fast_t *fast) { attaching = fast; }

/* Start the interpreter as a Python host would have: named after the
 * python3 on PATH (so a venv's pyvenv.cfg applies), GIL released between
 * calls, never finalised (pythonfmu finalises only an interpreter it
 * started itself, from its worker thread at exit, which crashes with
 * numpy loaded). */
static void start_python(const char *exe)
{
    typedef int (*is_init_t)(void);
    typedef void (*init_t)(int);
    typedef void *(*save_t)(void);
    typedef void (*set_name_t)(const wchar_t *);
    typedef wchar_t *(*decode_t)(const char *, size_t *);
    is_init_t is_init = (is_init_t)dlsym(RTLD_DEFAULT, "Py_IsInitialized");
    init_t init = (init_t)dlsym(RTLD_DEFAULT, "Py_InitializeEx");
    save_t save = (save_t)dlsym(RTLD_DEFAULT, "PyEval_SaveThread");
    set_name_t set_name = (set_name_t)dlsym(RTLD_DEFAULT, "Py_SetProgramName");
    decode_t decode = (decode_t)dlsym(RTLD_DEFAULT, "Py_DecodeLocale");
    if (!is_init || !init || !save || is_init()) return;
    if (exe && set_name && decode) set_name(decode(exe, NULL));   /* kept for ever */
    init(0);
    save();
}

static void load_libpython(void)
{
    if (dlsym(RTLD_DEFAULT, "Py_IsInitialized")) return;   /* a Python host */
    const char *path = getenv("PATH");
    char dir[PATH_MAX], resolved[PATH_MAX], lib[PATH_MAX + 256];
    static char exe[PATH_MAX + 16];
    const char *found = NULL;
    while (path && *path && !found) {
        size_t n = strcspn(path, ":");
        if (n > 0 && n < sizeof dir) {
            memcpy(dir, path, n);
            dir[n] = '\0';
            snprintf(exe, sizeof exe, "%s/python3", dir);
            if (access(exe, X_OK) == 0 && realpath(exe, resolved)) {
                found = exe;
                char *slash = strrchr(resolved, '/');
                if (slash) *slash = '\0';                          /* <prefix>/bin */
                snprintf(lib, sizeof lib, "%s/../lib/%s", resolved, LIBPYTHON);
                if (dlopen(lib, RTLD_NOW | RTLD_GLOBAL)) {
                    start_python(found);
                    return;
                }
            }
        }
        path += n + (path[n] == ':');
    }
    if (!dlopen(LIBPYTHON, RTLD_NOW | RTLD_GLOBAL)) {
        fprintf(stderr, "fjr-cosim FMU: cannot load %s: %s\n", LIBPYTHON, dlerror());
        return;
    }
    start_python(found);
}

static void release_pystate(void)
{
    void (*release)(void) = (void (*)(void))dlsym(real, "finalizePythonInterpreter");
    if (release) release();
}

static int load(void)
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
        fprintf(stderr, "fjr-cosim FMU: cannot load %s: %s\n", lib, dlerror());
        return 0;
    }
    atexit(release_pystate);
    return 1;
}

#define RESOLVE(name, fail)                                              \
    static name##TYPE *fn = NULL;                                        \
    if (!fn) {                                                           \
        if (!load() || !(fn = (name##TYPE *)dlsym(real, #name))) return fail; \
    }

#define PY(c) (((instance_t *)(c))->py)

/* Python will see this call: C may not serve the instance until Python
   says so again (after a step it took). */
static void to_python(fmi2Component c)
{
    if (((instance_t *)c)->fast) ((instance_t *)c)->fast->ready = 0;
}

static fjr_fast_t *ready(fmi2Component c)
{
    fjr_fast_t *f = c ? ((instance_t *)c)->fast : NULL;
    return f && f->ready ? f : NULL;
}

static fmi2Status checked(fmi2Component c, fmi2Status s)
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
    RESOLVE(fmi2Instantiate, NULL)
    instance_t *c = calloc(1, sizeof *c);
    if (!c) return NULL;
    attaching = NULL;
    c->py = fn(name, type, guid, resources, cb, visible, logging);
    c->fast = attaching;
    attaching = NULL;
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
    attaching = NULL;
    fmi2Status s = fn(inst->py);
    inst->fast = attaching;
    attaching = NULL;
    return s;
}

FMI2_Export void fmi2FreeInstance(fmi2Component c)
{
    RESOLVE(fmi2FreeInstance, )
    if (!c) return;
    fn(PY(c));
    free(c);
}

FORWARD_C(fmi2Status, fmi2SetDebugLogging, fmi2Error,
        (fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cats[]), (PY(c), on, n, cats))
FORWARD_CHECKED(fmi2SetupExperiment,
        (fmi2Component c, fmi2Boolean tol_defined, fmi2Real tol, fmi2Real start,
         fmi2Boolean stop_defined, fmi2Real stop), (PY(c), tol_defined, tol, start, stop_defined, stop))
FORWARD_CHECKED(fmi2EnterInitializationMode, (fmi2Component c), (PY(c)))
FORWARD_CHECKED(fmi2ExitInitializationMode, (fmi2Component c), (PY(c)))
FORWARD_C(fmi2Status, fmi2Terminate, fmi2Error, (fmi2Component c), (PY(c)))
FORWARD_READ(fmi2Status, fmi2GetInteger, fmi2Error,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]), (PY(c), vr, n, v))
FORWARD_READ(fmi2Status, fmi2GetBoolean, fmi2Error,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]), (PY(c), vr, n, v))
FORWARD_READ(fmi2Status, fmi2GetString, fmi2Error,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]), (PY(c), vr, n, v))
FORWARD_CHECKED(fmi2SetInteger,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]), (PY(c), vr, n, v))
FORWARD_CHECKED(fmi2SetBoolean,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]), (PY(c), vr, n, v))
FORWARD_CHECKED(fmi2SetString,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]), (PY(c), vr, n, v))
FORWARD_READ(fmi2Status, fmi2GetFMUstate, fmi2Error, (fmi2Component c, fmi2FMUstate *s), (PY(c), s))
FORWARD_C(fmi2Status, fmi2SetFMUstate, fmi2Error, (fmi2Component c, fmi2FMUstate s), (PY(c), s))
FORWARD_READ(fmi2Status, fmi2FreeFMUstate, fmi2Error, (fmi2Component c, fmi2FMUstate *s), (PY(c), s))
FORWARD_READ(fmi2Status, fmi2SerializedFMUstateSize, fmi2Error,
        (fmi2Component c, fmi2FMUstate s, size_t *n), (PY(c), s, n))
FORWARD_READ(fmi2Status, fmi2SerializeFMUstate, fmi2Error,
        (fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n), (PY(c), s, b, n))
FORWARD_READ(fmi2Status, fmi2DeSerializeFMUstate, fmi2Error,
        (fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s), (PY(c), b, n, s))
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
    fjr_fast_t *f = ready(c);
    size_t i;
    for (i = 0; f && i < n; i++)
        if (vr[i] >= (fmi2ValueReference)f->n_vars || !f->kind[vr[i]]) f = NULL;
    if (!f) return fn(PY(c), vr, n, v);        /* Python (and its error for a non-Real) */
    for (i = 0; i < n; i++) v[i] = f->reals[vr[i]];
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
        if (vr[i] >= (fmi2ValueReference)f->n_vars || f->kind[vr[i]] != 1) f = NULL;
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
