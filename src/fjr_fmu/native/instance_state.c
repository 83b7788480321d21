/* A standalone FMU instance's saved state (instance.h): a copy of its
 * values and core (fmi2GetFMUstate, fmi2SetFMUstate), and the bytes of one
 * (fmi2SerializeFMUstate). Bytes from a host are never trusted: the model
 * is built again from the values they carry (its parameters checked as at
 * initialisation), only what a step changes is taken from them, and every
 * count, index and flag among that is checked against its bounds before
 * the state is accepted, so a hostile state is refused, never run.
 *
 * The bytes, little-endian (x86-64 Linux and Windows alike):
 *     magic "FJRCSTAT", u32 version, u32 length + the FMU's identifier,
 *     u32 n_vars, f64 per value, per variable u32 length + its string
 *     (0xFFFFFFFF: none), u32 sizeof core + the core, u64 FNV-1a of
 *     everything before (a check against damage, not an authentication).
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "instance.h"
#include "noise.h"

#define MAGIC "FJRCSTAT"
#define VERSION 1u
#define NONE 0xFFFFFFFFu


static char **copy_strings(const fjr_description_t *d, char *const *from)
{
    char **to = calloc(d->n_vars, sizeof *to);
    int vr;
    for (vr = 0; to && vr < d->n_vars; vr++)
        if (from[vr]) to[vr] = strdup(from[vr]);
    return to;
}

static void free_strings(const fjr_description_t *d, char **strings)
{
    int vr;
    for (vr = 0; strings && vr < d->n_vars; vr++) free(strings[vr]);
    free(strings);
}

fjr_saved_t *fjr_state_save(fjr_instance_t *s, fjr_saved_t *into)
{
    fjr_saved_t *saved = into ? into : calloc(1, sizeof *saved);
    if (!saved) return NULL;
    if (!into) {
        saved->d = s->d;
        saved->values = malloc(sizeof(double) * s->d->n_vars);
        if (!saved->values) { free(saved); return NULL; }
    }
    free_strings(s->d, saved->strings);
    memcpy(saved->values, s->values, sizeof(double) * s->d->n_vars);
    saved->strings = copy_strings(s->d, s->strings);
    saved->core = s->core;
    return saved;
}

int fjr_state_restore(fjr_instance_t *s, const fjr_saved_t *saved)
{
    char **strings;
    if (saved->d != s->d) return fjr_fail(s, "restoring an FMU state", "not a state of this FMU");
    strings = copy_strings(s->d, saved->strings);
    if (!strings) return fjr_fail(s, "restoring an FMU state", "out of memory");
    free_strings(s->d, s->strings);
    s->strings = strings;
    memcpy(s->values, saved->values, sizeof(double) * s->d->n_vars);
    s->core = saved->core;
    s->start_valid = 0;             /* Python: the model is not the one the start outputs had */
    s->values[s->d->status_vr] = 0;
    return 0;
}

void fjr_state_free(fjr_saved_t *saved)
{
    if (!saved) return;
    free_strings(saved->d, saved->strings);
    free(saved->values);
    free(saved);
}

/* --- bytes ------------------------------------------------------------------------ */

static unsigned long long fnv1a(const unsigned char *p, size_t n)
{
    unsigned long long h = 1469598103934665603ULL;
    size_t i;
    for (i = 0; i < n; i++) h = (h ^ p[i]) * 1099511628211ULL;
    return h;
}

typedef struct { unsigned char *p; size_t at, size; } writer_t;

static void put(writer_t *w, const void *data, size_t n)
{
    if (w->p && w->at + n <= w->size) memcpy(w->p + w->at, data, n);
    w->at += n;
}

static void put_u32(writer_t *w, unsigned v) { put(w, &v, 4); }

static void put_text(writer_t *w, const char *t)
{
    if (!t) { put_u32(w, NONE); return; }
    put_u32(w, (unsigned)strlen(t));
    put(w, t, strlen(t));
}

static size_t write_state(const fjr_saved_t *saved, unsigned char *out, size_t size)
{
    writer_t w = {out, 0, size};
    unsigned long long sum;
    int vr;
    put(&w, MAGIC, 8);
    put_u32(&w, VERSION);
    put_text(&w, saved->d->identifier);
    put_u32(&w, (unsigned)saved->d->n_vars);
    put(&w, saved->values, sizeof(double) * saved->d->n_vars);
    for (vr = 0; vr < saved->d->n_vars; vr++) put_text(&w, saved->strings[vr]);
    put_u32(&w, (unsigned)sizeof saved->core);
    put(&w, &saved->core, sizeof saved->core);
    sum = out && w.at <= size ? fnv1a(out, w.at) : 0;
    put(&w, &sum, 8);
    return w.at;
}

size_t fjr_state_size(const fjr_saved_t *saved) { return write_state(saved, NULL, 0); }

void fjr_state_bytes(const fjr_saved_t *saved, unsigned char *out, size_t size)
{
    write_state(saved, out, size);
}

typedef struct { const unsigned char *p; size_t at, size; const char *error; } reader_t;

static const void *take(reader_t *r, size_t n, const char *what)
{
    const void *at = r->p + r->at;
    if (r->error) return NULL;
    if (n > r->size - r->at) { r->error = what; return NULL; }
    r->at += n;
    return at;
}

static unsigned take_u32(reader_t *r, const char *what)
{
    unsigned v = 0;
    const void *p = take(r, 4, what);
    if (p) memcpy(&v, p, 4);
    return v;
}

/* A string of the state, NUL-terminated (malloc'd), or NULL for none. */
static char *take_text(reader_t *r, const char *what, int *none)
{
    unsigned n = take_u32(r, what);
    const char *p;
    char *t;
    *none = n == NONE;
    if (*none || r->error) return NULL;
    p = take(r, n, what);
    if (!p || memchr(p, 0, n)) { r->error = r->error ? r->error : what; return NULL; }
    t = malloc((size_t)n + 1);
    if (!t) { r->error = "out of memory"; return NULL; }
    memcpy(t, p, n);
    t[n] = '\0';
    return t;
}

static int whole(double x, double lo, double hi) { return x == floor(x) && x >= lo && x <= hi; }

/* What a step changes, taken from the bytes' core into the fresh build's,
   each bound checked; the name of the first bad field, or NULL. */
static const char *take_state(fjr_core_t *into, const fjr_core_t *from)
{
    int i;
    if (from->kind != into->kind) return "kind";
    if (!isfinite(from->t0)) return "t0";
    if (!(from->h == 0.0 || (isfinite(from->h) && from->h > 0.0))) return "h";
    if (from->k < 0 || from->k > (1LL << 53)) return "k";
    if (from->held < 0 || from->held > from->k) return "held";
    into->t0 = from->t0, into->h = from->h, into->k = from->k, into->held = from->held;
    switch (into->kind) {
    case FJR_PLANT: {
        fjr_plant_model_t *m = &into->m.plant;
        const fjr_plant_model_t *f = &from->m.plant;
        if (!whole(f->cursor[0], 0, FJR_NOISE_BLOCK) || f->cursor[1] != FJR_NOISE_BLOCK)
            return "model.sensors.draws.cursor";
        if (f->contact[0] != 0.0 && f->contact[0] != 1.0) return "model.contact";
        if (fjr_rng_check(f->rng)) return "model.sensors.rng";
        memcpy(m->Y, f->Y, sizeof m->Y);
        memcpy(m->rows, f->rows, sizeof m->rows);
        memcpy(m->cursor, f->cursor, sizeof m->cursor);
        memcpy(m->rng, f->rng, sizeof m->rng);
        m->contact[0] = f->contact[0];
        break;
    }
    case FJR_LQE: {
        fjr_lqe_model_t *m = &into->m.lqe;
        const fjr_lqe_model_t *f = &from->m.lqe;
        if (f->started != 0.0 && f->started != 1.0) return "model.started";
        m->started = f->started;
        memcpy(m->arm.y, f->arm.y, sizeof m->arm.y), memcpy(m->arm.u, f->arm.u, sizeof m->arm.u);
        memcpy(m->arm.x, f->arm.x, sizeof m->arm.x), memcpy(m->arm.P, f->arm.P, sizeof m->arm.P);
        memcpy(m->arm.L, f->arm.L, sizeof m->arm.L);
        memcpy(m->force.y, f->force.y, sizeof m->force.y);
        memcpy(m->force.u, f->force.u, sizeof m->force.u);
        memcpy(m->force.x, f->force.x, sizeof m->force.x);
        memcpy(m->force.P, f->force.P, sizeof m->force.P);
        memcpy(m->force.L, f->force.L, sizeof m->force.L);
        break;
    }
    case FJR_TRANSFORM:
        break;                      /* nothing outlives a sample */
    case FJR_CONTROLLER: {
        fjr_controller_model_t *m = &into->m.controller;
        const fjr_controller_model_t *f = &from->m.controller;
        if (f->state.started != 0.0 && f->state.started != 1.0) return "model.state.started";
        m->state = f->state;
        for (i = 0; i < 8; i++) m->x[i] = f->x[i];
        m->out = f->out;
        break;
    }
    }
    return NULL;
}

fjr_saved_t *fjr_state_from_bytes(fjr_instance_t *s, const unsigned char *in, size_t size)
{
    static const char *what = "reading a serialised FMU state";
    reader_t r = {in, 0, size, NULL};
    fjr_instance_t *tmp;
    fjr_core_t core;
    fjr_saved_t *saved = NULL;
    const char *bad = NULL;
    unsigned long long sum = 0;
    int vr, none;
    char *identifier;
    const void *p;
    if (size < 16 || memcmp(in, MAGIC, 8)) {
        fjr_fail(s, what, "not a serialised state of an fjr-cosim standalone FMU");
        return NULL;
    }
    if (fnv1a(in, size - 8) != (memcpy(&sum, in + size - 8, 8), sum)) {
        fjr_fail(s, what, "the checksum does not match: the bytes are damaged");
        return NULL;
    }
    r.size = size - 8;
    take(&r, 8, "magic");
    if (take_u32(&r, "version") != VERSION && !r.error) {
        fjr_fail(s, what, "state format version is not %u", VERSION);
        return NULL;
    }
    identifier = take_text(&r, "identifier", &none);
    if (!r.error && (!identifier || strcmp(identifier, s->d->identifier))) {
        fjr_fail(s, what, "a state of %s, not of %s", identifier ? identifier : "nothing",
                 s->d->identifier);
        free(identifier);
        return NULL;
    }
    free(identifier);
    if (take_u32(&r, "n_vars") != (unsigned)s->d->n_vars && !r.error) r.error = "n_vars";
    tmp = fjr_instance_new(s->d, s->io, s->name, s->log, s->host);
    if (!tmp) { fjr_fail(s, what, "out of memory"); return NULL; }
    p = take(&r, sizeof(double) * s->d->n_vars, "values");
    if (p) memcpy(tmp->values, p, sizeof(double) * s->d->n_vars);
    for (vr = 0; !r.error && vr < s->d->n_vars; vr++) {
        char *t = take_text(&r, "strings", &none);
        free(tmp->strings[vr]);
        tmp->strings[vr] = t;
        if (!r.error && (s->d->vars[vr].type == FJR_T_STRING) == none) r.error = "strings";
    }
    if (take_u32(&r, "core size") != (unsigned)sizeof core && !r.error) r.error = "core size";
    p = take(&r, sizeof core, "core");
    if (p) memcpy(&core, p, sizeof core);
    if (!r.error && r.at != r.size) r.error = "trailing bytes";
    if (!r.error && (core.kind < -1 || core.kind > FJR_CONTROLLER)) r.error = "kind";
    if (r.error) {
        fjr_fail(s, what, "the field %s is missing or malformed", r.error);
    } else if (core.kind >= 0 && fjr_build(tmp, what)) {
        snprintf(s->message, sizeof s->message, "%s", tmp->message);
        s->values[s->d->status_vr] = 3;
    } else if (core.kind >= 0 && (bad = take_state(&tmp->core, &core)) != NULL) {
        fjr_fail(s, what, "field %s holds a value out of its bounds", bad);
    } else {
        if (core.kind < 0) tmp->core.kind = -1;
        tmp->values[s->d->status_vr] = 0;
        saved = fjr_state_save(tmp, NULL);
    }
    fjr_instance_free(tmp);
    return saved;
}
