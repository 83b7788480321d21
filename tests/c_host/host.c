/* A minimal non-Python FMI 2.0 co-simulation host for the tests.
 * usage: host BINARY RESOURCES_URI GUID STEPS H VR...   (URI "-": NULL)
 * Runs instantiate .. doStep x STEPS .. terminate with the inputs at their
 * start values and prints the Real outputs VR... after every step. */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                   fmi2String category, fmi2String message, ...)
{
    va_list args;
    va_start(args, message);
    fprintf(stderr, "[%s %d] ", name, (int)status);
    vfprintf(stderr, message, args);
    fprintf(stderr, "\n");
    va_end(args);
    (void)env; (void)category;
}

#define GET(name)                                                        \
    name##TYPE *name = (name##TYPE *)dlsym(lib, #name);                  \
    if (!name) { fprintf(stderr, "missing %s\n", #name); return 2; }

int main(int argc, char **argv)
{
    if (argc < 6) { fprintf(stderr, "usage: host BINARY URI GUID STEPS H VR...\n"); return 2; }
    void *lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "dlopen: %s\n", dlerror()); return 2; }
    GET(fmi2Instantiate) GET(fmi2SetupExperiment) GET(fmi2EnterInitializationMode)
    GET(fmi2ExitInitializationMode) GET(fmi2DoStep) GET(fmi2GetReal)
    GET(fmi2Terminate) GET(fmi2FreeInstance)
    int steps = atoi(argv[4]);
    double h = atof(argv[5]);
    size_t n = (size_t)(argc - 6);
    fmi2ValueReference *vr = calloc(n, sizeof *vr);
    fmi2Real *values = calloc(n, sizeof *values);
    for (size_t i = 0; i < n; i++) vr[i] = (fmi2ValueReference)atoi(argv[6 + i]);
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    const char *uri = strcmp(argv[2], "-") ? argv[2] : NULL;
    fmi2Component c = fmi2Instantiate("c_host", fmi2CoSimulation, argv[3], uri, &cb,
                                      fmi2False, fmi2True);
    if (!c) { fprintf(stderr, "instantiate failed\n"); return 3; }
    if (fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) > fmi2Warning ||
        fmi2EnterInitializationMode(c) > fmi2Warning ||
        fmi2ExitInitializationMode(c) > fmi2Warning) { fprintf(stderr, "init failed\n"); return 3; }
    for (int k = 0; k < steps; k++) {
        if (fmi2DoStep(c, k * h, h, fmi2True) > fmi2Warning) {
            fprintf(stderr, "doStep %d failed\n", k);
            return 3;
        }
        if (fmi2GetReal(c, vr, n, values) > fmi2Warning) return 3;
        for (size_t i = 0; i < n; i++) printf(i ? ",%.17g" : "%.17g", values[i]);
        printf("\n");
        fflush(stdout);
    }
    fmi2Terminate(c);
    fmi2FreeInstance(c);
    fprintf(stderr, "host: done\n");
    return 0;
}
