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


class Sensors:
    """Seeded noise source; its generator state is the whole of its state."""

    def __init__(self, noise: Noise):
        self.noise = noise
        self.rng = np.random.default_rng(noise.seed)
        self._scale = np.repeat([noise.sigma_q, noise.sigma_qd, noise.sigma_qm,
                                 noise.sigma_qmd, noise.sigma_f], [2, 2, 2, 2, 1])

    def measure(self, Y: np.ndarray, f: float) -> Measurement:
        """Noisy reading of the plant state Y = [q, qm, q', qm'] and force f."""
        e = self._scale * self.rng.standard_normal(9)
        true = np.concatenate([Y[0:2], Y[4:6], Y[2:4], Y[6:8], [f]])
        m = true + e
        return Measurement(m[0:2], m[2:4], m[4:6], m[6:8], float(m[8]))
