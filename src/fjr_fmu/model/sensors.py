"""Sensors: the plant's measured outputs with seeded Gaussian noise.

Every sample takes the next nine standard normals (q, q', qm, qm', f) of the
seeded stream, scaled by the standard deviations of
:class:`~fjr_fmu.model.parameters.Noise`, so the sequence depends on the seed
only, not on which sigmas are zero. The stream is numpy's
``np.random.default_rng(seed).standard_normal``; they are drawn ``BLOCK``
samples at a time (the same numbers as one sample at a time), so that the
plant FMU's compiled step can take them too (kernels.h: fjr_plant_args_t).

The generator's state is not a numpy object but eight doubles,
``draws.rng``: PCG64's 128-bit state and increment as 32-bit words, most
significant first (native/noise.h), so that it saves, restores and is
shared with the compiled step like every other kernel array. Numpy's
PCG64, set from and read back into those words, is the reference
(:func:`seeded`, :meth:`Sensors.draw`); noise.c draws the same doubles
where the compiled kernels are in use (tests/test_noise.py).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .. import native
from .parameters import Noise

BLOCK = 64                    # samples of noise drawn at once (the stream is the same for any size)
WORDS = 8                     # the generator's state: 8 words of 32 bits
_WORD = 2 ** 32


class Measurement(NamedTuple):
    q: np.ndarray
    qd: np.ndarray
    qm: np.ndarray
    qmd: np.ndarray
    f: float


_AS_MEASURED = np.array([0, 1, 4, 5, 2, 3, 6, 7])   # Y = [q, qm, q', qm'] -> [q, q', qm, qm']


class NoiseStateError(ValueError):
    """The noise generator's state (a restored one) is not eight words."""


def check_words(rng: np.ndarray) -> None:
    """NoiseStateError unless ``rng`` is WORDS integers in [0, 2^32), what
    noise.c's fjr_rng_check accepts."""
    rng = np.asarray(rng, dtype=float)
    bad = rng.shape != (WORDS,) or not np.all((rng >= 0) & (rng < _WORD) & (rng == np.floor(rng)))
    if bad:
        raise NoiseStateError(f"the noise generator's state must be {WORDS} integers in "
                              f"[0, 2**32), got {np.array2string(rng, separator=', ')}")


def _words(state: dict) -> np.ndarray:
    """numpy's PCG64 state -> the 8 words (state, then increment, most significant first)."""
    s = state["state"]
    return np.array([(v >> k) & (_WORD - 1) for v in (s["state"], s["inc"]) for k in (96, 64, 32, 0)],
                    dtype=float)


def _pcg64(rng: np.ndarray) -> np.random.PCG64:
    """numpy's PCG64 in the state the 8 words hold."""
    check_words(rng)
    w = [int(x) for x in rng]
    bits = np.random.PCG64(0)
    bits.state = {"bit_generator": "PCG64", "has_uint32": 0, "uinteger": 0,
                  "state": {"state": (w[0] << 96) | (w[1] << 64) | (w[2] << 32) | w[3],
                            "inc": (w[4] << 96) | (w[5] << 64) | (w[6] << 32) | w[7]}}
    return bits


def seeded(seed: int) -> np.ndarray:
    """The 8 words of ``np.random.default_rng(seed)``'s state (SeedSequence(seed) -> PCG64)."""
    integer = isinstance(seed, (int, np.integer)) and not isinstance(seed, bool)
    if not (integer and 0 <= seed < 2 ** 64):
        raise ValueError(f"a noise seed is an integer in [0, 2**64), not {seed!r}")
    return _seeded(int(seed))


@native.twin("seeded")
def _seeded(seed: int) -> np.ndarray:
    return _words(np.random.PCG64(seed).state)


class Sensors:
    """Seeded noise source: the generator (``draws.rng``), the block of
    draws and how many of them are used (``draws.cursor`` = [used, BLOCK])
    are its state, floats like every kernel array."""

    def __init__(self, noise: Noise):
        self.noise = noise
        scale = np.repeat([noise.sigma_q, noise.sigma_qd, noise.sigma_qm, noise.sigma_qmd,
                           noise.sigma_f], [2, 2, 2, 2, 1])
        self.draws = native.Buffers(scale=scale, rows=np.zeros((BLOCK, 9)), cursor=[BLOCK, BLOCK],
                                    rng=seeded(noise.seed))

    @native.twin("draw")
    def draw(self) -> None:
        """The next BLOCK samples into ``draws.rows``; ``draws.rng`` moves past them."""
        d = self.draws
        bits = _pcg64(d.rng)
        np.random.Generator(bits).standard_normal(out=d.rows)
        d.rng[:] = _words(bits.state)

    def check_state(self) -> None:
        """NoiseStateError unless the state (a restored one) is one the
        draws can go on from: the generator's words, and the cursor an
        integer count of used samples of this block."""
        check_words(self.draws.rng)
        used, size = self.draws.cursor.tolist()
        if size != BLOCK or not (0 <= used <= BLOCK and used == int(used)):
            raise NoiseStateError(f"the noise cursor must be [used, {BLOCK}] with used an "
                                  f"integer in [0, {BLOCK}], got [{used!r}, {size!r}]")

    def measure(self, Y: np.ndarray, f: float) -> Measurement:
        """Noisy reading of the plant state Y = [q, qm, q', qm'] and force f."""
        d = self.draws
        used = int(d.cursor[0])
        if used == BLOCK:
            self.draw()
            used = 0
        d.cursor[0] = used + 1
        m = d.scale * d.rows[used]                              # the noise, then
        m[:8] += Y[_AS_MEASURED]                                # + the true q, q', qm, qm'
        m[8] += f
        return Measurement(m[0:2], m[2:4], m[4:6], m[6:8], float(m[8]))
