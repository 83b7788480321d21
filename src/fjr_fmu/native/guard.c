/* The last word of a run whose process an FMU ends from inside one of its
 * calls (fjr_fmu.app.guard, master.h): exit() runs the atexit hook, a crash
 * (SIGSEGV, SIGBUS, SIGFPE, SIGILL, SIGABRT) the signal handler. Both write
 * one line naming the component whose call runs (at->current, set by
 * master.c and by the Python loop) and the time of the step; after exit()
 * the rows so far are kept (kept(), Python's, while the interpreter is
 * whole: the guard is armed only during a run) and the process ends with
 * FJR_EXITED_CODE, for an FMU's exit(0) is no success of the run; a crash is
 * re-raised for the handler it had before (faulthandler's, or the
 * default action: a core dump where enabled). The
 * handler uses only write() and its own number formatting (both
 * async-signal-safe). POSIX only, as the library is. */
#define _POSIX_C_SOURCE 200809L      /* sigaction */
#include <math.h>
#include <signal.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "master.h"

static const fjr_stop_t *volatile watched;   /* armed while not NULL */
static const char *const *names;
static double t0, h;
static void (*kept)(void);
static int hooked;
static const int CRASHES[] = {SIGSEGV, SIGBUS, SIGFPE, SIGILL, SIGABRT};
#define N_CRASHES (int)(sizeof CRASHES / sizeof CRASHES[0])
static struct sigaction before[N_CRASHES];   /* what handled them before (faulthandler, ...) */

static size_t put(char *out, size_t at, size_t cap, const char *text)
{
    while (*text && at + 1 < cap) out[at++] = *text++;
    out[at] = 0;
    return at;
}

/* n >= 0 in decimal, at least `digits` digits */
static size_t put_integer(char *out, size_t at, size_t cap, long long n, int digits)
{
    char d[24];
    int i = 0;
    do { d[i++] = (char)('0' + n % 10); n /= 10; } while ((n || i < digits) && i < 23);
    while (i && at + 1 < cap) out[at++] = d[--i];
    out[at] = 0;
    return at;
}

/* t with at most 6 decimals, trailing zeros dropped (0.03, 1.5, 12) */
static size_t put_time(char *out, size_t at, size_t cap, double t)
{
    long long us;
    if (!isfinite(t) || fabs(t) > 9e12) return put(out, at, cap, "?");
    if (t < 0) { at = put(out, at, cap, "-"); t = -t; }
    us = (long long)(t * 1e6 + 0.5);
    at = put_integer(out, at, cap, us / 1000000, 1);
    if (us % 1000000) {
        long long frac = us % 1000000;
        int digits = 6;
        while (frac % 10 == 0) { frac /= 10; digits--; }
        at = put(out, at, cap, ".");
        at = put_integer(out, at, cap, frac, digits);
    }
    return at;
}

static void say(const char *what)
{
    char line[512];
    size_t at = put(line, 0, sizeof line, "fjr-cosim run: error: ");
    const fjr_stop_t *w = watched;
    int i = w ? w->current : -1;
    if (i >= 0) {
        at = put(line, at, sizeof line, "component '");
        at = put(line, at, sizeof line, names[i]);
        at = put(line, at, sizeof line, "' ");
    } else {
        at = put(line, at, sizeof line, "an FMU ");
    }
    at = put(line, at, sizeof line, what);
    at = put(line, at, sizeof line, " in the step from t = ");
    at = put_time(line, at, sizeof line, w ? t0 + (double)w->k * h : NAN);
    at = put(line, at, sizeof line, " s\n");
    if (write(2, line, at) < 0) return;
}

static void on_crash(int sig)
{
    int i;
    if (watched) {
        say(sig == SIGSEGV ? "crashed (SIGSEGV, a segmentation fault)"
            : sig == SIGBUS ? "crashed (SIGBUS)" : sig == SIGFPE ? "crashed (SIGFPE)"
            : sig == SIGILL ? "crashed (SIGILL)" : "aborted (SIGABRT)");
        watched = NULL;
    }
    for (i = 0; i < N_CRASHES; i++)           /* the handler before, or the default, */
        if (CRASHES[i] == sig) sigaction(sig, &before[i], NULL);
    raise(sig);                               /* takes it from here */
}

static void on_exit_hook(void)
{
    if (!watched) return;                   /* not inside a run: an ordinary exit */
    say("ended the process (exit)");
    if (kept) kept();
    _exit(FJR_EXITED_CODE);
}

int fjr_guard_arm(const fjr_stop_t *at, const char *const *component_names, double start,
                  double step, void (*keep)(void))
{
    struct sigaction action;
    int i;
    names = component_names;
    t0 = start;
    h = step;
    kept = keep;
    if (!hooked) {
        if (atexit(on_exit_hook)) return 1;
        memset(&action, 0, sizeof action);
        action.sa_handler = on_crash;
        sigemptyset(&action.sa_mask);
        action.sa_flags = SA_NODEFER;
        for (i = 0; i < N_CRASHES; i++)
            if (sigaction(CRASHES[i], &action, &before[i])) return 1;
        hooked = 1;
    }
    watched = at;
    return 0;
}

void fjr_guard_disarm(void) { watched = NULL; }
