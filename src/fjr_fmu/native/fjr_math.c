/* sin, cos, acos and atan2 of our own (fjr_math.h says why), from the
 * classic algorithms (Cody & Waite, "Software Manual for the Elementary
 * Functions", 1980; the structure of Sun's fdlibm): the argument reduced to
 * a small interval by exact identities, a polynomial in z = x^2 there, and
 * the reduction's rounding errors carried as a second double (a tail) and
 * added in last. The constants and polynomials are in fjr_math_constants.h,
 * computed by tools/fjr_math_constants.py with mpmath (see there for the
 * fits and their error bounds).
 *
 * Tools: Fast2Sum (s + e = a + b exactly when |a| >= |b|), Dekker's exact
 * product by Veltkamp's split (p + e = a b exactly, barring over- and
 * underflow), and sqrt, which IEEE 754 rounds correctly everywhere. No
 * other C library function but fabs, and sin/cos for hostile arguments.
 */
#include <math.h>
#include <stdint.h>
#include <string.h>

#include "fjr_math.h"
#include "fjr_math_constants.h"

#define PIO4 0x1.921fb54442d18p-1       /* pi/4 rounded: no reduction up to here */
#define REDUCE_MAX 0x1.921fb54442d18p+19 /* 2^19 pi/2: |n| <= 2^19, so n Pk is exact */
/* (v + TOINT) - TOINT: v to the nearest integer for |v| < 2^51, in double
 * arithmetic (SSE2 on both x86_64 targets; never built with -ffast-math) */
#define TOINT 0x1.8p52

static double horner(const double *c, int n, double z)
{
    double p = c[n - 1];
    int i;
    for (i = n - 2; i >= 0; i--) p = p * z + c[i];
    return p;
}

static uint64_t bits_of(double x)
{
    uint64_t b;
    memcpy(&b, &x, sizeof b);
    return b;
}

static int exponent_of(double x) { return (int)((bits_of(x) >> 52) & 0x7ff); }

/* x with the low 32 bits of its significand cleared: 21 significant bits,
 * so that its square is exact */
static double high_part(double x)
{
    uint64_t b = bits_of(x) & 0xffffffff00000000u;
    memcpy(&x, &b, sizeof x);
    return x;
}

/* Veltkamp: a = hi + lo, each with at most 26 significant bits */
static void split(double a, double *hi, double *lo)
{
    double c = 0x1.0000002p27 * a;      /* 2^27 + 1 */
    *hi = c - (c - a);
    *lo = a - *hi;
}

/* Dekker: a b = *p + *e exactly */
static void two_prod(double a, double b, double *p, double *e)
{
    double ah, al, bh, bl;
    split(a, &ah, &al);
    split(b, &bh, &bl);
    *p = a * b;
    *e = ((ah * bh - *p) + ah * bl + al * bh) + al * bl;
}

/* --- sin and cos ----------------------------------------------------------- */

/* Cody-Waite: x = n pi/2 + (*r + *rr), |*r| <= pi/4 (to 1e-10), *rr the tail
 * (|*rr| <= ulp(*r) / 2), for pi/4 < |x| < REDUCE_MAX. x - n P1 is exact;
 * when it cancels (r's exponent far below x's) the next 33 bits of pi/2
 * come in, and once more: P1 + P2 + P3 + P3T carries pi/2 to 151 bits,
 * enough for any double below REDUCE_MAX (the thresholds 16 and 49 are
 * fdlibm's). Returns n. */
static int reduce_pio2(double x, double *r, double *rr)
{
    double fn = (x * FJR_INV_PIO2 + TOINT) - TOINT;
    double t = x - fn * FJR_P1, w = fn * FJR_P1T, y = t - w, u;
    int ex = exponent_of(x);
    if (ex - exponent_of(y) > 16) {
        u = t;
        w = fn * FJR_P2;
        t = u - w;
        w = fn * FJR_P2T - ((u - t) - w);   /* what u - w lost, with the next part's tail */
        y = t - w;
        if (ex - exponent_of(y) > 49) {
            u = t;
            w = fn * FJR_P3;
            t = u - w;
            w = fn * FJR_P3T - ((u - t) - w);
            y = t - w;
        }
    }
    *r = y;
    *rr = (t - y) - w;
    return (int)fn;
}

/* sin(x + xx) = sin x + xx cos x = x + x^3 S(z) + xx (1 - z/2), |x| <= pi/4 */
static double sin_kernel(double x, double xx)
{
    double z = x * x, v = z * x;
    double p = z * (v * horner(FJR_S + 1, 6, z) - 0.5 * xx) + xx;   /* x^5 onwards, the tail */
    return x + (p + v * FJR_S[0]);
}

/* cos(x + xx) = cos x - xx sin x = 1 - z/2 + z^2 C(z) - x xx, |x| <= pi/4;
 * z = x^2 taken exactly (z + zl), w = 1 - z/2 with its rounding error put back */
static double cos_kernel(double x, double xx)
{
    double z, zl, hz, w;
    two_prod(x, x, &z, &zl);
    hz = 0.5 * z;
    w = 1.0 - hz;
    return w + ((((1.0 - w) - hz) - 0.5 * zl) + (z * z * horner(FJR_C, 7, z) - x * xx));
}

void fjr_sincos(double x, double *s, double *c)
{
    double ax = fabs(x), r, rr, sr, cr;
    int n;
    if (!(ax < REDUCE_MAX)) {
        if (ax - ax != 0.0) {             /* NaN or inf: NaN, as libm */
            *s = *c = x - x;
            return;
        }
        /* Beyond 8.2e5 rad three parts of pi/2 are not enough (Payne-Hanek
         * would be): the C library's then, whose last bit may differ between
         * platforms. Only hostile inputs get here: the kernels' angles are
         * joint angles (and their sums), a few rad. */
        *s = sin(x);
        *c = cos(x);
        return;
    }
    if (ax < 0x1p-27) {                   /* sin x = x, cos x = 1 to the rounding; keeps -0 */
        *s = x;
        *c = 1.0;
        return;
    }
    if (ax <= PIO4) {
        n = 0;
        r = x;
        rr = 0.0;
    } else {
        n = reduce_pio2(x, &r, &rr);
    }
    sr = sin_kernel(r, rr);
    cr = cos_kernel(r, rr);
    switch (n & 3) {                      /* x = n pi/2 + r */
    case 0: *s = sr; *c = cr; break;
    case 1: *s = cr; *c = -sr; break;
    case 2: *s = -sr; *c = -cr; break;
    default: *s = -cr; *c = sr; break;
    }
}

double fjr_sin(double x)
{
    double s, c;
    fjr_sincos(x, &s, &c);
    return s;
}

double fjr_cos(double x)
{
    double s, c;
    fjr_sincos(x, &s, &c);
    return c;
}

/* --- acos -------------------------------------------------------------------- */

/* asin x = x + x^3 R(x^2), |x| <= 1/2, and the half-angle identities:
 * |x| <= 1/2:  acos x = pi/2 - asin x;
 * x > 1/2:     acos x = 2 asin s,        s = sqrt(z), z = (1 - x)/2 (exact);
 * x < -1/2:    acos x = pi - 2 asin s,   z = (1 + x)/2.
 * Near |x| = 1, s = f + c with f = s to 21 bits (f^2 exact) and
 * c = (z - f^2)/(s + f) its correction: what sqrt's rounding lost. */
double fjr_acos(double x)
{
    double ax = fabs(x), z, s, f, c, w;
    if (!(ax <= 1.0)) return (x - x) / (x - x);     /* NaN, |x| > 1: NaN */
    if (ax <= 0.5) {                                /* Fast2Sum of PIO2_HI - x */
        z = x * x;
        s = FJR_PIO2_HI - x;
        return s + (((FJR_PIO2_HI - s) - x) + (FJR_PIO2_LO - x * (z * horner(FJR_R, 15, z))));
    }
    if (x == 1.0) return 0.0;
    if (x == -1.0) return FJR_PI_HI;
    z = 0.5 * (1.0 - ax);
    s = sqrt(z);
    w = s * (z * horner(FJR_R, 15, z));            /* asin s - s */
    f = high_part(s);
    c = (z - f * f) / (s + f);
    if (x > 0.0) return 2.0 * (f + (c + w));
    return (FJR_PI_HI - 2.0 * f) + (FJR_PI_LO - 2.0 * (c + w));    /* pi - 2 f: exact */
}

/* --- atan2 ------------------------------------------------------------------- */

/* atan(a + e) = *hi + *lo, for 2^-60 <= a <= 2^60 and a tail |e| <= ulp(a).
 * fdlibm's reduction: a = c + (a - c) with c = 0, 1/2, 1, 3/2 or infinity and
 *   atan a = atan c + atan t,  t = (a - c) / (1 + c a)  (t = -1/a for c = inf),
 * |t| <= 7/16, where atan t = t + t^3 A(t^2). a - c is exact (Sterbenz); the
 * division's rounding, 1 + c a's, and e's effect, (1 + c^2)/(1 + c a)^2 e,
 * go into the tail te of t, and atan(t + te) = atan t + te / (1 + t^2). */
static void atan_pos(double a, double e, double *hi, double *lo)
{
    double c_hi = 0.0, c_lo = 0.0, t = a, te = e, z, s, small, ph, pl;
    if (a >= 0x1.38p1) {                            /* 39/16 */
        double u = 1.0 / a;                         /* 1/(a + e) = u + (1 - u a - u e)/a */
        two_prod(u, a, &ph, &pl);
        c_hi = FJR_PIO2_HI, c_lo = FJR_PIO2_LO;
        t = -u;
        te = -((((1.0 - ph) - pl) - u * e) / a);
    } else if (a >= 0x1.cp-2) {                     /* 7/16 */
        double k, ca, cal = 0.0, den, denl, num, bv;
        if (a < 0x1.6p-1) k = 0.5, c_hi = FJR_ATAN_HALF_HI, c_lo = FJR_ATAN_HALF_LO;   /* 11/16 */
        else if (a < 0x1.3p0) k = 1.0, c_hi = FJR_ATAN_ONE_HI, c_lo = FJR_ATAN_ONE_LO; /* 19/16 */
        else k = 1.5, c_hi = FJR_ATAN_THREE_HALVES_HI, c_lo = FJR_ATAN_THREE_HALVES_LO;
        two_prod(k, a, &ca, &cal);
        den = 1.0 + ca;                             /* Knuth's TwoSum: den + denl = 1 + ca */
        bv = den - 1.0;
        denl = ((1.0 - (den - bv)) + (ca - bv)) + cal;
        num = a - k;
        t = num / den;
        two_prod(t, den, &ph, &pl);
        te = (((num - ph) - pl) - t * denl + e * (1.0 - t * k)) / den;
    }
    z = t * t;
    small = c_lo + (te / (1.0 + z) + t * (z * horner(FJR_A, 13, z)));
    s = c_hi + t;                                   /* Fast2Sum: |c_hi| >= |t| or c_hi = 0 */
    small += (c_hi - s) + t;
    *hi = s + small;
    *lo = small - (*hi - s);
}

double fjr_atan2(double y, double x)
{
    double ax = fabs(x), ay = fabs(y), r, hi, lo;
    if (x != x || y != y) return x + y;
    if (ay == 0.0) {
        r = signbit(x) ? FJR_PI_HI : 0.0;            /* atan2(+-0, -0) = +-pi */
    } else if (ax - ax != 0.0 && ay - ay != 0.0) {    /* both infinite */
        r = x > 0.0 ? FJR_ATAN_ONE_HI : FJR_THREE_PIO4_HI;
    } else if (ax - ax != 0.0) {
        r = x > 0.0 ? 0.0 : FJR_PI_HI;
    } else if (ax == 0.0 || ay - ay != 0.0) {
        r = FJR_PIO2_HI;
    } else {
        if (ay > 0x1p60 * ax) {                     /* pi/2 - ax/ay: below the rounding */
            hi = FJR_PIO2_HI, lo = FJR_PIO2_LO;
        } else if (ay < 0x1p-60 * ax) {             /* atan a = a (1 - a^2/3): a */
            hi = ay / ax, lo = 0.0;
        } else {
            double a, e, ph, pl;
            if (ax > 0x1p500) ax *= 0x1p-600, ay *= 0x1p-600;          /* exact; the split */
            else if (ax < 0x1p-500) ax *= 0x1p600, ay *= 0x1p600;      /* needs no overflow */
            a = ay / ax;
            two_prod(a, ax, &ph, &pl);
            e = ((ay - ph) - pl) / ax;              /* ay/ax = a + e */
            atan_pos(a, e, &hi, &lo);
        }
        if (x > 0.0) {
            r = hi + lo;
        } else {                                    /* pi - atan: Fast2Sum of PI_HI - hi */
            double s = FJR_PI_HI - hi;
            r = s + (((FJR_PI_HI - s) - hi) + (FJR_PI_LO - lo));
        }
    }
    return signbit(y) ? -r : r;
}
