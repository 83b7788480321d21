/* The sensors' seeded noise (noise.h): numpy's default_rng(seed) stream
 * and its standard normals, written out in C99 to give the same doubles.
 *
 * Each part follows numpy's own source (numpy/numpy on GitHub, read at
 * commit 1f90bbb55e65e7de68921bc3f1a2d94492fdf689; numpy is BSD-3, its
 * PCG64 MIT), step for step so that every rounding is the same:
 * - SeedSequence(seed): numpy/random/bit_generator.pyx, _int_to_uint32_array,
 *   hashmix, mix, SeedSequence.mix_entropy and generate_state(4, uint64)
 *   (pool size 4, no spawn key);
 * - PCG64 seeded with those four 64-bit words (pcg64_set_seed in
 *   numpy/random/src/pcg64/pcg64.c, pcg_setseq_128_srandom_r in pcg64.h:
 *   state = words 0-1, increment = words 2-3), its step state * M + inc
 *   mod 2^128 and XSL-RR output (pcg_setseq_128_xsl_rr_64_random_r);
 * - next_double = (u64 >> 11) * 2^-53 (uint64_to_double, numpy/random/_common.pxd);
 * - the ziggurat of random_standard_normal (numpy/random/src/distributions/
 *   distributions.c) with numpy's tables (noise_tables.h): the tail of
 *   layer 0 by Marsaglia's exponential method with log1p of 1 - U, the
 *   wedges by the density test with exp.
 * The 128-bit arithmetic is done by hand in 64-bit halves (what numpy's
 * pcg64.h does where there is no 128-bit integer type), so that no
 * compiler extension is needed.
 *
 * The bits are numpy's wherever log1p and exp are the same as those numpy
 * was linked with (the C library's: glibc on linux64); they enter only the
 * tail and wedge samples (under 1 % of the draws).
 */
#include <math.h>
#include <stdint.h>

#include "noise.h"
#include "noise_tables.h"

/* --- 128-bit unsigned arithmetic in two halves ------------------------------ */

typedef struct { uint64_t hi, lo; } u128_t;

static u128_t add128(u128_t a, u128_t b)
{
    u128_t r;
    r.lo = a.lo + b.lo;
    r.hi = a.hi + b.hi + (r.lo < a.lo);
    return r;
}

/* the full product of two 64-bit numbers, from four 32 x 32 bit products */
static u128_t mul64(uint64_t x, uint64_t y)
{
    const uint64_t M32 = 0xFFFFFFFFULL;
    uint64_t x0 = x & M32, x1 = x >> 32, y0 = y & M32, y1 = y >> 32;
    uint64_t p00 = x0 * y0, p01 = x0 * y1, p10 = x1 * y0, p11 = x1 * y1;
    uint64_t mid = (p00 >> 32) + (p01 & M32) + (p10 & M32);       /* < 2^34 */
    u128_t r;
    r.lo = (mid << 32) | (p00 & M32);
    r.hi = p11 + (p01 >> 32) + (p10 >> 32) + (mid >> 32);
    return r;
}

/* a b mod 2^128 */
static u128_t mul128(u128_t a, u128_t b)
{
    u128_t r = mul64(a.lo, b.lo);
    r.hi += a.hi * b.lo + a.lo * b.hi;
    return r;
}

/* --- PCG64 (XSL-RR 128/64) ---------------------------------------------------- */

typedef struct { u128_t state, inc; } pcg64_t;

/* PCG_DEFAULT_MULTIPLIER_128 */
static const u128_t MULTIPLIER = {2549297995355413924ULL, 4865540595714422341ULL};

static void pcg64_step(pcg64_t *g)
{
    g->state = add128(mul128(g->state, MULTIPLIER), g->inc);
}

static uint64_t next_uint64(pcg64_t *g)
{
    uint64_t x;
    unsigned rot;
    pcg64_step(g);
    x = g->state.hi ^ g->state.lo;
    rot = (unsigned)(g->state.hi >> 58);
    return (x >> rot) | (x << ((64u - rot) & 63u));
}

static double next_double(pcg64_t *g)
{
    return (double)(next_uint64(g) >> 11) * (1.0 / 9007199254740992.0);
}

/* pcg_setseq_128_srandom_r: the increment is 2 initseq + 1 */
static void pcg64_seed(pcg64_t *g, u128_t initstate, u128_t initseq)
{
    g->state.hi = g->state.lo = 0;
    g->inc.hi = (initseq.hi << 1) | (initseq.lo >> 63);
    g->inc.lo = (initseq.lo << 1) | 1u;
    pcg64_step(g);
    g->state = add128(g->state, initstate);
    pcg64_step(g);
}

/* --- the state as eight 32-bit words in doubles (noise.h) --------------------- */

int fjr_rng_check(const double rng[FJR_RNG_WORDS])
{
    int i;
    for (i = 0; i < FJR_RNG_WORDS; i++)   /* NaN fails the range test */
        if (!(rng[i] >= 0.0 && rng[i] < 4294967296.0) || rng[i] != floor(rng[i]))
            return FJR_RNG_BAD_STATE;
    return 0;
}

static u128_t from_words(const double w[4])
{
    u128_t r;
    r.hi = ((uint64_t)w[0] << 32) | (uint64_t)w[1];
    r.lo = ((uint64_t)w[2] << 32) | (uint64_t)w[3];
    return r;
}

static void to_words(u128_t v, double w[4])
{
    w[0] = (double)(v.hi >> 32);
    w[1] = (double)(v.hi & 0xFFFFFFFFULL);
    w[2] = (double)(v.lo >> 32);
    w[3] = (double)(v.lo & 0xFFFFFFFFULL);
}

/* --- SeedSequence(seed).generate_state(4, uint64) -> PCG64 --------------------- */

#define POOL_SIZE 4
static const uint32_t INIT_A = 0x43b0d7e5, MULT_A = 0x931e8875;
static const uint32_t INIT_B = 0x8b51f9dd, MULT_B = 0x58f38ded;
static const uint32_t MIX_MULT_L = 0xca01f9dd, MIX_MULT_R = 0x4973f715;

static uint32_t hashmix(uint32_t value, uint32_t *hash_const)
{
    value ^= *hash_const;
    *hash_const *= MULT_A;
    value *= *hash_const;
    value ^= value >> 16;
    return value;
}

static uint32_t mix(uint32_t x, uint32_t y)
{
    uint32_t result = MIX_MULT_L * x - MIX_MULT_R * y;
    result ^= result >> 16;
    return result;
}

void fjr_rng_seed(double rng[FJR_RNG_WORDS], unsigned long long seed)
{
    uint32_t entropy[2], pool[POOL_SIZE], hash = INIT_A;
    uint64_t words[4];
    int n = 0, i, j;
    u128_t initstate, initseq;
    pcg64_t g;
    do {                                  /* the seed's 32-bit words, lowest first; [0] for 0 */
        entropy[n++] = (uint32_t)(seed & 0xFFFFFFFFULL);
        seed >>= 32;
    } while (seed != 0);
    for (i = 0; i < POOL_SIZE; i++)       /* mix_entropy: the entropy into the pool ... */
        pool[i] = hashmix(i < n ? entropy[i] : 0u, &hash);
    for (i = 0; i < POOL_SIZE; i++)       /* ... and every word into every other */
        for (j = 0; j < POOL_SIZE; j++)
            if (i != j) pool[j] = mix(pool[j], hashmix(pool[i], &hash));
    hash = INIT_B;                        /* generate_state: 8 words, little-endian pairs */
    for (i = 0; i < 8; i++) {
        uint32_t v = pool[i % POOL_SIZE] ^ hash;
        hash *= MULT_B;
        v *= hash;
        v ^= v >> 16;
        if (i % 2 == 0) words[i / 2] = v;
        else words[i / 2] |= (uint64_t)v << 32;
    }
    initstate.hi = words[0];
    initstate.lo = words[1];
    initseq.hi = words[2];
    initseq.lo = words[3];
    pcg64_seed(&g, initstate, initseq);
    to_words(g.state, rng);
    to_words(g.inc, rng + 4);
}

/* --- random_standard_normal: the ziggurat --------------------------------------- */

static const double NOR_R = 3.6541528853610087963519472518;       /* ziggurat_nor_r */
static const double NOR_INV_R = 0.27366123732975827203338247596;  /* 1 / ziggurat_nor_r */

static double standard_normal(pcg64_t *g)
{
    for (;;) {
        uint64_t r = next_uint64(g), rabs;
        int idx = (int)(r & 0xff), negative;
        double x;
        r >>= 8;                          /* 8 bits layer, 1 bit sign, 52 bits magnitude */
        negative = (int)(r & 1u);
        rabs = (r >> 1) & 0x000fffffffffffffULL;
        x = (double)rabs * WI[idx];
        if (negative) x = -x;
        if (rabs < KI[idx]) return x;     /* inside the layer's rectangle: 99.3 % */
        if (idx == 0) {                   /* the tail beyond NOR_R */
            for (;;) {
                double xx = -NOR_INV_R * log1p(-next_double(g));
                double yy = -log1p(-next_double(g));
                if (yy + yy > xx * xx)
                    return ((rabs >> 8) & 1u) ? -(NOR_R + xx) : NOR_R + xx;
            }
        }
        if ((FI[idx - 1] - FI[idx]) * next_double(g) + FI[idx] < exp(-0.5 * x * x))
            return x;                     /* under the density in the wedge */
    }
}

int fjr_rng_normals(double rng[FJR_RNG_WORDS], double *out, long n)
{
    pcg64_t g;
    long i;
    if (fjr_rng_check(rng)) return FJR_RNG_BAD_STATE;
    g.state = from_words(rng);
    g.inc = from_words(rng + 4);
    for (i = 0; i < n; i++) out[i] = standard_normal(&g);
    to_words(g.state, rng);
    to_words(g.inc, rng + 4);
    return 0;
}
