/* The sensors' seeded noise in C: numpy's np.random.default_rng(seed) and
 * its standard_normal, number for number and bit for bit (noise.c).
 *
 * The generator's whole state is rng[FJR_RNG_WORDS], plain doubles so
 * that it saves and restores with the other float arrays of an FMU's
 * state: PCG64's 128-bit state and 128-bit increment as eight 32-bit
 * words, most significant first (state bits 127..96, 95..64, 63..32,
 * 31..0, then the increment's). Each word is an integer in [0, 2^32),
 * which a double holds exactly.
 */
#ifndef FJR_NOISE_H
#define FJR_NOISE_H

#define FJR_RNG_WORDS 8
#define FJR_RNG_BAD_STATE 1     /* a word is not an integer in [0, 2^32) */

/* rng := the state of np.random.default_rng(seed) (SeedSequence(seed) ->
 * PCG64), for any seed 0 <= seed < 2^64. */
void fjr_rng_seed(double rng[FJR_RNG_WORDS], unsigned long long seed);

/* 0 if every word of rng is an integer in [0, 2^32), else FJR_RNG_BAD_STATE. */
int fjr_rng_check(const double rng[FJR_RNG_WORDS]);

/* out[0..n) := the next n standard normals of the stream, as
 * Generator.standard_normal(n) gives them; rng advances past them.
 * FJR_RNG_BAD_STATE (rng and out untouched) if fjr_rng_check refuses rng. */
int fjr_rng_normals(double rng[FJR_RNG_WORDS], double *out, long n);

#endif
