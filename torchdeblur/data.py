"""Synthetic motion: a hand-shake model that produces IMU logs for tests, demos and datasets."""

from __future__ import annotations

from typing import Optional, Sequence

import numpy as np

from ._check import check_positive
from .imu import ImuLog


def hand_shake(
    duration: float = 1.0,
    rate: float = 100.0,
    rms: Sequence[float] = (0.08, 0.08, 0.03),
    band: Sequence[float] = (2.0, 12.0),
    components: int = 12,
    seed: Optional[int] = None,
    generator: Optional[np.random.Generator] = None,
) -> ImuLog:
    """A gyro log of hand shake: band-limited angular velocity, smooth and zero-mean.

    Physiological tremor and the slower sway of a hand-held phone sit mostly between 2 and
    12 Hz; each IMU axis gets a sum of ``components`` sinusoids with random frequencies in
    ``band`` and random phases, scaled to the requested RMS. The default RMS (0.08 rad/s about
    the IMU x and y axes, 0.03 about z) blurs a 12 MP photo by about 10-30 px in 0.1 s.

    Args:
        duration: seconds.
        rate: samples per second.
        rms: ``(3,)`` RMS angular velocity per IMU axis, rad/s.
        band: ``(low, high)`` frequency band, Hz.
        components: sinusoids per axis.
        seed: integer seed; or pass ``generator``. The same seed gives the same log.
        generator: a NumPy ``Generator`` (takes precedence over ``seed``).

    Returns:
        :class:`~torchdeblur.imu.ImuLog` with ``time`` from 0 and ``gyro`` only.

    Example:
        >>> log = hand_shake(duration=0.5, seed=0)
        >>> log.gyro.shape
        (51, 3)
    """
    check_positive(duration, "duration")
    check_positive(rate, "rate")
    rng = generator if generator is not None else np.random.default_rng(seed)
    n = int(round(duration * rate)) + 1
    t = np.arange(n) / rate
    low, high = float(band[0]), float(band[1])
    freq = rng.uniform(low, high, (components, 3))
    phase = rng.uniform(0.0, 2.0 * np.pi, (components, 3))
    amp = rng.rayleigh(1.0, (components, 3))
    w = np.einsum("cj,ncj->nj", amp, np.sin(2.0 * np.pi * freq[None] * t[:, None, None] + phase[None]))
    # each sinusoid has mean square amp^2 / 2
    w *= np.asarray(rms, dtype=np.float64) / np.sqrt(0.5 * (amp**2).sum(0))
    return ImuLog(time=t, gyro=w)
