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
 *
 * Compiled by fjr_fmu.build with -DLIBPYTHON="..." -DREAL_LIB="..."
 * -DSTATUS_VR=n and the FMI 2.0 headers that fmpy ships.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <limits.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>
#include <wchar.h>

#include "fmi2Functions.h"

static void *real = NULL;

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
    if (!real) fprintf(stderr, "fjr-cosim FMU: cannot load %s: %s\n", lib, dlerror());
    return real != NULL;
}

#define RESOLVE(name, fail)                                              \
    static name##TYPE *fn = NULL;                                        \
    if (!fn) {                                                           \
        if (!load() || !(fn = (name##TYPE *)dlsym(real, #name))) return fail; \
    }

static fmi2Status checked(fmi2Component c, fmi2Status s)
{
    RESOLVE(fmi2GetInteger, fmi2Error)
    if (s == fmi2Fatal) return s;
    fmi2ValueReference vr = STATUS_VR;
    fmi2Integer status = 0;
    if (fn(c, &vr, 1, &status) == fmi2OK && status >= fmi2Error) return fmi2Error;
    return s == fmi2Discard ? fmi2Error : s;   /* the slaves return False only on error */
}

#define FORWARD(ret, name, fail, params, args)                           \
    FMI2_Export ret name params { RESOLVE(name, fail) return fn args; }

#define FORWARD_CHECKED(name, params, args)                              \
    FMI2_Export fmi2Status name params { RESOLVE(name, fmi2Error) return checked(c, fn args); }

/* doStep: the slave's do_step returns False exactly when it failed, so an
   fmi2OK needs no second look (one call less per step). */
#define FORWARD_CHECKED_UNLESS_OK(name, params, args)                    \
    FMI2_Export fmi2Status name params {                                 \
        RESOLVE(name, fmi2Error)                                         \
        fmi2Status s = fn args;                                          \
        return s == fmi2OK ? s : checked(c, s);                          \
    }

FORWARD(const char *, fmi2GetTypesPlatform, "default", (void), ())
FORWARD(const char *, fmi2GetVersion, "2.0", (void), ())
FORWARD(fmi2Status, fmi2SetDebugLogging, fmi2Error,
        (fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cats[]), (c, on, n, cats))
FORWARD(fmi2Component, fmi2Instantiate, NULL,
        (fmi2String name, fmi2Type type, fmi2String guid, fmi2String resources,
         const fmi2CallbackFunctions *cb, fmi2Boolean visible, fmi2Boolean logging),
        (name, type, guid, resources, cb, visible, logging))
FMI2_Export void fmi2FreeInstance(fmi2Component c)
{
    RESOLVE(fmi2FreeInstance, )
    fn(c);
}
FORWARD_CHECKED(fmi2SetupExperiment,
        (fmi2Component c, fmi2Boolean tol_defined, fmi2Real tol, fmi2Real start,
         fmi2Boolean stop_defined, fmi2Real stop), (c, tol_defined, tol, start, stop_defined, stop))
FORWARD_CHECKED(fmi2EnterInitializationMode, (fmi2Component c), (c))
FORWARD_CHECKED(fmi2ExitInitializationMode, (fmi2Component c), (c))
FORWARD(fmi2Status, fmi2Terminate, fmi2Error, (fmi2Component c), (c))
FORWARD(fmi2Status, fmi2Reset, fmi2Error, (fmi2Component c), (c))
FORWARD(fmi2Status, fmi2GetReal, fmi2Error,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]), (c, vr, n, v))
FORWARD(fmi2Status, fmi2GetInteger, fmi2Error,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]), (c, vr, n, v))
FORWARD(fmi2Status, fmi2GetBoolean, fmi2Error,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]), (c, vr, n, v))
FORWARD(fmi2Status, fmi2GetString, fmi2Error,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]), (c, vr, n, v))
FORWARD(fmi2Status, fmi2SetReal, fmi2Error,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]), (c, vr, n, v))
FORWARD(fmi2Status, fmi2SetInteger, fmi2Error,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]), (c, vr, n, v))
FORWARD(fmi2Status, fmi2SetBoolean, fmi2Error,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]), (c, vr, n, v))
FORWARD(fmi2Status, fmi2SetString, fmi2Error,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]), (c, vr, n, v))
FORWARD(fmi2Status, fmi2GetFMUstate, fmi2Error, (fmi2Component c, fmi2FMUstate *s), (c, s))
FORWARD(fmi2Status, fmi2SetFMUstate, fmi2Error, (fmi2Component c, fmi2FMUstate s), (c, s))
FORWARD(fmi2Status, fmi2FreeFMUstate, fmi2Error, (fmi2Component c, fmi2FMUstate *s), (c, s))
FORWARD(fmi2Status, fmi2SerializedFMUstateSize, fmi2Error,
        (fmi2Component c, fmi2FMUstate s, size_t *n), (c, s, n))
FORWARD(fmi2Status, fmi2SerializeFMUstate, fmi2Error,
        (fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n), (c, s, b, n))
FORWARD(fmi2Status, fmi2DeSerializeFMUstate, fmi2Error,
        (fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s), (c, b, n, s))
FORWARD(fmi2Status, fmi2GetDirectionalDerivative, fmi2Error,
        (fmi2Component c, const fmi2ValueReference u[], size_t nu, const fmi2ValueReference z[],
         size_t nz, const fmi2Real dz[], fmi2Real dv[]), (c, u, nu, z, nz, dz, dv))
FORWARD(fmi2Status, fmi2SetRealInputDerivatives, fmi2Error,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer o[],
         const fmi2Real v[]), (c, vr, n, o, v))
FORWARD(fmi2Status, fmi2GetRealOutputDerivatives, fmi2Error,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer o[],
         fmi2Real v[]), (c, vr, n, o, v))
FORWARD_CHECKED_UNLESS_OK(fmi2DoStep,
        (fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean no_prior), (c, t, h, no_prior))
FORWARD(fmi2Status, fmi2CancelStep, fmi2Error, (fmi2Component c), (c))
FORWARD(fmi2Status, fmi2GetStatus, fmi2Error,
        (fmi2Component c, const fmi2StatusKind k, fmi2Status *v), (c, k, v))
FORWARD(fmi2Status, fmi2GetRealStatus, fmi2Error,
        (fmi2Component c, const fmi2StatusKind k, fmi2Real *v), (c, k, v))
FORWARD(fmi2Status, fmi2GetIntegerStatus, fmi2Error,
        (fmi2Component c, const fmi2StatusKind k, fmi2Integer *v), (c, k, v))
FORWARD(fmi2Status, fmi2GetBooleanStatus, fmi2Error,
        (fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v), (c, k, v))
FORWARD(fmi2Status, fmi2GetStringStatus, fmi2Error,
        (fmi2Component c, const fmi2StatusKind k, fmi2String *v), (c, k, v))
