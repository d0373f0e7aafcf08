"""TFmini S altitude reading: noise, 1 cm quantisation, range limits, optional delay.

    reading_k = clip(q * round((h_{k-d} + n_k) / q), r_min, r_max),   n_k ~ N(0, sigma^2)

with q the resolution, d the extra delay in control samples. Readings outside the
0.1-12 m range are clipped (the blind zone below 0.1 m reads as 0.1 m) rather than
reported invalid, so a closed loop never sees NaN; the ROS driver handles the real
sensor's invalid frames.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from blimp_snn_core.plants.params import LidarParams, default_blimp_params

NOISE_BLOCK = 1024
"""Noise samples drawn at a time (scalar draws are slow); the batched simulator
(population/flight.py) pops them in the same order, so it must use this constant."""


class Lidar:
    """Seeded altitude sensor; ``measure(h_true)`` returns one reading, m."""

    def __init__(
        self, params: LidarParams | None = None, seed: int | np.random.SeedSequence | None = None
    ) -> None:
        """``params`` default to the shipped ``params/blimp.yaml``; ``seed`` fixes the noise."""
        self.params = params if params is not None else default_blimp_params().lidar
        self.reseed(seed)

    def reseed(self, seed: int | np.random.SeedSequence | None) -> None:
        """Restart the noise stream (same seed, same readings)."""
        self._rng = np.random.default_rng(seed)
        self._noise: list[float] = []
        self.reset()

    def reset(self) -> None:
        """Forget delayed readings (the noise stream carries on)."""
        self._pipe: deque[float] = deque(maxlen=int(self.params.delay_samples) + 1)

    def measure(self, h_true: float) -> float:
        """Sense true altitude ``h_true`` now; return the reading due now (delayed by d)."""
        p = self.params
        if not self._noise:
            self._noise = (self._rng.standard_normal(NOISE_BLOCK) * p.noise_sigma_m).tolist()
        x = float(h_true) + self._noise.pop()
        if p.resolution_m > 0:
            x = p.resolution_m * round(x / p.resolution_m)
        x = min(max(x, p.min_range_m), p.max_range_m)
        pipe = self._pipe
        if not pipe:  # first reading after reset: the sensor has seen this altitude all along
            pipe.extend([x] * pipe.maxlen)
        pipe.append(x)
        return pipe[0]
