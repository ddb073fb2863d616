"""What a dataset draws per sample: the camera motion (a window of a real IMU log or synthetic hand
shake) and the sensor noise, each a distribution whose draws depend on a seed only.

:class:`ShakeDistribution` / :class:`SyntheticShake` and :class:`LogWindows` give a
:class:`MotionDraw` per sample; :class:`NoiseDistribution` the noise parameters. Used by
:class:`~torchdeblur.data.dataset.DegradationDataset`.
"""

from __future__ import annotations

import hashlib
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Optional, Sequence, Tuple

import numpy as np
import torch

from .._check import PathLike, check_choice, check_real
from .degradation import hand_shake
from ..errors import InputValueError
from ..imu import STANDARD_GRAVITY, ImuLog, read_imu
from ..photo.noise import add_noise, per_axis_time_shift


# ----------------------------------------------------------------------------------------------
# Distributions
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Range:
    """A scalar drawn uniformly from ``[low, high]``, or log-uniformly with ``log=True``.

    Example:
        >>> r = Range(0.01, 0.3, log=True)
        >>> 0.01 <= r.sample(np.random.default_rng(0)) <= 0.3
        True
    """

    low: float
    high: float
    log: bool = False

    def __post_init__(self):
        lo, hi = check_real(self.low, "low"), check_real(self.high, "high")
        if self.log and lo <= 0:
            raise InputValueError(f"`low` of a log-uniform range must be > 0, got {lo}")
        if hi < lo:
            raise InputValueError(f"`high` must be >= `low`, got [{lo}, {hi}]")

    def sample(self, rng: np.random.Generator) -> float:
        """One draw (a NumPy ``Generator`` is advanced by exactly one uniform)."""
        u = float(rng.uniform())
        if self.log:
            return float(np.exp(np.log(self.low) + u * (np.log(self.high) - np.log(self.low))))
        return float(self.low + u * (self.high - self.low))



@dataclass(frozen=True)
class ShakeDistribution:
    """Distributions of the synthetic hand-shake parameters, and where each default comes from.

    Attributes:
        exposure: seconds, log-uniform 1/30 to 1/8 s: the windows that the READMEs of the real
            hand-shake logs (``shared/data/phone_shake_gyro``, ``handheld_android``) suggest cutting.
        rms: RMS of the angular-velocity norm, rad/s, log-uniform 0.01 to 0.3: from "a carefully
            held phone, of order 0.01-0.1 rad/s" (``phone_shake_gyro/README.md``) to the
            hand-held recording ``handheld_android/D1`` (per-axis RMS 0.14-0.28 rad/s).
        roll_share: fraction of ``rms`` about the optical (z) axis, 0.15 to 0.45: brackets
            :func:`~torchdeblur.data.hand_shake`'s default (0.03 of (0.08, 0.08, 0.03) rad/s,
            share 0.26) and ``phone_shake_gyro`` train (0.40 if its z is the optical axis); x
            and y share the rest equally.
        band_low, band_high: band of the rate spectrum, Hz, 1-3 and 8-14: around the 2-12 Hz of
            physiological tremor and sway that :func:`~torchdeblur.data.hand_shake` uses; the
            dominant frequency of ``phone_shake_gyro`` (3.6-5 Hz) lies inside.
        components: sinusoids per axis (:func:`~torchdeblur.data.hand_shake`'s default, 12).
        accel_rms: RMS of the linear acceleration norm, m/s², 0 to 0.3 (assumed: 0.3 m/s² at
            5 Hz moves the camera by 0.3 mm). Used only with translation.
        distance: scene plane distance, metres, log-uniform 0.5 to 10 (assumed: close-ups to
            rooms); ``None`` = far scene, rotation only (no accelerometer at all).
        readout_time: rolling-shutter readout, seconds, 0 to 0.03 (assumed: from a global
            shutter to the tens of milliseconds of phone CMOS sensors; the bundled camera
            profiles say 0, unknown).
        time_offset: IMU-to-shutter clock error of the *observed* field, seconds, -2 to 2 ms
            (assumed residual after synchronisation).
        timing_noise: amplitude ``a`` of the seed's per-axis PSF timing noise of the observed
            field (:func:`~torchdeblur.noise.per_axis_time_shift`), seconds, 0 to 1 ms (assumed).
        rate: IMU sample rate of the synthetic log, Hz (200: the order of phone gyroscopes;
            ``phone_shake_gyro`` is 210 Hz).
    """

    exposure: Range = Range(1 / 30, 1 / 8, log=True)
    rms: Range = Range(0.01, 0.3, log=True)
    roll_share: Range = Range(0.15, 0.45)
    band_low: Range = Range(1.0, 3.0)
    band_high: Range = Range(8.0, 14.0)
    components: int = 12
    accel_rms: Range = Range(0.0, 0.3)
    distance: Optional[Range] = Range(0.5, 10.0, log=True)
    readout_time: Range = Range(0.0, 0.03)
    time_offset: Range = Range(-0.002, 0.002)
    timing_noise: Range = Range(0.0, 0.001)
    rate: float = 200.0

    def to_dict(self) -> dict:
        """JSON-ready parameters (part of the settings)."""
        return asdict(self)



MARGIN = 0.05
"""Seconds of log kept before and after every window (spline support, clock offset, readout)."""



@dataclass(frozen=True)
class MotionDraw:
    """One sampled camera motion.

    Attributes:
        log: :class:`~torchdeblur.imu.ImuLog` covering ``exposure`` with :data:`MARGIN` to spare.
        exposure: ``(t_start, t_end)`` on the log's clock, seconds.
        distance: scene distance, metres, or ``None`` (rotation only).
        readout_time: rolling-shutter readout, seconds.
        time_offset: clock error of the observed field, seconds.
        timing_shift: ``(3,)`` per-axis read delays of the observed field, seconds.
        params: JSON-ready description (what was drawn).
    """

    log: ImuLog
    exposure: Tuple[float, float]
    distance: Optional[float]
    readout_time: float
    time_offset: float
    timing_shift: Tuple[float, float, float]
    params: dict



def _observation_errors(dist: ShakeDistribution, rng: np.random.Generator) -> Tuple[float, float, Tuple[float, float, float]]:
    """Readout time, clock offset and per-axis timing shifts, drawn in that order."""
    readout = dist.readout_time.sample(rng)
    offset = dist.time_offset.sample(rng)
    amplitude = dist.timing_noise.sample(rng)
    seed = int(rng.integers(0, 2**63 - 1))
    shift = per_axis_time_shift(np.zeros(1), amplitude, generator=seed)[:, 0]
    return readout, offset, (float(shift[0]), float(shift[1]), float(shift[2]))



@dataclass(frozen=True)
class SyntheticShake:
    """Synthetic hand shake (:func:`~torchdeblur.data.hand_shake`) with parameters drawn from ``distribution``.

    The log is in the camera frame (a camera with identity ``cam_R_imu``); with a scene
    distance it carries a band-limited linear acceleration plus constant gravity.

    Example:
        >>> draw = SyntheticShake().sample(np.random.default_rng(0))
        >>> draw.log.gyro.shape[1], draw.exposure[0] == MARGIN
        (3, True)
    """

    distribution: ShakeDistribution = ShakeDistribution()

    def settings(self) -> dict:
        """JSON-ready description (part of the dataset settings)."""
        return {"kind": "synthetic", "distribution": self.distribution.to_dict()}

    def sample(self, rng: np.random.Generator) -> MotionDraw:
        """Draw one motion; ``rng`` is advanced."""
        d = self.distribution
        exposure = d.exposure.sample(rng)
        rms = d.rms.sample(rng)
        share = d.roll_share.sample(rng)
        band = (d.band_low.sample(rng), d.band_high.sample(rng))
        readout, offset, shift = _observation_errors(d, rng)
        duration = 2 * MARGIN + exposure + readout
        side = rms * np.sqrt((1.0 - share**2) / 2.0)
        rates = (side, side, rms * share)
        gyro = hand_shake(duration, d.rate, rms=rates, band=band, components=d.components, generator=rng)
        distance = None if d.distance is None else d.distance.sample(rng)
        params = {"kind": "synthetic", "rms_rad_s": rms, "roll_share": share, "rms_per_axis_rad_s": list(rates),
                  "band_hz": list(band), "distance_m": distance}
        log = gyro
        if distance is not None:
            accel_rms = d.accel_rms.sample(rng)
            lin = hand_shake(duration, d.rate, rms=(accel_rms / np.sqrt(3.0),) * 3, band=band,
                             components=d.components, generator=rng).gyro
            gravity = np.tile([0.0, -1.0, 0.0], (len(gyro.time), 1))  # camera y points down: at rest the specific force is up
            log = ImuLog(time=gyro.time, gyro=gyro.gyro, accel=lin + STANDARD_GRAVITY * gravity, gravity=gravity)
            params["accel_rms_m_s2"] = accel_rms
        return MotionDraw(log, (MARGIN, MARGIN + exposure), distance, readout, offset, shift, params)



def _file_digest(path: Path) -> str:
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    h = hashlib.sha256()
    for f in files:
        h.update(f.name.encode() + b"\0")
        h.update(f.read_bytes())
    return h.hexdigest()



class LogWindows:
    """Windows cut from real IMU logs given by path: which log and where drawn per sample.

    The logs are read at construction (:func:`~torchdeblur.imu.read_imu`, any format it knows)
    and never copied. Each draw picks a log uniformly, an exposure from
    ``distribution.exposure`` and a start uniformly among those whose window (with
    :data:`MARGIN` either side and the readout) crosses no gap. The log's axes are taken as the
    camera's (identity ``cam_R_imu``: the logs do not say how their axes map to a camera's), and
    the scene is far (rotation only: these logs have no gravity channel). Readout time, clock
    offset and timing noise are drawn as for :class:`SyntheticShake`.

    Args:
        paths: IMU log files or folders.
        distribution: the exposure, readout, offset and timing-noise distributions are used.

    Raises:
        InputValueError: no path; a log shorter than the longest window.
    """

    def __init__(self, paths: Sequence[PathLike], distribution: ShakeDistribution = ShakeDistribution()):
        paths = [Path(p) for p in paths]
        if not paths:
            raise InputValueError("`paths` must name at least one IMU log, got none")
        self.paths = paths
        self.distribution = distribution
        self.logs = [read_imu(p, repair=True) for p in paths]
        longest = distribution.exposure.high + distribution.readout_time.high + 2 * MARGIN
        for p, log in zip(paths, self.logs):
            if log.duration < longest:
                raise InputValueError(f"IMU log {p} lasts {log.duration:.3g} s, shorter than the longest window {longest:.3g} s")
        self._digests = [_file_digest(p) for p in paths]

    def settings(self) -> dict:
        """JSON-ready description: the logs by name and content digest, and the distribution."""
        return {"kind": "logs", "logs": [{"name": p.name, "sha256": d} for p, d in zip(self.paths, self._digests)],
                "distribution": self.distribution.to_dict()}

    def sample(self, rng: np.random.Generator) -> MotionDraw:
        """Draw one window; ``rng`` is advanced.

        Raises:
            InputValueError: 100 draws in a row crossed a gap (a log made mostly of gaps).
        """
        d = self.distribution
        j = int(rng.integers(len(self.logs)))
        log = self.logs[j]
        exposure = d.exposure.sample(rng)
        readout, offset, shift = _observation_errors(d, rng)
        t0, t1 = float(log.time[0]), float(log.time[-1])
        for _ in range(100):
            start = t0 + MARGIN + float(rng.uniform()) * (t1 - t0 - 2 * MARGIN - exposure - readout)
            try:
                log.require_span(start - MARGIN, start + exposure + readout + MARGIN)
            except InputValueError:
                continue
            part = log.slice(start, start + exposure + readout, margin=MARGIN)
            params = {"kind": "log", "log": self.paths[j].name, "log_index": j, "start_s": start}
            return MotionDraw(part, (start, start + exposure), None, readout, offset, shift, params)
        raise InputValueError(f"IMU log {self.paths[j]}: 100 windows of {exposure:.3g} s in a row crossed a gap")



@dataclass(frozen=True)
class NoiseDistribution:
    """Sensor noise drawn per sample: a model of :mod:`torchdeblur.noise` and its parameters.

    Attributes:
        model: ``"poisson_gaussian"`` (default), ``"gaussian"``, ``"seed"`` (the thesis' 8-bit
            model, no parameter) or ``"none"``.
        photons: photo-electrons at white, log-uniform 100 to 5000 (assumed: full wells of
            1-1.7 µm phone pixels hold a few thousand electrons at base ISO; high ISO uses a
            fraction of them).
        read_sigma: read noise in image units, log-uniform 0.0005 to 0.005 (assumed: 1-10
            electrons against a full well of 2000).
        sigma: standard deviation of ``"gaussian"``, image units, 0.002 to 0.02 (0.5-5 8-bit levels).

    Example:
        >>> NoiseDistribution().sample(np.random.default_rng(0))["model"]
        'poisson_gaussian'
    """

    model: str = "poisson_gaussian"
    photons: Range = Range(100.0, 5000.0, log=True)
    read_sigma: Range = Range(0.0005, 0.005, log=True)
    sigma: Range = Range(0.002, 0.02)

    def __post_init__(self):
        check_choice(self.model, ("poisson_gaussian", "gaussian", "seed", "none"), "model")

    def to_dict(self) -> dict:
        """JSON-ready parameters (part of the settings)."""
        return asdict(self)

    def sample(self, rng: np.random.Generator) -> dict:
        """The drawn parameters, ``{"model": ..., ...}``."""
        if self.model == "poisson_gaussian":
            return {"model": self.model, "photons": self.photons.sample(rng), "read_sigma": self.read_sigma.sample(rng)}
        if self.model == "gaussian":
            return {"model": self.model, "sigma": self.sigma.sample(rng)}
        return {"model": self.model}



def _apply_noise(image: torch.Tensor, params: dict, generator: torch.Generator) -> torch.Tensor:
    """The drawn noise model of :class:`NoiseDistribution` (:func:`~torchdeblur.noise.add_noise`), clipped to [0, 1]."""
    if params["model"] == "none":
        return image.clamp(0.0, 1.0)
    options = {k: v for k, v in params.items() if k != "model"}
    return add_noise(image, params["model"], generator=generator, **options).clamp(0.0, 1.0)


__all__ = ["MARGIN", "LogWindows", "MotionDraw", "NoiseDistribution", "Range", "ShakeDistribution", "SyntheticShake"]
