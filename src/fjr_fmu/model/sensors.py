"""Sensors: the plant's measured outputs with seeded Gaussian noise.

Every sample takes the next nine standard normals (q, q', qm, qm', f) of the
seeded stream, scaled by the standard deviations of
:class:`~fjr_fmu.model.parameters.Noise`, so the sequence depends on the seed
only, not on which sigmas are zero. They are drawn ``BLOCK`` samples at a
time (the same numbers as one sample at a time), so that the plant FMU's
compiled step can take them too (kernels.h: fjr_plant_args_t).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .. import native
from .parameters import Noise

BLOCK = 1000                  # samples of noise drawn at once


class Measurement(NamedTuple):
    q: np.ndarray
    qd: np.ndarray
    qm: np.ndarray
    qmd: np.ndarray
    f: float


_AS_MEASURED = np.array([0, 1, 4, 5, 2, 3, 6, 7])   # Y = [q, qm, q', qm'] -> [q, q', qm, qm']


class Sensors:
    """Seeded noise source: the generator, the block of draws and how many
    of them are used (``draws.cursor`` = [used, BLOCK], floats like every
    kernel array) are its state."""

    def __init__(self, noise: Noise):
        self.noise = noise
        self.rng = np.random.default_rng(noise.seed)
        scale = np.repeat([noise.sigma_q, noise.sigma_qd, noise.sigma_qm, noise.sigma_qmd,
                           noise.sigma_f], [2, 2, 2, 2, 1])
        self.draws = native.Buffers(scale=scale, rows=np.zeros((BLOCK, 9)), cursor=[BLOCK, BLOCK])

    def measure(self, Y: np.ndarray, f: float) -> Measurement:
        """Noisy reading of the plant state Y = [q, qm, q', qm'] and force f."""
        d = self.draws
        used = int(d.cursor[0])
        if used == BLOCK:
            d.rows[:] = self.rng.standard_normal((BLOCK, 9))
            used = 0
        d.cursor[0] = used + 1
        m = d.scale * d.rows[used]                              # the noise, then
        m[:8] += Y[_AS_MEASURED]                                # + the true q, q', qm, qm'
        m[8] += f
        return Measurement(m[0:2], m[2:4], m[4:6], m[6:8], float(m[8]))
