/* cosim: a fixed-step FMI 2.0 co-simulation master for N FMUs in C99, for
 * the tests: no dependency but the C runtime (and libdl on Linux); the same
 * source builds for linux64 (cc) and win64 (x86_64-w64-mingw32-gcc).
 *
 * usage: cosim CONFIG RESULTS.csv
 * CONFIG: one statement a line, words separated by blanks (names and paths
 * without blanks), a line starting with # is a comment:
 *   fmu NAME DIR MODEL_IDENTIFIER GUID   DIR: the unpacked FMU (absolute)
 *   set NAME VR TYPE VALUE               a start value, set in initialisation
 *                                        mode (TYPE Real, Integer, Boolean
 *                                        (0/1) or String: the rest of the line)
 *   connect FROM VR TO VR TYPE [FACTOR OFFSET]  input = FACTOR output + OFFSET
 *                                        (Real; Integer and Boolean as they are)
 *   record NAME VR TYPE COLUMN           a column of the results
 *   start T0 (default 0), step H, stop T
 *   order NAME...                        (default: the order of the fmu lines)
 *   algorithm gauss-seidel|jacobi        (default gauss-seidel)
 * The run: each FMU instantiated (resources: file URI of DIR/resources),
 * setupExperiment(T0, T), enterInitializationMode, its set values; the
 * connections' values passed in file order until no input changes (at most
 * SETTLE_ROUNDS rounds); exitInitializationMode; outputs read. Then at each
 * communication point t_k = T0 + k H (k an integer), in the given order,
 * each FMU gets its inputs from the outputs (Gauss-Seidel: as just read
 * after the FMUs before it stepped; Jacobi: all as read at t_k), steps from
 * t_k by H and has its outputs read. A row "time,COLUMN..." is written at
 * T0 and after every step, numbers as "%.17g".
 * A status above fmi2Warning, or a Real read that is not finite: one line on
 * stderr naming the FMU, the call and the time, exit code 1 (rows so far
 * kept). fmi2Warning: a line on stderr, and the run goes on (as FMI 2.0 and
 * the project's master have it). A bad CONFIG: a line naming it, exit 2. */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

#ifdef _WIN32
#define WIN32_LEAN_AND_MEAN
#include <windows.h>
#define PLATFORM "win64"
#define SUFFIX ".dll"
#define SEP "\\"
#else
#include <dlfcn.h>
#define PLATFORM "linux64"
#define SUFFIX ".so"
#define SEP "/"
#endif

#define MAX 1024              /* FMUs, values set, connections, columns: each */
#define SETTLE_ROUNDS 50
enum { T_REAL, T_INTEGER, T_BOOLEAN, T_STRING };
static const char *TYPES[] = {"Real", "Integer", "Boolean", "String"};
static const char *STATUS[] = {"fmi2OK", "fmi2Warning", "fmi2Discard", "fmi2Error",
                               "fmi2Fatal", "fmi2Pending"};

/* the FMI functions the host calls: a field fmi2X per function, looked up by name */
#define FUNCTIONS(X) X(Instantiate) X(FreeInstance) X(SetupExperiment) X(Terminate) \
    X(EnterInitializationMode) X(ExitInitializationMode) X(DoStep) X(GetReal) X(SetReal) \
    X(GetInteger) X(SetInteger) X(GetBoolean) X(SetBoolean) X(SetString)
#define FIELD(name) fmi2##name##TYPE *fmi2##name;
#define LOAD(name) f->fmi2##name = (fmi2##name##TYPE *)symbol(f, "fmi2" #name);

typedef struct {
    char *name, *dir, *id, *guid;
    void *lib;
    fmi2Component c;
    fmi2CallbackFunctions cb;
    int fatal;
    FUNCTIONS(FIELD)
} Fmu;

typedef struct { int fmu, type; fmi2ValueReference vr; } Var;
typedef struct { Var var; char *text; double x; } Start;           /* set */
typedef struct { Var from, to; double factor, offset, sent; int settled; } Link;
typedef struct { Var var; char *name; double value; } Column;      /* record */

static Fmu fmus[MAX];
static Start starts[MAX];
static Link links[MAX];
static Column columns[MAX];
static int n_fmus, n_starts, n_links, n_columns, order[MAX], n_order, jacobi;
static double t0 = 0.0, h = -1.0, stop = -1.0;
static FILE *out;

/* --- ending ------------------------------------------------------------- */

static void finish(int code)
{
    for (int i = 0; i < n_fmus; i++) {
        Fmu *f = &fmus[i];
        if (!f->c || f->fatal) continue;       /* after fmi2Fatal: no call at all */
        if (code == 0) f->fmi2Terminate(f->c);
        f->fmi2FreeInstance(f->c);
    }
    if (out) fclose(out);
    exit(code);
}

static void check(Fmu *f, const char *call, double t, fmi2Status s)
{
    if (s == fmi2OK) return;
    const char *name = (unsigned)s < 6 ? STATUS[s] : "an unknown status";
    fprintf(stderr, "cosim: %s: %s at t = %.17g s returned %s\n", f->name, call, t, name);
    if (s == fmi2Warning) return;
    f->fatal = s == fmi2Fatal;
    finish(1);
}

static void logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status,
                   fmi2String category, fmi2String message, ...)
{
    va_list args;
    va_start(args, message);
    fprintf(stderr, "[%s %s %s] ", instance ? instance : ((Fmu *)env)->name,
            (unsigned)status < 6 ? STATUS[status] : "?", category ? category : "");
    vfprintf(stderr, message, args);
    fprintf(stderr, "\n");
    va_end(args);
}

/* --- the configuration -------------------------------------------------- */

static int line_no;

static void bad(const char *what, const char *word)
{
    if (line_no) fprintf(stderr, "cosim: config line %d: ", line_no);
    else fprintf(stderr, "cosim: config: ");
    fprintf(stderr, "%s%s%s\n", what, word ? ": " : "", word ? word : "");
    exit(2);
}

static char *word(void)
{
    char *w = strtok(NULL, " \t\r\n");
    if (!w) bad("a word is missing", NULL);
    return w;
}

static void *allocated(size_t n)
{
    void *p = malloc(n);
    if (!p) { fprintf(stderr, "cosim: out of memory\n"); exit(2); }
    return p;
}

static char *copy(const char *s) { return strcpy(allocated(strlen(s) + 1), s); }

static double number(const char *w)
{
    char *end;
    double x = strtod(w, &end);
    if (end == w || *end) bad("not a number", w);
    return x;
}

static long long integer(const char *w, long long lo, long long hi)
{
    char *end;
    long long x = strtoll(w, &end, 10);
    if (end == w || *end || x < lo || x > hi) bad("not an integer in range", w);
    return x;
}

static int fmu_named(const char *name)
{
    for (int i = 0; i < n_fmus; i++)
        if (!strcmp(fmus[i].name, name)) return i;
    bad("no fmu of that name", name);
    return -1;
}

static int type_named(const char *name)
{
    for (int i = 0; i < 4; i++)
        if (!strcmp(TYPES[i], name)) return i;
    bad("not a type (Real, Integer, Boolean, String)", name);
    return -1;
}

static Var var(const char *fmu, const char *vr, const char *type)
{
    Var v = {fmu_named(fmu), type_named(type), (fmi2ValueReference)integer(vr, 0, 0xffffffffLL)};
    return v;
}

static void room(int n) { if (n >= MAX) bad("too many statements of this kind", NULL); }

static void statement(char *line)
{
    char *key = strtok(line, " \t\r\n");
    if (!key || key[0] == '#') return;
    if (!strcmp(key, "fmu")) {
        room(n_fmus);
        Fmu *f = &fmus[n_fmus];
        f->name = copy(word());
        for (int i = 0; i < n_fmus; i++)
            if (!strcmp(fmus[i].name, f->name)) bad("a second fmu of that name", f->name);
        f->dir = copy(word()), f->id = copy(word()), f->guid = copy(word());
        n_fmus++;
    } else if (!strcmp(key, "set")) {
        room(n_starts);
        char *fmu = word(), *vr = word();
        Start *s = &starts[n_starts++];
        s->var = var(fmu, vr, word());
        char *rest = s->var.type == T_STRING ? strtok(NULL, "\r\n") : word();
        s->text = copy(rest ? rest + strspn(rest, " \t") : "");
        if (s->var.type == T_REAL) s->x = number(s->text);
        if (s->var.type == T_INTEGER) s->x = (double)integer(s->text, -2147483647LL - 1, 2147483647LL);
        if (s->var.type == T_BOOLEAN) s->x = (double)integer(s->text, 0, 1);
    } else if (!strcmp(key, "connect")) {
        room(n_links);
        char *from = word(), *from_vr = word(), *to = word(), *to_vr = word(), *type = word();
        Link *l = &links[n_links++];
        l->from = var(from, from_vr, type), l->to = var(to, to_vr, type);
        if (l->from.type == T_STRING) bad("String connections are not supported", NULL);
        char *factor = strtok(NULL, " \t\r\n");
        l->factor = factor ? number(factor) : 1.0;
        l->offset = factor ? number(word()) : 0.0;
        if (factor && l->from.type != T_REAL) bad("only a Real connection takes FACTOR OFFSET", NULL);
    } else if (!strcmp(key, "record")) {
        room(n_columns);
        char *fmu = word(), *vr = word();
        Column *c = &columns[n_columns++];
        c->var = var(fmu, vr, word());
        if (c->var.type == T_STRING) bad("a String cannot be recorded", NULL);
        c->name = copy(word());
    } else if (!strcmp(key, "start")) t0 = number(word());
    else if (!strcmp(key, "step")) h = number(word());
    else if (!strcmp(key, "stop")) stop = number(word());
    else if (!strcmp(key, "algorithm")) {
        char *a = word();
        if (strcmp(a, "gauss-seidel") && strcmp(a, "jacobi")) bad("not gauss-seidel or jacobi", a);
        jacobi = !strcmp(a, "jacobi");
    } else if (!strcmp(key, "order")) {
        for (char *w; (w = strtok(NULL, " \t\r\n")); n_order++) {
            room(n_order);
            order[n_order] = fmu_named(w);
        }
    } else bad("unknown statement", key);
    if (strtok(NULL, " \t\r\n")) bad("words left over", NULL);
}

/* the number of steps; the run checked as a whole */
static long long read_config(const char *path)
{
    char line[8192];
    FILE *in = fopen(path, "rb");
    if (!in) { fprintf(stderr, "cosim: cannot read %s\n", path); exit(2); }
    while (fgets(line, sizeof line, in)) {
        line_no++;
        if (!strchr(line, '\n') && !feof(in)) bad("longer than 8191 characters", NULL);
        statement(line);
    }
    fclose(in);
    line_no = 0;
    if (!n_fmus) bad("no fmu", NULL);
    if (!(h > 0 && isfinite(h))) bad("step H must be given, a positive number", NULL);
    if (!(stop > t0 && isfinite(stop) && isfinite(t0))) bad("stop T must be given, after start", NULL);
    if (!((stop - t0) / h < 9007199254740992.0)) bad("more steps than a double counts", NULL);
    long long n = llround((stop - t0) / h);
    if (n < 1 || fabs((double)n * h - (stop - t0)) > 1e-9 * h) bad("step does not divide the run", NULL);
    if (!n_order) for (; n_order < n_fmus; n_order++) order[n_order] = n_order;
    int seen[MAX] = {0};
    for (int i = 0; i < n_order; i++)
        if (seen[order[i]]++) bad("order names an fmu twice", fmus[order[i]].name);
    if (n_order != n_fmus) bad("order must name every fmu", NULL);
    return n;
}

/* --- the FMUs ----------------------------------------------------------- */

static void *symbol(Fmu *f, const char *name)
{
#ifdef _WIN32
    void *p = (void *)GetProcAddress((HMODULE)f->lib, name);
#else
    void *p = dlsym(f->lib, name);
#endif
    if (!p) { fprintf(stderr, "cosim: %s: the library has no %s\n", f->name, name); finish(1); }
    return p;
}

/* file URI of DIR/resources: blanks and other bytes outside [A-Za-z0-9-._~/:] escaped */
static char *resources_uri(const char *dir)
{
    char *uri = allocated(3 * strlen(dir) + 32), *p = uri;
    p += sprintf(p, "file://%s", dir[0] == '/' ? "" : "/");
    for (const unsigned char *s = (const unsigned char *)dir; *s; s++) {
        if (*s == '\\') *p++ = '/';
        else if (strchr("-._~/:", *s) || (*s >= '0' && *s <= '9') || ((*s | 32) >= 'a' && (*s | 32) <= 'z'))
            *p++ = (char)*s;
        else p += sprintf(p, "%%%02X", *s);
    }
    strcpy(p, "/resources");
    return uri;
}

static void load(Fmu *f)
{
    char *path = allocated(strlen(f->dir) + strlen(f->id) + 32);
    sprintf(path, "%s" SEP "binaries" SEP PLATFORM SEP "%s" SUFFIX, f->dir, f->id);
#ifdef _WIN32
    f->lib = (void *)LoadLibraryExA(path, NULL, LOAD_WITH_ALTERED_SEARCH_PATH);
    if (!f->lib) fprintf(stderr, "cosim: %s: cannot load %s (error %lu)\n", f->name, path, GetLastError());
#else
    f->lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!f->lib) fprintf(stderr, "cosim: %s: cannot load %s: %s\n", f->name, path, dlerror());
#endif
    free(path);
    if (!f->lib) finish(1);
    FUNCTIONS(LOAD)
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, f};
    f->cb = cb;
    char *uri = resources_uri(f->dir);
    f->c = f->fmi2Instantiate(f->name, fmi2CoSimulation, f->guid, uri, &f->cb, fmi2False, fmi2True);
    free(uri);
    if (!f->c) { fprintf(stderr, "cosim: %s: fmi2Instantiate failed\n", f->name); finish(1); }
}

static double get(Var v, double t)
{
    Fmu *f = &fmus[v.fmu];
    fmi2Real r = 0.0;
    fmi2Integer i = 0;
    fmi2Boolean b = fmi2False;
    if (v.type == T_REAL) check(f, "fmi2GetReal", t, f->fmi2GetReal(f->c, &v.vr, 1, &r));
    if (v.type == T_INTEGER) check(f, "fmi2GetInteger", t, f->fmi2GetInteger(f->c, &v.vr, 1, &i));
    if (v.type == T_BOOLEAN) check(f, "fmi2GetBoolean", t, f->fmi2GetBoolean(f->c, &v.vr, 1, &b));
    if (v.type == T_REAL && !isfinite(r)) {
        fprintf(stderr, "cosim: %s: fmi2GetReal at t = %.17g s gave %g for value reference %lu\n",
                f->name, t, r, (unsigned long)v.vr);
        finish(1);
    }
    return v.type == T_REAL ? r : v.type == T_INTEGER ? (double)i : (double)(b != fmi2False);
}

static void set(Var v, double x, const char *text, double t)
{
    Fmu *f = &fmus[v.fmu];
    fmi2Integer i = (fmi2Integer)x;
    fmi2Boolean b = x != 0.0;
    if (v.type == T_REAL) check(f, "fmi2SetReal", t, f->fmi2SetReal(f->c, &v.vr, 1, &x));
    if (v.type == T_INTEGER) check(f, "fmi2SetInteger", t, f->fmi2SetInteger(f->c, &v.vr, 1, &i));
    if (v.type == T_BOOLEAN) check(f, "fmi2SetBoolean", t, f->fmi2SetBoolean(f->c, &v.vr, 1, &b));
    if (v.type == T_STRING) check(f, "fmi2SetString", t, f->fmi2SetString(f->c, &v.vr, 1, &text));
}

/* --- the run ------------------------------------------------------------ */

static void start_values(double t)
{
    for (int k = 0; k < n_starts; k++) set(starts[k].var, starts[k].x, starts[k].text, t);
}

static double transformed(const Link *l, double x)
{
    return l->factor == 1.0 && l->offset == 0.0 ? x : l->factor * x + l->offset;
}

/* one round of the initial transfer along every connection: whether an input changed */
static int transfer(double t)
{
    int changed = 0;
    for (int k = 0; k < n_links; k++) {
        Link *l = &links[k];
        double x = transformed(l, get(l->from, t));
        changed |= !l->settled || memcmp(&x, &l->sent, sizeof x);
        l->sent = x, l->settled = 1;
        set(l->to, x, NULL, t);
    }
    return changed;
}

static void read_outputs(int i, double t)
{
    for (int k = 0; k < n_links; k++)
        if (links[k].from.fmu == i) links[k].sent = transformed(&links[k], get(links[k].from, t));
    for (int k = 0; k < n_columns; k++)
        if (columns[k].var.fmu == i) columns[k].value = get(columns[k].var, t);
}

static void feed(int i, double t)
{
    for (int k = 0; k < n_links; k++)
        if (links[k].to.fmu == i) set(links[k].to, links[k].sent, NULL, t);
}

static void step(int i, double t)
{
    check(&fmus[i], "fmi2DoStep", t, fmus[i].fmi2DoStep(fmus[i].c, t, h, fmi2True));
}

static void row(double t)
{
    fprintf(out, "%.17g", t);
    for (int k = 0; k < n_columns; k++) fprintf(out, ",%.17g", columns[k].value);
    fprintf(out, "\n");
}

int main(int argc, char **argv)
{
    if (argc != 3) { fprintf(stderr, "usage: cosim CONFIG RESULTS.csv\n"); return 2; }
    long long n = read_config(argv[1]);
    if (!(out = fopen(argv[2], "wb"))) { fprintf(stderr, "cosim: cannot write %s\n", argv[2]); return 2; }
    fprintf(out, "time");
    for (int k = 0; k < n_columns; k++) fprintf(out, ",%s", columns[k].name);
    fprintf(out, "\n");
    for (int i = 0; i < n_fmus; i++) {
        Fmu *f = &fmus[i];
        load(f);
        check(f, "fmi2SetupExperiment", t0, f->fmi2SetupExperiment(f->c, fmi2False, 0.0, t0, fmi2True, stop));
        check(f, "fmi2EnterInitializationMode", t0, f->fmi2EnterInitializationMode(f->c));
    }
    start_values(t0);
    int rounds = 0;
    while (transfer(t0))
        if (++rounds == SETTLE_ROUNDS) {
            fprintf(stderr, "cosim: the initial values did not settle in %d rounds\n", rounds);
            finish(1);
        }
    for (int i = 0; i < n_fmus; i++)
        check(&fmus[i], "fmi2ExitInitializationMode", t0, fmus[i].fmi2ExitInitializationMode(fmus[i].c));
    for (int i = 0; i < n_fmus; i++) read_outputs(i, t0);
    row(t0);
    for (long long k = 0; k < n; k++) {
        double t = t0 + (double)k * h, t1 = t0 + (double)(k + 1) * h;
        for (int j = 0; j < n_order; j++) {
            feed(order[j], t);
            if (!jacobi) step(order[j], t), read_outputs(order[j], t1);
        }
        for (int j = 0; jacobi && j < n_order; j++) step(order[j], t);
        for (int j = 0; jacobi && j < n_order; j++) read_outputs(order[j], t1);
        row(t1);
    }
    finish(0);
    return 0;
}
