/* The shim's Python: the interpreter started as a Python host would have
 * (libpython loaded globally first), the C API it calls, the fast-path
 * hand-over and the numpy check (see fjr_shim.c's header). */
#include "shim.h"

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
INTERNAL fjr_fast_t *take_fast(void)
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

INTERNAL void load_libpython(void)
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

/* Whether the interpreter can import numpy; if not, one line saying which
   python3, its version, what is missing and what to install. */
INTERNAL int python_has_numpy(instance_t *c)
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
