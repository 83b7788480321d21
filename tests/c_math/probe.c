/* tests/test_fjr_math.py's probe of src/fjr_fmu/native/fjr_math.c.
 *
 * As a library (-DPROBE_LIBRARY): fjr_probe(f, n, y, x, out) evaluates one
 * of our functions over arrays, for the accuracy test against mpmath.
 *
 * As a program: the same arguments on every platform (splitmix64 and
 * exact arithmetic only: integer ops, products by powers of two, one
 * rounding of a product by a constant), and for each function a line
 *     <name> <count> <FNV-1a of our results' bits> <FNV-1a of libm's>
 * so that the linux64 and the win64 build (under wine) can be compared:
 * ours must agree to the bit; libm's column shows what they replace.
 */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include "fjr_math.h"

enum { SIN, COS, ACOS, ATAN2, NFUNCTIONS };

static double ours(int f, double y, double x)
{
    switch (f) {
    case SIN: return fjr_sin(x);
    case COS: return fjr_cos(x);
    case ACOS: return fjr_acos(x);
    default: return fjr_atan2(y, x);
    }
}

#ifdef PROBE_LIBRARY

void fjr_probe(int f, long n, const double *y, const double *x, double *out)
{
    long i;
    for (i = 0; i < n; i++) out[i] = ours(f, y ? y[i] : 0.0, x[i]);
}

#else

static double libm(int f, double y, double x)
{
    switch (f) {
    case SIN: return sin(x);
    case COS: return cos(x);
    case ACOS: return acos(x);
    default: return atan2(y, x);
    }
}

static uint64_t state = 0x5eed5eed5eed5eedu;

static uint64_t splitmix64(void)
{
    uint64_t z = (state += 0x9e3779b97f4a7c15u);
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9u;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebu;
    return z ^ (z >> 31);
}

static double uniform(void) { return (double)(splitmix64() >> 11) * 0x1p-53; }   /* [0, 1) */

static double power_of_two(int k)       /* 2^k, -1022 <= k <= 1023 */
{
    uint64_t b = (uint64_t)(k + 1023) << 52;
    double v;
    memcpy(&v, &b, sizeof v);
    return v;
}

/* a signed number with a random significand and exponent in [lo, hi) */
static double spread(int lo, int hi)
{
    double v = (1.0 + uniform()) * power_of_two(lo + (int)(splitmix64() % (uint64_t)(hi - lo)));
    return splitmix64() & 1 ? -v : v;
}

static void hash(uint64_t *h, double v)
{
    uint64_t b;
    int i;
    memcpy(&b, &v, sizeof b);
    for (i = 0; i < 8; i++) *h = (*h ^ ((b >> (8 * i)) & 0xff)) * 0x100000001b3u;
}

#define N 300000

int main(void)
{
    static const char *names[NFUNCTIONS] = {"sin", "cos", "acos", "atan2"};
    int f;
    for (f = 0; f < NFUNCTIONS; f++) {
        uint64_t h_ours = 0xcbf29ce484222325u, h_libm = 0xcbf29ce484222325u;
        long i;
        for (i = 0; i < N; i++) {
            double x, y = 0.0;
            if (f == SIN || f == COS)       /* a few rad; up to 1e5 rad; all scales below */
                x = i % 3 == 0 ? 8.0 * (2.0 * uniform() - 1.0)
                  : i % 3 == 1 ? 1e5 * (2.0 * uniform() - 1.0) : spread(-40, 16);
            else if (f == ACOS) {           /* [-1, 1]; near +-1 */
                double near_one = 1.0 - fabs(spread(-54, -1));
                x = i % 2 ? 2.0 * uniform() - 1.0 : (i % 4 == 0 ? near_one : -near_one);
            } else {                          /* all quadrants, ratios from 2^-70 to 2^70 */
                y = spread(-35, 35);
                x = spread(-35, 35);
            }
            hash(&h_ours, ours(f, y, x));
            hash(&h_libm, libm(f, y, x));
        }
        printf("%s %d %016llx %016llx\n", names[f], N, (unsigned long long)h_ours,
               (unsigned long long)h_libm);
    }
    return 0;
}

#endif
