"""Degradation datasets: sharp images blurred by one camera motion each, reproducible to the byte.

:class:`DegradationDataset` is a :class:`torch.utils.data.Dataset` over a folder of sharp
images: sample ``i`` blurs image ``i // per_image`` with one camera motion (a window of a real
IMU log, or synthetic hand shake drawn by :class:`ShakeDistribution`), so its whole image has
one spatially-variant field from one motion, and adds sensor noise, both in linear light
(an sRGB source is linearised first and the result re-encoded; ``linear=False`` for the
encoded values). Sample ``i`` is a pure
function of ``(seed, i)`` and the settings: every random draw comes from generators derived
from ``numpy.random.SeedSequence([seed, i])``, nothing global is drawn from, and the work runs
on one torch thread, so the bytes do not depend on the worker count, the order or the engine.

:func:`generate` (``torchdeblur dataset SRC OUT``) writes the samples to a folder, locally
(``engine="local"``, processes) or through Ray Data (``engine="ray"``, ``map_batches`` over the
same per-sample function :func:`write_sample`).

Output format (``OUT/``; file names in JSON are relative to ``OUT``)::

    dataset.json          {"format": 1, "settings": {...}, "summary": {...}}: the settings that
                          decide every byte (seed, per_image, size, bits, forward model, grid,
                          camera, motion and noise distributions, digests of the source list and
                          of the IMU logs) and the summary ("complete", "samples", "expected",
                          "sources", "skipped": [{"source", "reason"}] for unreadable files).
    manifest.jsonl        one JSON object per complete sample, sorted by index:
                          {"id", "index", "source" (path relative to SRC), "sharp", "blurred",
                          "field", "meta"}.
    <id>_sharp.png        the sharp image that was blurred (after the --size crop and resize,
                          quantised to ``bits``), 8-bit (default) or 16-bit PNG, grey or RGB.
    <id>_blurred.png      the blurred, noisy image, clipped to [0, 1], same bit depth.
    <id>_field.npz        "kernels" (gh, gw, k, k) float32: the true field of the motion (the
                          one the spatially-variant forward model blurs with);
                          "observed_kernels" (gh, gw, k', k') float32: the field an IMU-based
                          deblurrer would compute, with the sampled clock offset and timing
                          noise; "image_size" (2,) int64 [H, W]. Load with
                          ``PSFField.from_kernels(kernels, image_size=tuple(image_size))``.
    <id>.json             metadata: seed, index, source, motion parameters, exposure, noise
                          parameters, forward model, camera, settings digest.

``<id>`` is the sample index, zero-padded to 8 digits. Every file is written to a temporary
name and renamed into place (:func:`os.replace`); a manifest line is appended only once the
sample's four files are in place, so a run killed at any point and restarted with the same
settings redoes only the samples without a line, and leaves no half-written file. An ``OUT``
whose ``dataset.json`` holds other settings is refused (:class:`DatasetMismatchError`).

Read the PNGs back with :func:`torchdeblur.io.read_image` (16-bit RGB included; Pillow alone
reads those at 8 bits).

Byte-exact means: the same torchdeblur, torch and NumPy versions on the same kind of CPU. Ray
nodes of another CPU family may pick other vectorised kernels (FFT, ``grid_sample``) and differ
in the last bits of a float32 (which then may move an 8-bit level or not).
"""

from __future__ import annotations

import hashlib
import json
import os
import zipfile
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field as dc_field, replace
from pathlib import Path
from typing import Callable, Dict, Iterator, List, Optional, Sequence, Tuple, Union

import numpy as np
import torch

from .._check import check_choice, check_int, check_pair, check_real
from ..motion.camera import Camera
from ..photo.color import linear_to_srgb, srgb_to_linear
from .degradation import hand_shake
from ..errors import InputValueError
from ..psf.field import PSFField
from ..imu import STANDARD_GRAVITY, ImuLog, read_imu
from ..photo.io import _atomic_write, encode_png
from ..photo.noise import add_noise, per_axis_time_shift, quantize

__all__ = [
    "FORMAT_VERSION",
    "Range",
    "ShakeDistribution",
    "SyntheticShake",
    "LogWindows",
    "MotionDraw",
    "NoiseDistribution",
    "DegradationDataset",
    "DatasetMismatchError",
    "SourceImageError",
    "FORWARD_MODELS",
    "generate",
    "write_sample",
    "write_png",
    "list_sources",
]

FORMAT_VERSION = 1
"""Version of the output format written into ``dataset.json``."""

PathLike = Union[str, "os.PathLike[str]"]


class DatasetMismatchError(InputValueError):
    """The output folder holds another run's data (other seed or settings)."""


class SourceImageError(InputValueError):
    """A file of the source folder is not an image that can be read (the run skips it)."""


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


# ----------------------------------------------------------------------------------------------
# Forward models
# ----------------------------------------------------------------------------------------------


def _blur_spatially_variant(image: torch.Tensor, field: PSFField, draw: MotionDraw, camera: Camera) -> torch.Tensor:
    from ..forward.blur import spatially_variant_blur

    return spatially_variant_blur(image, field)


def _blur_projective(image: torch.Tensor, field: PSFField, draw: MotionDraw, camera: Camera) -> torch.Tensor:
    """The exact blur: each row band of cells warped by the homographies of its own window."""
    from ..forward.projective import projective_blur
    from ..psf.paths import homographies

    times = field.times[:, 0].numpy() - camera.time_offset  # (gh, S), camera time
    weights = field.weights[:, 0]
    windows, row_of = np.unique(times, axis=0, return_inverse=True)
    sets = [homographies(draw.log, camera, t, distance=draw.distance) for t in windows]
    if len(sets) == 1:  # global shutter: one window for every row
        return projective_blur(image, sets[0], weights[0])
    return projective_blur(image, torch.stack([sets[j] for j in row_of.reshape(-1)]), weights)


FORWARD_MODELS: Dict[str, Callable[..., torch.Tensor]] = {
    "projective": _blur_projective,
    "spatially_variant": _blur_spatially_variant,
}
"""Forward models by name: ``"projective"`` (exact: the time-weighted average of homography
warps, :func:`~torchdeblur.projective.projective_blur`, one set of homographies per row band of
cells with a rolling shutter) and ``"spatially_variant"`` (the field itself,
:func:`~torchdeblur.blur.spatially_variant_blur`)."""


# ----------------------------------------------------------------------------------------------
# Images
# ----------------------------------------------------------------------------------------------


def list_sources(root: PathLike) -> List[str]:
    """Every file under ``root`` (recursively, hidden names skipped), as sorted POSIX paths relative to it.

    Raises:
        FileNotFoundError: ``root`` is not a folder.
    """
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"no such source folder: {root}")
    names = []
    for p in root.rglob("*"):
        rel = p.relative_to(root)
        if p.is_file() and not any(part.startswith(".") for part in rel.parts):
            names.append(rel.as_posix())
    return sorted(names)


def fit_image(image: torch.Tensor, size: Optional[Tuple[int, int]]) -> torch.Tensor:
    """Centre-crop ``(C, H, W)`` to the aspect of ``size`` and resize (bilinear, antialiased) to it.

    Example:
        >>> fit_image(torch.rand(3, 40, 90), (24, 32)).shape
        torch.Size([3, 24, 32])
    """
    if size is None:
        return image
    th, tw = size
    _, h, w = image.shape
    if h * tw > w * th:  # too tall: crop rows
        ch, cw = max(1, round(w * th / tw)), w
    else:
        ch, cw = h, max(1, round(h * tw / th))
    top, left = (h - ch) // 2, (w - cw) // 2
    crop = image[:, top:top + ch, left:left + cw]
    if (ch, cw) == (th, tw):
        return crop.contiguous()
    return torch.nn.functional.interpolate(crop[None], size=(th, tw), mode="bilinear", align_corners=False,
                                           antialias=True)[0].clamp(0.0, 1.0)


def write_png(path: PathLike, image: torch.Tensor, bits: int = 8) -> Path:
    """Write :func:`~torchdeblur.io.encode_png` bytes atomically (temporary file, then :func:`os.replace`)."""
    return _atomic_write(Path(path), encode_png(image, bits))


def encode_npz(arrays: Dict[str, np.ndarray]) -> bytes:
    """``.npz`` bytes (uncompressed zip of ``.npy``), with fixed zip time stamps: deterministic."""
    import io

    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_STORED) as zf:
        for name, arr in arrays.items():
            member = io.BytesIO()
            np.lib.format.write_array(member, np.ascontiguousarray(arr), allow_pickle=False)
            zf.writestr(zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0)), member.getvalue())
    return buf.getvalue()


def _json_bytes(obj) -> bytes:
    return (json.dumps(obj, sort_keys=True, indent=1) + "\n").encode()


# ----------------------------------------------------------------------------------------------
# The dataset
# ----------------------------------------------------------------------------------------------


@contextmanager
def one_thread() -> Iterator[None]:
    """Run the block on one intra-op torch thread (reductions then add in a fixed order)."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def _seed_int(seq: np.random.SeedSequence) -> int:
    return int(seq.generate_state(1, dtype=np.uint64)[0] >> np.uint64(1))


@dataclass
class DegradationDataset(torch.utils.data.Dataset):
    """Sharp images of a folder, each blurred ``per_image`` times by one camera motion and noised.

    Sample ``i`` uses image ``i // per_image`` (of :func:`list_sources`, sorted) and is a pure
    function of ``(seed, i)`` and the settings: its motion and noise parameters come from
    ``numpy.random.default_rng(SeedSequence([seed, i]).spawn(2)[0])``, its noise pixels from a
    CPU :class:`torch.Generator` seeded from the second child; it is computed on one torch thread.

    Args:
        root: folder of sharp images (any file Pillow reads; others raise
            :class:`SourceImageError` when their samples are asked for).
        per_image: samples per image, ``>= 1``.
        seed: integer seed of the whole dataset.
        motion: ``"synthetic"`` (:class:`SyntheticShake` with the default distribution), a
            sequence of IMU log paths (:class:`LogWindows`), or a motion source object (with
            ``sample(rng) -> MotionDraw`` and ``settings() -> dict``).
        size: ``(H, W)`` to centre-crop and resize every image to (:func:`fit_image`); ``None``
            = each image's own size.
        forward: a name of :data:`FORWARD_MODELS`.
        grid: ``(gh, gw)`` cells of the field.
        noise: :class:`NoiseDistribution`.
        camera: camera profile name or path (:meth:`~torchdeblur.camera.Camera.from_profile`):
            its focal length and field of view over the longer image side; ``cam_R_imu`` is
            identity (the motions are in camera axes), readout time is drawn per sample.
        bits: 8 or 16: the sharp image is quantised to it before blurring, as it is written.
        linear: ``True`` (default): blur and noise act in linear light, where blur is a sum of
            light and sensor noise is Poisson-Gaussian: a source read as sRGB-encoded (every
            8/16-bit file without a linear tag, :attr:`~torchdeblur.io.PhotoInfo.linear`) is
            linearised (:func:`~torchdeblur.color.srgb_to_linear`), blurred, noised and
            re-encoded, so the pairs are what :func:`torchdeblur.restore` with
            ``linear="auto"`` models; a source tagged linear stays linear. ``False``: blur and
            noise act on the encoded values (the seed's way).

    Returns (``dataset[i]``):
        dict with ``"id"`` (str), ``"index"``, ``"source"`` (path relative to ``root``),
        ``"sharp"`` and ``"blurred"`` ``(C, H, W)`` float32 in [0, 1], ``"field"``
        (:class:`~torchdeblur.field.PSFField`, kernels ``(gh, gw, k, k)``), ``"observed_field"``
        (the field with the drawn clock offset and timing noise), ``"noise"`` (the drawn
        parameters), ``"meta"`` (JSON-ready: everything drawn) and ``"seconds"`` (time spent in
        ``read``, ``motion``, ``psf``, ``blur``, ``noise``; not part of the sample's bytes).
        A :class:`~torchdeblur.field.PSFField` does not collate: give a
        :class:`~torch.utils.data.DataLoader` a ``collate_fn``.

    Raises:
        IndexError: ``i`` outside ``[0, len)``.
        SourceImageError: the image of sample ``i`` cannot be read.

    Example:
        >>> import tempfile
        >>> from torchdeblur.io import write_image
        >>> root = Path(tempfile.mkdtemp())
        >>> _ = write_image(root / "a.png", torch.rand(3, 24, 32, generator=torch.Generator().manual_seed(0)))
        >>> ds = DegradationDataset(root, per_image=2, seed=7)
        >>> s = ds[1]
        >>> len(ds), s["id"], s["blurred"].shape, bool(torch.equal(s["blurred"], ds[1]["blurred"]))
        (2, '00000001', torch.Size([3, 24, 32]), True)
        >>> import shutil; shutil.rmtree(root)
    """

    root: PathLike
    per_image: int = 1
    seed: int = 0
    motion: object = "synthetic"
    size: Optional[Tuple[int, int]] = None
    forward: str = "projective"
    grid: Tuple[int, int] = (3, 4)
    noise: NoiseDistribution = dc_field(default_factory=NoiseDistribution)
    camera: str = "generic"
    bits: int = 8
    linear: bool = True

    def __post_init__(self):
        self.root = Path(self.root)
        self.sources = list_sources(self.root)
        self.per_image = check_int(self.per_image, "per_image", minimum=1)
        self.seed = check_int(self.seed, "seed")
        if isinstance(self.motion, str):
            check_choice(self.motion, ("synthetic",), "motion")
            self.motion = SyntheticShake()
        elif isinstance(self.motion, (list, tuple)):
            self.motion = LogWindows(self.motion)
        self.size = None if self.size is None else check_pair(self.size, "size")
        check_choice(self.forward, tuple(FORWARD_MODELS), "forward")
        self.grid = check_pair(self.grid, "grid")
        check_choice(self.bits, (8, 16), "bits")
        check_choice(self.linear, (True, False), "linear")
        self._profile = Camera.from_profile(self.camera)
        self._cache: Tuple[Optional[str], Optional[torch.Tensor], bool] = (None, None, False)
        self._settings: Optional[dict] = None

    def __len__(self) -> int:
        return len(self.sources) * self.per_image

    def settings(self) -> dict:
        """Everything that decides the bytes of the samples, JSON-ready (``dataset.json``); computed once."""
        if self._settings is None:
            self._settings = self._describe()
        return self._settings

    def _describe(self) -> dict:
        listing = hashlib.sha256()
        for name in self.sources:
            listing.update(f"{name}\t{(self.root / name).stat().st_size}\n".encode())
        p = self._profile
        return json.loads(json.dumps({
            "format": FORMAT_VERSION,
            "seed": self.seed,
            "per_image": self.per_image,
            "size": None if self.size is None else list(self.size),
            "bits": self.bits,
            "linear": self.linear,
            "forward": self.forward,
            "grid": list(self.grid),
            "camera": {"profile": self.camera, "focal_length_mm": p.focal_length_mm, "pixel_size_mm": p.pixel_size_mm,
                       "sensor_size": list(p.image_size),
                       **({} if p.focal_length_px is None else {"focal_length_px": p.focal_length_px})},
            "motion": self.motion.settings(),
            "noise": self.noise.to_dict(),
            "sources": {"count": len(self.sources), "sha256": listing.hexdigest()},
        }))

    def sample_id(self, index: int) -> str:
        """The id of sample ``index``: zero-padded to 8 digits."""
        return f"{index:08d}"

    def source_of(self, index: int) -> str:
        """Path (relative to ``root``) of the image of sample ``index``."""
        return self.sources[index // self.per_image]

    def _image(self, name: str) -> Tuple[torch.Tensor, bool]:
        """The quantised sharp image of source ``name`` and whether its file is tagged linear."""
        from ..photo.io import read_image

        if self._cache[0] != name:
            try:
                image, info = read_image(self.root / name)
            except (InputValueError, OSError) as exc:
                raise SourceImageError(str(exc).replace(str(self.root) + os.sep, "")) from None
            self._cache = (name, quantize(fit_image(image, self.size), self.bits), info.linear)
        return self._cache[1], self._cache[2]

    def _camera_for(self, size: Tuple[int, int], readout: float) -> Camera:
        p = self._profile
        if p.focal_length_px is not None:  # a profile in pixels (an OpenCV K): the pixels scale with the image
            return Camera(focal_length_px=p.focal_length_px * max(size) / max(p.image_size), image_size=size,
                          readout_time=readout, name=p.name)
        pitch = p.pixel_size_mm * max(p.image_size) / max(size)
        return Camera(focal_length_mm=p.focal_length_mm, pixel_size_mm=pitch, image_size=size, readout_time=readout,
                      name=p.name)

    def __getitem__(self, index: int) -> dict:
        import time

        from ..psf.paths import psf_field

        if not 0 <= index < len(self):
            raise IndexError(f"sample index {index} outside [0, {len(self)})")
        seconds = {}
        t = time.perf_counter()
        name = self.source_of(index)
        with one_thread():
            sharp, tagged_linear = self._image(name)
            linearise = self.linear and not tagged_linear
            seconds["read"] = time.perf_counter() - t
            motion_seq, noise_seq = np.random.SeedSequence([self.seed, index]).spawn(2)
            rng = np.random.default_rng(motion_seq)
            t = time.perf_counter()
            draw = self.motion.sample(rng)
            noise_params = self.noise.sample(rng)
            seconds["motion"] = time.perf_counter() - t
            t = time.perf_counter()
            cam = self._camera_for(tuple(sharp.shape[-2:]), draw.readout_time)
            field = psf_field(draw.log, cam, draw.exposure, grid=self.grid, distance=draw.distance)
            observed = psf_field(draw.log, replace(cam, time_offset=draw.time_offset), draw.exposure, grid=self.grid,
                                 distance=draw.distance, gyro_time_shift=draw.timing_shift)
            seconds["psf"] = time.perf_counter() - t
            t = time.perf_counter()
            light = srgb_to_linear(sharp) if linearise else sharp
            blurred = FORWARD_MODELS[self.forward](light, field, draw, cam)
            seconds["blur"] = time.perf_counter() - t
            t = time.perf_counter()
            generator = torch.Generator("cpu").manual_seed(_seed_int(noise_seq))
            blurred = _apply_noise(blurred, noise_params, generator)
            if linearise:
                blurred = linear_to_srgb(blurred).clamp(0.0, 1.0)
            seconds["noise"] = time.perf_counter() - t
        meta = {
            "id": self.sample_id(index),
            "index": index,
            "seed": self.seed,
            "source": name,
            "variant": index % self.per_image,
            "image_size": list(sharp.shape[-2:]),
            "channels": int(sharp.shape[0]),
            "motion": draw.params,
            "exposure_s": [draw.exposure[0], draw.exposure[1]],
            "exposure_time_s": draw.exposure[1] - draw.exposure[0],
            "readout_time_s": draw.readout_time,
            "observed": {"time_offset_s": draw.time_offset, "timing_shift_s": list(draw.timing_shift)},
            "noise": noise_params,
            "linear_light": linearise,
            "forward": self.forward,
            "grid": list(self.grid),
            "camera": {"focal_px": cam.focal_px, "principal_point": [float(v) for v in cam.K[:2, 2]]},
            "field": {"kernel_size": field.kernel_size, "samples": field.meta["samples"],
                      "max_displacement_px": field.meta["max_displacement_px"]},
        }
        return {"id": meta["id"], "index": index, "source": name, "sharp": sharp, "blurred": blurred, "field": field,
                "observed_field": observed, "noise": noise_params, "meta": json.loads(json.dumps(meta)), "seconds": seconds}


# ----------------------------------------------------------------------------------------------
# Writing a dataset
# ----------------------------------------------------------------------------------------------


def write_sample(dataset: DegradationDataset, index: int, out: PathLike) -> dict:
    """Compute sample ``index`` and write its four files atomically into ``out``.

    Returns:
        ``{"status": "ok", "record": <manifest line as dict>, "seconds": {...}}`` or, for an
        unreadable source image, ``{"status": "skipped", "index", "source", "reason"}``.
    """
    import time

    out = Path(out)
    try:
        sample = dataset[index]
    except SourceImageError as exc:
        return {"status": "skipped", "index": index, "source": dataset.source_of(index), "reason": str(exc)}
    t = time.perf_counter()
    sid = sample["id"]
    names = {"sharp": f"{sid}_sharp.png", "blurred": f"{sid}_blurred.png", "field": f"{sid}_field.npz", "meta": f"{sid}.json"}
    meta = dict(sample["meta"], files=names, settings_sha256=hashlib.sha256(_json_bytes(dataset.settings())).hexdigest())
    write_png(out / names["sharp"], sample["sharp"], dataset.bits)
    write_png(out / names["blurred"], sample["blurred"], dataset.bits)
    h, w = sample["field"].image_size
    _atomic_write(out / names["field"], encode_npz({
        "kernels": sample["field"].kernels.to(torch.float32).numpy(),
        "observed_kernels": sample["observed_field"].kernels.to(torch.float32).numpy(),
        "image_size": np.array([h, w], dtype=np.int64),
    }))
    _atomic_write(out / names["meta"], _json_bytes(meta))
    seconds = dict(sample["seconds"], write=time.perf_counter() - t)
    record = {"id": sid, "index": index, "source": sample["source"], **names}
    return {"status": "ok", "record": record, "seconds": seconds}


def _write_manifest(out: Path, done: Dict[int, dict]) -> None:
    """Rewrite ``manifest.jsonl`` atomically: one line per finished sample, in index order."""
    _atomic_write(out / "manifest.jsonl", "".join(_line(done[i]) for i in sorted(done)).encode())


def _read_manifest(out: Path, expected: int) -> Dict[int, dict]:
    """The complete samples of a manifest: parseable lines whose four files exist, by index."""
    path = out / "manifest.jsonl"
    done: Dict[int, dict] = {}
    if not path.exists():
        return done
    for line in path.read_text().splitlines():
        try:
            rec = json.loads(line)
            index = int(rec["index"])
            files = [rec[k] for k in ("sharp", "blurred", "field", "meta")]
        except (ValueError, KeyError, TypeError):
            continue  # a line cut short by a kill
        if 0 <= index < expected and all((out / f).is_file() for f in files):
            done[index] = rec
    return done


def _line(record: dict) -> str:
    return json.dumps(record, sort_keys=True) + "\n"


def _prepare_out(out: Path, settings: dict, force: bool) -> None:
    """Check that the folder ``out`` holds this run's data (or nothing); clear it with ``force``.
    Called with ``out/.lock`` held."""
    info = out / "dataset.json"
    ours = ("manifest.jsonl", "dataset.json")
    if force:
        for p in out.iterdir():
            if p.is_file() and (p.name in ours or p.name.endswith((".tmp", "_sharp.png", "_blurred.png", "_field.npz"))
                                or (p.suffix == ".json" and p.stem.isdigit())):
                p.unlink()
    if not info.exists() and any(p.name != ".lock" for p in out.iterdir()):
        raise DatasetMismatchError(
            f"output folder {out} is not empty and holds no dataset.json: it is not a dataset of this tool; "
            "choose an empty or new folder, or pass --force (force=True) to write into it")
    if info.exists():
        try:
            there = json.loads(info.read_text())["settings"]
        except (ValueError, KeyError, TypeError) as exc:
            raise DatasetMismatchError(f"{info} cannot be read ({exc}); pass --force (force=True) to start over") from None
        if there != settings:
            keys = sorted(k for k in set(there) | set(settings) if there.get(k) != settings.get(k))
            detail = "; ".join(f"{k}: {json.dumps(there.get(k))[:80]} there, {json.dumps(settings.get(k))[:80]} here" for k in keys)
            raise DatasetMismatchError(
                f"output folder {out} holds another run's data ({detail}); pass --force (force=True) to start over, "
                "or choose another folder")
    for p in out.iterdir():
        if p.name.startswith(".") and p.name.endswith(".tmp"):
            p.unlink()  # left by a killed run


@contextmanager
def _exclusive(out: Path) -> Iterator[None]:
    """Hold ``out/.lock`` (POSIX ``flock``) for the block: two runs never write one folder at once."""
    try:
        import fcntl
    except ImportError:  # not POSIX: no lock
        yield
        return
    with open(out / ".lock", "a") as fh:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise DatasetMismatchError(f"another run is writing into {out} (it holds {out / '.lock'})") from None
        yield


_WORKER: dict = {}


def _init_worker(dataset: DegradationDataset, out: str) -> None:
    torch.set_num_threads(1)
    _WORKER["dataset"], _WORKER["out"] = dataset, out


def _work(index: int) -> dict:
    return write_sample(_WORKER["dataset"], index, _WORKER["out"])


def _run_local(dataset: DegradationDataset, out: Path, pending: List[int], workers: int) -> Iterator[dict]:
    if workers == 1:
        for i in pending:
            yield write_sample(dataset, i, out)
        return
    import multiprocessing

    # fork where there is one (workers start in milliseconds, not seconds of importing torch)
    ctx = multiprocessing.get_context("fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn")
    with ctx.Pool(workers, initializer=_init_worker, initargs=(dataset, str(out))) as pool:
        yield from pool.imap(_work, pending, chunksize=1)


class _RayWriter:
    """The Ray Data actor: holds one dataset (logs read once) and writes the samples of a batch."""

    def __init__(self, dataset: DegradationDataset, out: str):
        torch.set_num_threads(1)
        self.dataset, self.out = dataset, out

    def __call__(self, batch: Dict[str, np.ndarray]) -> Dict[str, np.ndarray]:
        results = [write_sample(self.dataset, int(i), self.out) for i in batch["index"]]
        return {"result": np.array([json.dumps(r) for r in results], dtype=object)}


def _run_ray(dataset: DegradationDataset, out: Path, pending: List[int], workers: int,
             address: Optional[str]) -> Iterator[dict]:
    try:
        import ray
        import ray.data
    except ImportError as exc:
        raise ImportError(f"--engine ray needs Ray Data: pip install 'torchdeblur[ray]' ({exc})") from None
    if not ray.is_initialized():
        ray.init(address=address, include_dashboard=False, log_to_driver=False)
    ctx = ray.data.DataContext.get_current()
    ctx.execution_options.preserve_order = True
    ctx.enable_progress_bars = False
    items = ray.data.from_items([{"index": i} for i in pending])
    results = items.map_batches(_RayWriter, fn_constructor_args=(dataset, str(out)), batch_size=dataset.per_image,
                                compute=ray.data.ActorPoolStrategy(size=workers), num_cpus=1, batch_format="numpy")
    for row in results.iter_rows():
        yield json.loads(row["result"])


ENGINES = ("local", "ray")
"""Engines of :func:`generate`."""


def generate(
    dataset: DegradationDataset,
    out: PathLike,
    *,
    engine: str = "local",
    workers: int = 1,
    force: bool = False,
    ray_address: Optional[str] = None,
    progress: Optional[bool] = None,
) -> dict:
    """Write every sample of ``dataset`` into ``out`` in the format of the module docstring; resume.

    Samples already listed in ``out/manifest.jsonl`` (with their files) are not redone; a
    line cut short by a kill and files without a line are redone; the manifest is rewritten
    sorted by index at the end, and ``dataset.json`` gets the summary.

    Args:
        dataset: what to write.
        out: output folder (created).
        engine: ``"local"`` (``workers`` processes; 1 = this process) or ``"ray"`` (Ray Data
            ``map_batches`` over ``workers`` actors of one CPU each). Ray connects to
            ``ray_address``, else to ``RAY_ADDRESS`` (``ray.init``'s rule), else starts a local
            instance; an already initialised Ray is used as it is. On a cluster, ``out`` and the
            source folder must be on a file system every node sees.
        workers: ``>= 1``.
        force: delete this tool's files in ``out`` first (starts over).
        ray_address: e.g. ``"ray://head:10001"`` or ``"auto"``.
        progress: tqdm bar with samples/s on stderr; ``None`` = when stderr is a terminal.

    Returns:
        The summary: ``{"complete", "samples", "expected", "sources", "skipped", "written",
        "seconds", "samples_per_second"}`` (``written`` and the timings are of this call only and
        not stored).

    Raises:
        DatasetMismatchError: ``out`` holds another run's data (other settings), or is a
            non-empty folder that is not a dataset, and ``force`` is false; another run is
            writing into ``out`` (it holds ``out/.lock``).
    """
    check_choice(engine, ENGINES, "engine")
    workers = check_int(workers, "workers", minimum=1)
    out = Path(out)
    settings = dataset.settings()
    if out.exists() and not out.is_dir():
        raise DatasetMismatchError(f"output {out} exists and is not a folder")
    out.mkdir(parents=True, exist_ok=True)
    with _exclusive(out):  # before anything in out is checked or removed: a running writer's files stay
        _prepare_out(out, settings, force)
        return _generate(dataset, out, settings, engine, workers, ray_address, progress)


def _generate(dataset: DegradationDataset, out: Path, settings: dict, engine: str, workers: int,
              ray_address: Optional[str], progress: Optional[bool]) -> dict:
    import time

    from tqdm.auto import tqdm

    info = out / "dataset.json"
    if not info.exists():
        _atomic_write(info, _json_bytes({"format": FORMAT_VERSION, "settings": settings, "summary": {"complete": False}}))
    done = _read_manifest(out, len(dataset))
    _write_manifest(out, done)
    pending = [i for i in range(len(dataset)) if i not in done]
    skipped: Dict[str, str] = {}
    start = time.perf_counter()
    written = 0
    runs = iter(())  # nothing left to do: no engine is started
    if pending:
        runs = _run_local(dataset, out, pending, workers) if engine == "local" else _run_ray(dataset, out, pending, workers, ray_address)
    with open(out / "manifest.jsonl", "a") as manifest, \
            tqdm(total=len(pending), unit="sample", desc="dataset", disable=None if progress is None else not progress) as bar:
        for result in runs:
            if result["status"] == "ok":
                manifest.write(_line(result["record"]))
                manifest.flush()
                done[result["record"]["index"]] = result["record"]
                written += 1
            else:
                skipped[result["source"]] = result["reason"]
            bar.update()
    seconds = time.perf_counter() - start
    _write_manifest(out, done)
    summary = {
        "complete": len(done) + len(skipped) * dataset.per_image == len(dataset),
        "samples": len(done),
        "expected": len(dataset),
        "sources": len(dataset.sources),
        "skipped": [{"source": s, "reason": skipped[s]} for s in sorted(skipped)],
    }
    _atomic_write(info, _json_bytes({"format": FORMAT_VERSION, "settings": settings, "summary": summary}))
    return dict(summary, written=written, seconds=seconds, samples_per_second=written / seconds if seconds > 0 else 0.0)
