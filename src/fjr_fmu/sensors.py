"""Sensors: the plant's measured outputs with seeded Gaussian noise.

Every sample draws the same nine standard normals (q, q', qm, qm', f), scaled
by the standard deviations of :class:`~fjr_fmu.parameters.Noise`, so the
sequence depends on the seed only, not on which sigmas are zero.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .parameters import Noise


class Measurement(NamedTuple):
    q: np.ndarray
    qd: np.ndarray
    qm: np.ndarray
    qmd: np.ndarray
    f: float


_AS_MEASURED = np.array([0, 1, 4, 5, 2, 3, 6, 7])   # Y = [q, qm, q', qm'] -> [q, q', qm, qm']


class Sensors:
    """Seeded noise source; its generator state is the whole of its state."""

    def __init__(self, noise: Noise):
        self.noise = noise
        self.rng = np.random.default_rng(noise.seed)
        self._scale = np.repeat([noise.sigma_q, noise.sigma_qd, noise.sigma_qm,
                                 noise.sigma_qmd, noise.sigma_f], [2, 2, 2, 2, 1])

    def measure(self, Y: np.ndarray, f: float) -> Measurement:
        """Noisy reading of the plant state Y = [q, qm, q', qm'] and force f."""
        m = self._scale * self.rng.standard_normal(9)          # the noise, then
        m[:8] += Y[_AS_MEASURED]                                # + the true q, q', qm, qm'
        m[8] += f
        return Measurement(m[0:2], m[2:4], m[4:6], m[6:8], float(m[8]))
