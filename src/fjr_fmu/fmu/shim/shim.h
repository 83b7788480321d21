/* What the shim's files share: fjr_shim.c (loading, instantiation, the
 * calls forwarded to pythonfmu and the fast path), host.c (the host's
 * logger, the resource URI), python.c (the interpreter and its C API),
 * states.c (FMU state handles). Private to the shim: nothing here is
 * visible to the host (INTERNAL). */
#ifndef FJR_SHIM_H
#define FJR_SHIM_H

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

#define INTERNAL __attribute__((visibility("hidden")))

extern INTERNAL void *real;                   /* pythonfmu's library */
extern INTERNAL char python_exe[PATH_MAX + 16];   /* the python3 found on PATH, or "" */
extern INTERNAL char load_error[PATH_MAX + 512];  /* why libpython or the library did not load */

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

#define RESOLVE(name, fail)                                              \
    static name##TYPE *fn = NULL;                                        \
    if (!fn) {                                                           \
        if (!load() || !(fn = (name##TYPE *)dlsym(real, #name))) return fail; \
    }

#define PY(c) (((instance_t *)(c))->py)

/* fjr_shim.c */
INTERNAL int load(void);
INTERNAL void to_python(fmi2Component c);
INTERNAL fmi2Status checked(fmi2Component c, fmi2Status s);
/* host.c */
INTERNAL void shim_log(instance_t *c, fmi2Status status, const char *fmt, ...);
INTERNAL void filtered_logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                              fmi2String category, fmi2String message, ...);
INTERNAL const char *resource_path(const char *uri, char *out, size_t n, const char **why);
/* python.c */
INTERNAL void load_libpython(void);
INTERNAL fjr_fast_t *take_fast(void);
INTERNAL int python_has_numpy(instance_t *c);
/* states.c */
INTERNAL void free_states(instance_t *c);

#endif
