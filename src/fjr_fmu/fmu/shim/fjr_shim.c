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
 * 5. What a host from elsewhere needs (README "FMUs in other tools"):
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
#define _GNU_SOURCE
#include <dlfcn.h>
#include <limits.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>
#include <wchar.h>

#include "fast.h"
#include "fmi2Functions.h"

static void *real = NULL;
static char python_exe[PATH_MAX + 16];       /* the python3 found on PATH, or "" */
static char load_error[PATH_MAX + 512];      /* why libpython or the library did not load */

/* An FMU state the host holds: pythonfmu's state, in this instance's list. */
typedef struct state_s { struct state_s *next; fmi2FMUstate py; } state_t;

/* What the host holds: pythonfmu's instance and its fast path (or NULL),
   the host's callbacks and those pythonfmu gets, the live states. */
typedef struct {
    fmi2Component py;
    fjr_fast_t *fast;
    fmi2CallbackFunctions host, wrapped;
    int logging;
    char name[256];
    state_t *states;
} instance_t;

/* The Python C API the shim calls, looked up once in the libpython loaded
 * globally (the shim links against no Python): each entry is a member of
 * `py` and the symbol it comes from. */
#define PY_API(X)                                                             \
    X(int, IsInitialized, (void), "Py_IsInitialized")                         \
    X(void, InitializeEx, (int), "Py_InitializeEx")                           \
    X(void *, SaveThread, (void), "PyEval_SaveThread")                        \
    X(int, Ensure, (void), "PyGILState_Ensure")                               \
    X(void, Release, (int), "PyGILState_Release")                             \
    X(void *, Import, (const char *), "PyImport_ImportModule")                \
    X(void, DecRef, (void *), "Py_DecRef")                                    \
    X(void, Fetch, (void **, void **, void **), "PyErr_Fetch")                \
    X(void, Clear, (void), "PyErr_Clear")                                     \
    X(void *, Str, (void *), "PyObject_Str")                                  \
    X(const char *, AsUTF8, (void *), "PyUnicode_AsUTF8")                     \
    X(void *, SysGet, (const char *), "PySys_GetObject")                      \
    X(const char *, Version, (void), "Py_GetVersion")                         \
    X(void *, FromLong, (long), "PyLong_FromLong")                            \
    X(void *, AsVoidPtr, (void *), "PyLong_AsVoidPtr")                        \
    X(void *, DictGet, (void *, void *), "PyDict_GetItem")                    \
    X(int, DictDel, (void *, void *), "PyDict_DelItem")

#define PY_MEMBER(ret, name, args, symbol) ret (*name) args;
static struct { PY_API(PY_MEMBER) } py;

/* 1 once every entry of `py` is found (a CPython we know), else 0. */
static int python_api(void)
{
    static int found = 0;
    if (found) return 1;
    found = 1;
#define PY_RESOLVE(ret, name, args, symbol)                                   \
    py.name = (ret (*) args)dlsym(RTLD_DEFAULT, symbol);                      \
    found = found && py.name;
    PY_API(PY_RESOLVE)
    return found;
}

/* The fjr_fast_t the instance's Python made while pythonfmu ran its
 * constructor on this thread, or NULL (fjr_fmu.fmu.fast.hand_over): it is
 * left in the dict sys._fjr_fast under this thread's id, and taken from
 * there. The shim that instantiates is the one that takes it, wherever the
 * host loaded the binary from. */
static fjr_fast_t *take_fast(void)
{
    if (!python_api()) return NULL;
    int gil = py.Ensure();
    fjr_fast_t *fast = NULL;
    void *handed = py.SysGet("_fjr_fast");                    /* borrowed */
    void *key = py.FromLong((long)gettid());
    void *address = handed && key ? py.DictGet(handed, key) : NULL;   /* borrowed */
    if (address) {
        fast = (fjr_fast_t *)py.AsVoidPtr(address);
        py.DictDel(handed, key);
    }
    if (key) py.DecRef(key);
    py.Clear();
    py.Release(gil);
    return fast;
}

/* Start the interpreter as a Python host would have: named after the
 * python3 on PATH (so a venv's pyvenv.cfg applies), GIL released between
 * calls, never finalised (pythonfmu finalises only an interpreter it
 * started itself, from its worker thread at exit, which crashes with
 * numpy loaded). */
static void start_python(const char *exe)
{
    typedef void (*set_name_t)(const wchar_t *);
    typedef wchar_t *(*decode_t)(const char *, size_t *);
    set_name_t set_name = (set_name_t)dlsym(RTLD_DEFAULT, "Py_SetProgramName");  /* until 3.12 */
    decode_t decode = (decode_t)dlsym(RTLD_DEFAULT, "Py_DecodeLocale");
    if (!python_api() || py.IsInitialized()) return;
    if (exe && set_name && decode) set_name(decode(exe, NULL));   /* kept for ever */
    int *utf8_mode = (int *)dlsym(RTLD_DEFAULT, "Py_UTF8Mode");
    if (utf8_mode) *utf8_mode = 1;       /* paths are UTF-8 text, whatever the host's locale */
    py.InitializeEx(0);
    py.SaveThread();
}

static void load_libpython(void)
{
    if (dlsym(RTLD_DEFAULT, "Py_IsInitialized")) return;   /* a Python host */
    const char *path = getenv("PATH");
    char dir[PATH_MAX], resolved[PATH_MAX], lib[PATH_MAX + 256];
    char *exe = python_exe;
    const size_t exe_size = sizeof python_exe;
    const char *found = NULL;
    while (path && *path && !found) {
        size_t n = strcspn(path, ":");
        if (n > 0 && n < sizeof dir) {
            memcpy(dir, path, n);
            dir[n] = '\0';
            snprintf(exe, exe_size, "%s/python3", dir);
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
    if (!found) python_exe[0] = '\0';
    if (!dlopen(LIBPYTHON, RTLD_NOW | RTLD_GLOBAL)) {
        snprintf(load_error, sizeof load_error, "cannot load %s (%s): the FMU needs a python3 "
                 "of that version with numpy on PATH", LIBPYTHON, dlerror());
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
        if (!load_error[0])
            snprintf(load_error, sizeof load_error, "cannot load %s: %s", lib, dlerror());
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

/* --- what a host from elsewhere needs ---------------------------------------- */

/* A message for the host: errors always, the rest when logging is on;
   handed on whole, a % written %% (FMI 2.0: the message is a format
   string; hosts that read it as text, fmpy's ctypes callbacks, cannot
   expand arguments anyway). */
static void log_text(instance_t *c, fmi2Status status, const char *category, const char *text)
{
    if (!c->host.logger || (status < fmi2Error && !c->logging)) return;
    char out[16384];
    size_t k = 0;
    for (const char *p = text; *p && k + 2 < sizeof out; p++) {
        if (*p == '%') out[k++] = '%';
        out[k++] = *p;
    }
    out[k] = '\0';
    c->host.logger(c->host.componentEnvironment, c->name, status, category ? category : "", out);
}

static void shim_log(instance_t *c, fmi2Status status, const char *fmt, ...)
{
    char text[8192];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(text, sizeof text, fmt, ap);
    va_end(ap);
    log_text(c, status, status >= fmi2Error ? "logStatusError" : "logAll", text);
}

/* The logger pythonfmu gets. Its messages (the slaves' text, its own
   exceptions) come with no arguments: plain text, whatever % they hold. */
static void filtered_logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                            fmi2String category, fmi2String message, ...)
{
    log_text((instance_t *)env, status, category, message ? message : "");
    (void)name;
}

static int hex_digit(char ch)
{
    if (ch >= '0' && ch <= '9') return ch - '0';
    if (ch >= 'a' && ch <= 'f') return ch - 'a' + 10;
    if (ch >= 'A' && ch <= 'F') return ch - 'A' + 10;
    return -1;
}

/* Whether s is UTF-8 (Python takes the path as UTF-8 text). */
static int utf8(const unsigned char *s)
{
    while (*s) {
        int more = *s < 0x80 ? 0 : (*s & 0xE0) == 0xC0 ? 1 : (*s & 0xF0) == 0xE0 ? 2
                 : (*s & 0xF8) == 0xF0 ? 3 : -1;
        if (more < 0) return 0;
        for (s++; more > 0; more--, s++)
            if ((*s & 0xC0) != 0x80) return 0;
    }
    return 1;
}

/* The folder of a file URI (file:///p, file:/p, file://localhost/p), its
   percent-escapes decoded; NULL (and why) for anything else. */
static const char *resource_path(const char *uri, char *out, size_t n, const char **why)
{
    const char *p;
    if (!strncmp(uri, "file://localhost/", 17)) p = uri + 16;
    else if (!strncmp(uri, "file:///", 8)) p = uri + 7;
    else if (!strncmp(uri, "file:/", 6) && uri[6] != '/') p = uri + 5;
    else { *why = "is not a local file URI (file:///, file:/ or file://localhost/)"; return NULL; }
    size_t k = 0;
    for (; *p; p++) {
        int ch = (unsigned char)*p;
        if (ch == '%') {
            int hi = hex_digit(p[1]), lo = hi < 0 ? -1 : hex_digit(p[2]);
            if (lo < 0) { *why = "has a % not followed by two hex digits"; return NULL; }
            ch = hi * 16 + lo;
            p += 2;
            if (ch == 0) { *why = "holds %00"; return NULL; }
        }
        if (k + 1 >= n) { *why = "is too long"; return NULL; }
        out[k++] = (char)ch;
    }
    out[k] = '\0';
    if (!utf8((const unsigned char *)out)) { *why = "is not UTF-8 once decoded"; return NULL; }
    if (strstr(out, "%20")) { *why = "holds %20 once decoded, which pythonfmu would turn into a space"; return NULL; }
    return out;
}

/* Whether the interpreter can import numpy; if not, one line saying which
   python3, its version, what is missing and what to install. */
static int python_has_numpy(instance_t *c)
{
    if (!python_api()) return 1;                 /* not a CPython we know: pythonfmu will say */
    int gil = py.Ensure();
    void *numpy = py.Import("numpy");
    if (numpy) {
        py.DecRef(numpy);
        py.Release(gil);
        return 1;
    }
    void *type = NULL, *value = NULL, *tb = NULL;
    py.Fetch(&type, &value, &tb);
    void *text = value ? py.Str(value) : NULL;
    const char *reason = text ? py.AsUTF8(text) : NULL;
    void *executable = py.SysGet("executable");                 /* borrowed */
    const char *exe = executable ? py.AsUTF8(executable) : NULL;
    if (!exe || !*exe) exe = python_exe[0] ? python_exe : "python3";
    char ver[32], minor[32];
    snprintf(ver, sizeof ver, "%s", py.Version());
    ver[strcspn(ver, " ")] = '\0';                          /* 3.11.7 */
    const char *dot = strchr(ver, '.');
    snprintf(minor, sizeof minor, "%.*s", dot ? (int)(strcspn(dot + 1, ".") + (dot + 1 - ver)) : 0, ver);
    shim_log(c, fmi2Error, "%s: the python3 this FMU runs in, %s (Python %s), cannot import "
             "numpy (%s): the FMU needs Python's standard library and numpy; install it with "
             "'%s -m pip install numpy' or put a python%s with numpy first on PATH",
             c->name, exe, ver, reason ? reason : "not found", exe, minor);
    if (text) py.DecRef(text);
    if (type) py.DecRef(type);
    if (value) py.DecRef(value);
    if (tb) py.DecRef(tb);
    py.Release(gil);
    return 0;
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

static void free_states(instance_t *c);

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

static void free_states(instance_t *c)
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
