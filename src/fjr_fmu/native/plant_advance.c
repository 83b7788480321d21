/* The plant's whole communication step in C (plant.advance: fjr_plant_advance):
 * RK4 sub-steps in a fixed contact mode (plant.c's fjr_plant_rk4), each
 * contact event located by brentq on the step's guard and handled (the mode
 * switched, a plastic impact), the divergence check, and the PlantError's
 * text as the Python words it. The same operations in the same order as
 * plant.py (see plant.c's header); plant.h is what the two files share.
 */
#if defined(__MINGW32__) && !defined(__USE_MINGW_ANSI_STDIO)
#define __USE_MINGW_ANSI_STDIO 1    /* C99's printf ("1e-05", not msvcrt's "1e-005") */
#endif
#include <float.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "kernels.h"
#include "plant.h"

/* --- a whole communication step with its contact events (plant.advance) ------ */

#define MAX_EVENTS_PER_STEP 20     /* plant.MAX_EVENTS_PER_STEP: per sub-step */
#define BRENT_MAXITER 100          /* plant.brentq's maxiter */

static const char *const SPEEDS[4] = {"qd[1]", "qd[2]", "qmd[1]", "qmd[2]"};   /* plant.SPEEDS */

/* Where a step's failure is told: msg (may be NULL) of msg_size bytes. */
typedef struct { char *msg; int size; } why_t;

/* Writes the PlantError's text and returns 1 (a failed step). */
static int fail(const why_t *why, const char *format, ...)
{
    va_list args;
    if (why->msg == NULL || why->size <= 0) return 1;
    va_start(args, format);
    vsnprintf(why->msg, (size_t)why->size, format, args);
    va_end(args);
    return 1;
}

/* x as Python's repr(x) writes it: the shortest digits that read back as
 * x, in fixed notation for decimal exponents -4 .. 15 ("0.0001", "123.0"),
 * else as "1e-05", "1.5e+16". */
static void python_repr(double x, char out[32])
{
    char e[32], digits[20];
    int p, n = 0, point, i;
    if (isnan(x)) { strcpy(out, "nan"); return; }
    if (isinf(x)) { strcpy(out, x > 0 ? "inf" : "-inf"); return; }
    for (p = 1; p < 17; p++) {                  /* 17 digits always read back */
        snprintf(e, sizeof e, "%.*e", p - 1, x);
        if (strtod(e, NULL) == x) break;
    }
    snprintf(e, sizeof e, "%.*e", p - 1, x);    /* [-]d.ddde[+-]xx */
    for (i = 0; e[i] != 'e'; i++)
        if (e[i] >= '0' && e[i] <= '9') digits[n++] = e[i];
    point = atoi(e + i + 1) + 1;                /* where the decimal point goes in digits */
    while (n > 1 && digits[n - 1] == '0') n--;
    digits[n] = '\0';
    if (signbit(x)) *out++ = '-';
    if (point <= -4 || point > 16) {            /* d[.ddd]e[+-]xx */
        *out++ = digits[0];
        if (n > 1) out += sprintf(out, ".%s", digits + 1);
        sprintf(out, "e%c%02d", point > 0 ? '+' : '-', abs(point - 1));
        return;
    }
    if (point <= 0) {                           /* 0.000ddd */
        out += sprintf(out, "0.");
        for (i = point; i < 0; i++) *out++ = '0';
        strcpy(out, digits);
        return;
    }
    for (i = 0; i < point || i < n; i++) {      /* ddd[000].0 or dd.ddd */
        if (i == point) *out++ = '.';
        *out++ = i < n ? digits[i] : '0';
    }
    strcpy(out, point >= n ? ".0" : "");
}

/* One RK4 step of length s from a fixed start: the function plant.brentq
 * finds the root of (plant._event_time's g). */
typedef struct { const fjr_plant_t *p; const double *Y, *tau; int contact; } step_t;

static double g(const step_t *st, double s)
{
    double out[8];
    return fjr_plant_rk4(st->p, st->Y, st->tau, st->contact, s, out);
}

/* Python's min(a, b): a unless b is smaller */
static double min_first(double a, double b) { return b < a ? b : a; }

/* plant.brentq (scipy's brentq.c) step for step: a root of g in [a, b]
 * into *root; 1 with the message if there is none to find. */
static int brentq(const step_t *st, double a, double b, double xtol, double rtol, double *root,
                  const why_t *why)
{
    double xpre = a, xcur = b, fpre = g(st, xpre), fcur = g(st, xcur);
    double xblk = 0.0, fblk = 0.0, spre = 0.0, scur = 0.0;
    int i;
    if (fpre == 0.0) { *root = xpre; return 0; }
    if (fcur == 0.0) { *root = xcur; return 0; }
    if ((fpre < 0.0) == (fcur < 0.0))
        return fail(why, "event location: the guard has the same sign at both ends of the step");
    for (i = 0; i < BRENT_MAXITER; i++) {
        if (fpre != 0.0 && fcur != 0.0 && (fpre < 0.0) != (fcur < 0.0)) {
            xblk = xpre;
            fblk = fpre;
            spre = scur = xcur - xpre;
        }
        if (fabs(fblk) < fabs(fcur)) {
            xpre = xcur; xcur = xblk; xblk = xpre;
            fpre = fcur; fcur = fblk; fblk = fpre;
        }
        double delta = (xtol + rtol * fabs(xcur)) / 2, sbis = (xblk - xcur) / 2;
        if (fcur == 0.0 || fabs(sbis) < delta) { *root = xcur; return 0; }
        if (fabs(spre) > delta && fabs(fcur) < fabs(fpre)) {
            double stry;
            if (xpre == xblk) {                                  /* interpolate */
                stry = -fcur * (xcur - xpre) / (fcur - fpre);
            } else {                                             /* extrapolate */
                double dpre = (fpre - fcur) / (xpre - xcur), dblk = (fblk - fcur) / (xblk - xcur);
                stry = -fcur * (fblk * dblk - fpre * dpre) / (dblk * dpre * (fblk - fpre));
            }
            if (2 * fabs(stry) < min_first(fabs(spre), 3 * fabs(sbis) - delta)) {
                spre = scur;                                     /* good short step */
                scur = stry;
            } else {
                spre = scur = sbis;                              /* bisect */
            }
        } else {
            spre = scur = sbis;                                  /* bisect */
        }
        xpre = xcur;
        fpre = fcur;
        xcur += fabs(scur) > delta ? scur : (sbis > 0 ? delta : -delta);
        fcur = g(st, xcur);
    }
    return fail(why, "event location did not converge in %d iterations", BRENT_MAXITER);
}

/* plant._event_time: the first s in (0, left] where the guard of the RK
 * step of length s is 0 (0 if the guard is already >= 0 at the start). */
static int event_time(const step_t *st, double left, double *s, const why_t *why)
{
    if (guard(st->p, st->Y, st->contact) >= 0.0) {
        *s = 0.0;
        return 0;
    }
    return brentq(st, 0.0, left, 1e-14, 4 * DBL_EPSILON, s, why);
}

/* Plant.plastic_impact: q'+ = q'- - D^-1 J^T n (n J D^-1 J^T n)^-1 n J q'-. */
static void plastic_impact(const fjr_plant_t *p, double Y[8])
{
    terms_t t;
    double Jn_qd, Jn_DJn;
    terms(p, Y, &t);
    Jn_qd = t.Jn[0] * Y[4] + t.Jn[1] * Y[5];
    Jn_DJn = t.Jn[0] * t.DJn[0] + t.Jn[1] * t.DJn[1];
    Y[4] = Y[4] - t.DJn[0] * Jn_qd / Jn_DJn;
    Y[5] = Y[5] - t.DJn[1] * Jn_qd / Jn_DJn;
}

/* Plant.switch: the state just after a contact event in mode *contact. */
static void switch_mode(const fjr_plant_t *p, double Y[8], int *contact)
{
    if (p->wall.model == FJR_COMPLIANT || *contact) {
        *contact = !*contact;
        return;
    }
    plastic_impact(p, Y);
    *contact = fjr_plant_force(p, Y, 1) >= 0.0;
}

/* The events of a step: the first `size` stored in `at`, all counted. */
typedef struct { fjr_event_t *at; int size, n; } events_t;

/* plant.substep: integrate Y, *contact over [t0, t0 + h], locating and
 * handling contact events. */
static int substep(const fjr_plant_t *p, double Y[8], int *contact, const double tau[2], double h,
                   double t0, events_t *ev, const why_t *why)
{
    double t = t0, end = t0 + h, Y1[8];
    int n = 0;
    while (t < end) {
        double left = end - t, s = 0.0;
        double g1 = fjr_plant_rk4(p, Y, tau, *contact, left, Y1);
        step_t st = {p, Y, tau, *contact};
        if (g1 <= 0.0) {
            memcpy(Y, Y1, sizeof Y1);
            return 0;
        }
        if (!isfinite(g1)) return fail(why, "plant state is no longer finite near t = %.9g s", t);
        if (n == MAX_EVENTS_PER_STEP)
            return fail(why, "contact chatters: %d events within %g s near t = %.9g s", n, h, t);
        if (event_time(&st, left, &s, why)) return 1;
        fjr_plant_rk4(p, Y, tau, *contact, s, Y1);
        switch_mode(p, Y1, contact);
        memcpy(Y, Y1, sizeof Y1);
        t += s;
        if (ev->n < ev->size) {
            ev->at[ev->n].t = t;
            ev->at[ev->n].contact = (double)*contact;
        }
        ev->n++;
        n++;
    }
    return 0;
}

/* plant._check_diverged */
static int check_diverged(const fjr_plant_t *p, const double Y[8], const why_t *why)
{
    double omega_max = p->integration.omega_max;
    int i;
    for (i = 0; i < 8; i++)
        if (!isfinite(Y[i])) return fail(why, "plant state is no longer finite");
    for (i = 4; i < 8; i++)
        if (fabs(Y[i]) > omega_max)
            return fail(why, "the loop diverged: %s = %.4g rad/s exceeds Integration.omega_max = "
                        "%g rad/s", SPEEDS[i - 4], Y[i], omega_max);
    return 0;
}

/* plant.advance: the plant over one communication step of length h with
 * the torque tau held, in substeps sub-steps (boundaries i h / n from the
 * integer counter). Y, *contact (0 or 1) are the state, updated; events
 * (NULL, or room for max_events) gets the contact events inside the step
 * (times relative to its start), *n_events (NULL or) how many there were,
 * more than max_events too. 0, or 1 with msg (NULL or msg_size bytes) set
 * to the PlantError's text; Y, *contact, *n_events then stay as they were. */
int fjr_plant_advance(const fjr_plant_t *p, double Y[8], double *contact, const double tau[2],
                      double h, fjr_event_t *events, int max_events, int *n_events, char *msg,
                      int msg_size)
{
    double Yw[8];
    int c = *contact != 0.0, n = (int)p->integration.substeps, i;
    events_t ev = {events, events ? max_events : 0, 0};
    why_t why = {msg, msg_size};
    if (!isfinite(tau[0]) || !isfinite(tau[1])) {
        char a[32], b[32];
        python_repr(tau[0], a);
        python_repr(tau[1], b);
        return fail(&why, "torque must be two finite numbers, got [%s, %s]", a, b);
    }
    memcpy(Yw, Y, sizeof Yw);
    for (i = 0; i < n; i++) {
        /* sub-step boundaries from an integer counter, never by addition */
        double t_i = (double)i * h / (double)n, t_next = (double)(i + 1) * h / (double)n;
        if (substep(p, Yw, &c, tau, t_next - t_i, t_i, &ev, &why)) return 1;
    }
    if (check_diverged(p, Yw, &why)) return 1;
    memcpy(Y, Yw, sizeof Yw);
    *contact = (double)c;
    if (n_events) *n_events = ev.n;
    return 0;
}
