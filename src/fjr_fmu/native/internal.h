/* FJR_INTERNAL: a function one C file shares with the others of its part
 * (declared in that part's header: validate.h, plant.h, component.h,
 * instance_internal.h, fmi2_host.h), kept out of every binary's exported
 * symbols as the shim's INTERNAL keeps its own: hidden on ELF, so the
 * kernels' library exports its fjr_ functions only and a standalone FMU
 * fmi2* only (its linux64 build also compiles with -fvisibility=hidden).
 * A win64 DLL exports only what is dllexport (FMI2_Export), and mingw-w64
 * has no visibility attribute (gcc warns, which -Werror makes an error). */
#ifndef FJR_INTERNAL_H
#define FJR_INTERNAL_H

#if defined(_WIN32)
#define FJR_INTERNAL
#else
#define FJR_INTERNAL __attribute__((visibility("hidden")))
#endif

#endif
