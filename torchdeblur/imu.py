"""IMU logs: gyroscope (and optional accelerometer, gravity) samples on one timeline, and readers.

:class:`ImuLog` is what the rest of torchdeblur consumes; :func:`read_imu` turns the files phones
and loggers write into one.

Convention:
    Every array is float64 NumPy and in the **IMU (device) frame**, as the device reports it
    (DESIGN section 3; the camera profile's ``cam_R_imu`` maps it into the camera frame later).
    ``time`` is in seconds, ``gyro`` in rad/s, ``accel`` in m/s² *total* (gravity included, as an
    accelerometer measures it), ``gravity`` in g (1 g = :data:`STANDARD_GRAVITY` = 9.80665 m/s²).
    All channels share one timeline (``time``); sensors logged on their own clocks or rates are
    put on the gyroscope's timeline by :meth:`ImuLog.from_streams`. :func:`read_imu` re-bases time
    so that the first sample is ``t = 0``; ``meta["time_origin"]`` says what that instant was on
    the source's clock.

    Signs: ``accel`` and ``gravity`` follow the *specific force* convention (at rest the
    accelerometer and the gravity channel point away from the earth), as Android, MATLAB Mobile
    and Gyroflow loggers report them, so ``accel - STANDARD_GRAVITY * gravity`` is the linear
    acceleration of the device. iOS (Sensor Logger) reports the negative of both; its reader
    flips them (``meta["accel_convention"]`` says so).

A sample interval counts as a *gap* when it is longer than ``gap_factor`` (default
:data:`DEFAULT_GAP_FACTOR` = 2.5) times the median interval: one dropped sample (2x) is not a
gap, two are. Motion is not integrated across a gap (:meth:`ImuLog.require_span`).
"""

from __future__ import annotations

import math
import os
import re
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Dict, List, Mapping, NamedTuple, Optional, Tuple, Union

import numpy as np
import torch

from ._check import check_choice, check_type
from .errors import (
    ExposureError,
    ImuFormatError,
    InputTypeError,
    InputValueError,
    ShapeError,
    TorchDeblurWarning,
)

__all__ = [
    "ImuLog",
    "read_imu",
    "gcsv_orientation_matrix",
    "IMU_FORMATS",
    "STANDARD_GRAVITY",
    "DEFAULT_GAP_FACTOR",
]

STANDARD_GRAVITY = 9.80665
"""Standard gravity, m/s² per g."""

DEFAULT_GAP_FACTOR = 2.5
"""An interval longer than this many median sample intervals is a gap."""

_GYRO_DEG_S_LIMIT = 35.0  # rad/s; 2000 deg/s, the full range of phone gyroscopes, is 34.9 rad/s
_NS_LIMIT = 2**62  # nanosecond timestamps beyond this (146 years) are refused, so differences fit int64

PathLike = Union[str, "os.PathLike[str]"]


# --------------------------------------------------------------------------------------------
# private checks (generic enough for _check.py; kept here, see the report)
# --------------------------------------------------------------------------------------------


def _as_float_array(x: Any, name: str) -> np.ndarray:
    """A float64 copy of a numeric array-like; refuses bool, complex, strings and dates."""
    if x is None:
        raise InputTypeError(f"`{name}` must be a numeric array, got None")
    if isinstance(x, torch.Tensor):
        if x.is_complex() or x.dtype == torch.bool:
            raise InputTypeError(f"`{name}` must be a real numeric array, got a tensor of dtype {x.dtype}")
        return x.detach().cpu().to(torch.float64).numpy().copy()
    try:
        arr = np.asarray(x)
    except (TypeError, ValueError) as exc:  # ragged nested lists
        raise InputTypeError(
            f"`{name}` must be a numeric array, got {type(x).__name__} that NumPy cannot read: {exc}") from None
    kind = arr.dtype.kind
    if kind in "iuf":
        return arr.astype(np.float64, copy=True)
    if kind == "O":
        if any(v is None for v in arr.flat):  # NumPy would turn None into NaN
            raise InputTypeError(f"`{name}` must be a numeric array, got None entries")
        try:
            return arr.astype(np.float64)
        except (TypeError, ValueError, OverflowError) as exc:
            raise InputTypeError(
                f"`{name}` must be a numeric array, got {type(x).__name__} with non-numeric entries: {exc}") from None
    what = {"b": "booleans", "c": "complex numbers (the imaginary part would be lost)", "U": "strings",
            "S": "bytes", "M": "datetimes (convert to seconds first)", "m": "timedeltas (convert to seconds first)"}
    raise InputTypeError(f"`{name}` must be a real numeric array, got {what.get(kind, f'dtype {arr.dtype}')}")


def _fmt_row(row: np.ndarray) -> str:
    row = np.atleast_1d(row)
    return "[" + ", ".join(f"{v:.6g}" for v in row) + "]" if row.size > 1 else f"{row[0]:.6g}"


def _check_finite_rows(arr: np.ndarray, name: str, hint: str = "") -> None:
    """Raise :class:`InputValueError` naming the first index with NaN/Inf."""
    bad = ~np.isfinite(arr)
    if arr.ndim > 1:
        bad = bad.any(axis=tuple(range(1, arr.ndim)))
    if bad.any():
        rows = np.flatnonzero(bad)
        i = int(rows[0])
        raise InputValueError(
            f"`{name}` must be finite, got {_fmt_row(arr[i])} at index {i} ({rows.size} non-finite row(s) in all){hint}"
        )


def _check_increasing(t: np.ndarray, name: str, hint: str = "") -> None:
    """Raise :class:`InputValueError` naming the first index where ``t`` does not increase."""
    if t.size < 2:
        return
    with np.errstate(over="ignore", invalid="ignore"):
        bad = np.flatnonzero(~(np.diff(t) > 0))
    if bad.size:
        i = int(bad[0]) + 1
        dup = t[i] == t[i - 1]
        raise InputValueError(
            f"`{name}` must be strictly increasing, but {name}[{i}] = {float(t[i])!r} {'==' if dup else '<'} "
            f"{name}[{i - 1}] = {float(t[i - 1])!r} ({'duplicated timestamp' if dup else 'unsorted'}; "
            f"first bad index {i}, {bad.size} in all){hint}"
        )


def _check_real(value: Any, name: str) -> float:
    """``float(value)`` for a finite real scalar (Python, NumPy or 0-d tensor), else raise."""
    if isinstance(value, torch.Tensor) and value.numel() == 1 and not value.is_complex():
        value = value.item()
    if isinstance(value, np.ndarray) and value.ndim == 0 and value.dtype.kind in "iuf":
        value = value.item()
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise InputTypeError(f"`{name}` must be a real number, got {type(value).__name__}")
    out = float(value)
    if not math.isfinite(out):
        raise InputValueError(f"`{name}` must be a finite number, got {out}")
    return out


def _check_factor(factor: Any, name: str = "factor") -> float:
    f = _check_real(factor, name)
    if f <= 1.0:
        raise InputValueError(f"`{name}` must be > 1 (a multiple of the median sample interval), got {f}")
    return f


_REPAIR_HINT = "; ImuLog.sanitized(...) or read_imu(..., repair=True) sorts, drops duplicates and NaN rows"


def _validated(time: Any, gyro: Any, accel: Any, gravity: Any, names: Tuple[str, str, str, str],
               hint: str = _REPAIR_HINT) -> tuple:
    """Convert and check the four arrays of one timeline; return them (read-only float64)."""
    n_time, n_gyro, n_accel, n_gravity = names
    t = _as_float_array(time, n_time)
    if t.ndim != 1:
        raise ShapeError(f"`{n_time}` must have shape (N,), got {t.shape}")
    if t.size == 0:
        raise ShapeError(f"`{n_time}` must hold at least 1 sample, got shape {t.shape}")
    n = t.size
    out = [t]
    for arr, name in ((gyro, n_gyro), (accel, n_accel), (gravity, n_gravity)):
        if arr is None and name != n_gyro:
            out.append(None)
            continue
        a = _as_float_array(arr, name)
        if a.shape != (n, 3):
            raise ShapeError(f"`{name}` must have shape (N, 3) with N = {n} (the length of `{n_time}`), got {a.shape}")
        out.append(a)
    for a, name in zip(out, names):
        if a is not None:
            _check_finite_rows(a, name, hint)
    _check_increasing(t, n_time, hint)
    for a in out:
        if a is not None:
            a.flags.writeable = False
    return tuple(out)


def _warn(msg: str, stacklevel: int = 3) -> None:
    warnings.warn(msg, TorchDeblurWarning, stacklevel=stacklevel + 1)


def _warn_units(gyro: np.ndarray, accel: Optional[np.ndarray], gravity: Optional[np.ndarray], stacklevel: int) -> None:
    """Warn where the values look like the wrong unit (deg/s gyro, m/s² gravity, g accel)."""
    with np.errstate(over="ignore", invalid="ignore"):
        peak = float(np.max(np.abs(gyro)))
        if peak > _GYRO_DEG_S_LIMIT:
            _warn(
                f"`gyro` reaches |{peak:.4g}| rad/s, above {_GYRO_DEG_S_LIMIT:g} rad/s (2000 deg/s, the range of phone "
                "gyroscopes): it looks like deg/s; convert with np.deg2rad(gyro)", stacklevel)
        if gravity is not None:
            g = float(np.median(np.linalg.norm(gravity, axis=1)))
            if 4.0 <= g <= 20.0:
                _warn(f"`gravity` has median norm {g:.4g}: it looks like m/s², but gravity is in g; divide by "
                      f"{STANDARD_GRAVITY}", stacklevel)
            elif not 0.5 <= g <= 1.5:
                _warn(f"`gravity` has median norm {g:.4g}, expected about 1 (gravity is in g)", stacklevel)
        if accel is not None:
            a = float(np.median(np.linalg.norm(accel, axis=1)))
            if 0.5 <= a <= 2.0:
                _warn(f"`accel` has median norm {a:.4g}: it looks like g, but accel is in m/s²; multiply by "
                      f"{STANDARD_GRAVITY}", stacklevel)
            elif a < 0.5:
                _warn(f"`accel` has median norm {a:.4g} m/s²: it looks like user acceleration with gravity removed, "
                      "but accel is the total (gravity included, about 9.8 m/s² at rest)", stacklevel)


def _gap_intervals(t: np.ndarray, factor: float) -> np.ndarray:
    """``(G, 2)`` array of ``(t[i], t[i + 1])`` where ``t[i + 1] - t[i] > factor * median dt``."""
    if t.size < 2:
        return np.empty((0, 2))
    with np.errstate(over="ignore", invalid="ignore"):
        dt = np.diff(t)
        idx = np.flatnonzero(dt > factor * np.median(dt))
    return np.stack([t[idx], t[idx + 1]], axis=1)


def _interp_rows(x: np.ndarray, xp: np.ndarray, fp: np.ndarray) -> np.ndarray:
    """Linear interpolation of each column of ``fp`` (M, 3) from ``xp`` (M,) to ``x`` (N,)."""
    if xp.shape == x.shape and np.array_equal(xp, x):
        return fp.copy()
    with np.errstate(over="ignore", invalid="ignore"):
        return np.stack([np.interp(x, xp, fp[:, j]) for j in range(fp.shape[1])], axis=1)


def _repair_index(t: np.ndarray, arrays: List[np.ndarray]) -> Tuple[np.ndarray, Dict[str, int]]:
    """Indices that sort ``t``, drop non-finite rows and duplicated timestamps (first one kept)."""
    finite = np.isfinite(t)
    for a in arrays:
        finite &= np.isfinite(a).all(axis=1)
    idx = np.flatnonzero(finite)
    tt = t[idx]
    unsorted = int(np.sum(np.diff(tt) < 0)) if tt.size > 1 else 0
    order = np.argsort(tt, kind="stable")
    idx, tt = idx[order], tt[order]
    dup = np.zeros(tt.size, dtype=bool)
    if tt.size > 1:
        dup[1:] = np.diff(tt) == 0
    idx = idx[~dup]
    counts = {"nonfinite": int(t.size - finite.sum()), "unsorted": unsorted, "duplicates": int(dup.sum()),
              "kept": int(idx.size), "total": int(t.size)}
    return idx, counts


def _repair_message(where: str, c: Dict[str, int]) -> Optional[str]:
    if not (c["nonfinite"] or c["unsorted"] or c["duplicates"]):
        return None
    return (f"{where}: dropped {c['nonfinite']} row(s) with NaN/Inf, sorted {c['unsorted']} out-of-order "
            f"timestamp(s), dropped {c['duplicates']} duplicated timestamp(s) (the first of each kept); "
            f"{c['kept']} of {c['total']} samples remain")


def _unpack_stream(pair: Any, name: str) -> Tuple[np.ndarray, np.ndarray]:
    if not isinstance(pair, (tuple, list)) or len(pair) != 2:
        raise InputTypeError(
            f"`{name}` must be a pair (time, values) of arrays (M,) and (M, 3), got {type(pair).__name__}")
    t, v, *_ = _validated(pair[0], pair[1], None, None, (f"{name}[0]", f"{name}[1]", "", ""), hint="")
    return t, v


def _align(t_g: np.ndarray, w: np.ndarray, others: Dict[str, Tuple[np.ndarray, np.ndarray]], gap_factor: float):
    """Put the ``others`` streams on the gyro timeline; see :meth:`ImuLog.from_streams`."""
    spans = {"gyro": (t_g[0], t_g[-1])}
    spans.update({k: (t[0], t[-1]) for k, (t, _) in others.items()})
    lo = max(a for a, _ in spans.values())
    hi = min(b for _, b in spans.values())
    listing = ", ".join(f"`{k}` spans [{a:.6g}, {b:.6g}] s" for k, (a, b) in spans.items())
    if lo > hi:
        raise InputValueError(f"the streams do not overlap in time: {listing}; are they on one clock?")
    keep = (t_g >= lo) & (t_g <= hi)
    cropped = int(t_g.size - keep.sum())
    in_gaps = np.zeros_like(keep)
    for t, _ in others.values():
        for a, b in _gap_intervals(t, gap_factor):
            in_gaps |= (t_g > a) & (t_g < b)
    dropped = int((keep & in_gaps).sum())
    keep &= ~in_gaps
    if not keep.any():
        raise InputValueError(
            f"no `gyro` sample lies in the span [{lo:.6g}, {hi:.6g}] s that all streams cover ({listing})")
    t = t_g[keep]
    values = {k: _interp_rows(t, tk, vk) for k, (tk, vk) in others.items()}
    sizes = {"gyro": t_g.size, **{k: tk.size for k, (tk, _) in others.items()}}
    info = {"cropped": cropped, "dropped_in_gaps": dropped,
            "streams": {k: {"samples": int(sizes[k]), "span": (float(a), float(b))} for k, (a, b) in spans.items()}}
    return t, w[keep], values, info


# --------------------------------------------------------------------------------------------
# ImuLog
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False, repr=False)
class ImuLog:
    """Gyroscope, and optionally accelerometer and gravity, samples on one timeline.

    The constructor checks and never repairs: use :meth:`sanitized` (or
    ``read_imu(..., repair=True)``) for logs with unsorted, duplicated or NaN samples. Arrays are
    copied to read-only float64; a single sample (``N = 1``) is allowed.

    Args:
        time: ``(N,)`` seconds, strictly increasing.
        gyro: ``(N, 3)`` angular velocity, rad/s.
        accel: ``(N, 3)`` total acceleration (gravity included), m/s², or ``None``.
        gravity: ``(N, 3)`` gravity vector, g, or ``None``.
        meta: where the log came from (``format``, ``source``, ``time_origin``, ...); copied.

    Raises:
        ShapeError: an array has the wrong shape (message names it and the shape).
        InputValueError: NaN/Inf (names the index), ``time`` not strictly increasing (names the
            first bad index).
        InputTypeError: non-numeric, boolean or complex arrays; ``meta`` not a mapping.

    Warns:
        TorchDeblurWarning: ``gyro`` above 35 rad/s (looks like deg/s), ``gravity`` with median
            norm near 9.8 (looks like m/s²), ``accel`` with median norm near 1 (looks like g) or
            near 0 (gravity removed).

    Convention:
        IMU (device) frame as the device reports it; seconds, rad/s, m/s² (total), g. All arrays
        share ``time``. See the module docstring for the sign of ``accel`` and ``gravity``.

    Example:
        >>> import numpy as np
        >>> t = np.arange(5) / 100.0
        >>> log = ImuLog(time=t, gyro=np.zeros((5, 3)))
        >>> len(log), round(log.rate, 9), log.accel is None
        (5, 100.0, True)
        >>> log.require_span(0.0, 0.02)
        >>> ImuLog(time=[0.0, 0.0], gyro=np.zeros((2, 3)))  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        torchdeblur.errors.InputValueError: `time` must be strictly increasing, but time[1] = 0.0 == time[0] = 0.0 ...
    """

    time: np.ndarray
    gyro: np.ndarray
    accel: Optional[np.ndarray] = None
    gravity: Optional[np.ndarray] = None
    meta: Optional[Mapping[str, Any]] = None

    def __post_init__(self) -> None:
        t, w, a, g = _validated(self.time, self.gyro, self.accel, self.gravity, ("time", "gyro", "accel", "gravity"))
        if self.meta is not None and not isinstance(self.meta, Mapping):
            raise InputTypeError(f"`meta` must be a mapping (dict) or None, got {type(self.meta).__name__}")
        for key, value in (("time", t), ("gyro", w), ("accel", a), ("gravity", g), ("meta", dict(self.meta or {}))):
            object.__setattr__(self, key, value)
        _warn_units(w, a, g, stacklevel=4)

    def _derive(self, **changes: Any) -> "ImuLog":
        """A new log from already-validated arrays (no unit warnings a second time)."""
        new = object.__new__(type(self))
        for key in ("time", "gyro", "accel", "gravity", "meta"):
            value = changes.get(key, getattr(self, key))
            if isinstance(value, np.ndarray):
                value = np.array(value, dtype=np.float64)
                value.flags.writeable = False
            elif key == "meta":
                value = dict(value)
            object.__setattr__(new, key, value)
        return new

    # ----- size and rate -----

    def __len__(self) -> int:
        return int(self.time.size)

    def __repr__(self) -> str:
        chans = ", ".join(k for k in ("gyro", "accel", "gravity") if getattr(self, k) is not None)
        rate = f", {self.rate:.4g} Hz" if len(self) > 1 else ""
        fmt = f", format={self.meta['format']!r}" if "format" in self.meta else ""
        return f"ImuLog({len(self)} samples, [{self.time[0]:.6g}, {self.time[-1]:.6g}] s{rate}, {chans}{fmt})"

    @property
    def duration(self) -> float:
        """``time[-1] - time[0]``, seconds (0 for a single sample)."""
        return float(self.time[-1] - self.time[0])

    @property
    def rate(self) -> float:
        """Median sample rate, Hz: ``1 / median(diff(time))``.

        Raises:
            InputValueError: the log has a single sample.
        """
        if len(self) < 2:
            raise InputValueError("`rate` needs at least 2 samples, the log has 1")
        return float(1.0 / np.median(np.diff(self.time)))

    def gaps(self, factor: float = DEFAULT_GAP_FACTOR) -> np.ndarray:
        """Intervals between consecutive samples longer than ``factor`` median intervals.

        Args:
            factor: > 1, in median sample intervals.

        Returns:
            ``(G, 2)`` array of ``(time[i], time[i + 1])``, seconds, one row per gap; the index
            of a gap's first sample is ``np.searchsorted(log.time, gaps[:, 0])``.

        Example:
            >>> log = ImuLog(time=[0.0, 0.01, 0.02, 0.10, 0.11], gyro=np.zeros((5, 3)))
            >>> log.gaps().tolist()
            [[0.02, 0.1]]
        """
        return _gap_intervals(self.time, _check_factor(factor))

    def require_span(
        self, start: float, end: float, name: str = "exposure", *, gap_factor: float = DEFAULT_GAP_FACTOR
    ) -> None:
        """Raise :class:`ExposureError` unless the log covers ``[start, end]`` without a gap.

        Args:
            start, end: seconds on this log's timeline, ``start <= end`` (equal: one instant).
            name: what the window is, for the message.
            gap_factor: > 1; a gap is an interval longer than that many median intervals.

        Raises:
            ExposureError: ``end < start``, the window reaches outside ``[time[0], time[-1]]``,
                or a gap overlaps it (the motion there is unknown: it is not integrated across).

        Example:
            >>> log = ImuLog(time=[0.0, 0.01, 0.02, 0.10, 0.11], gyro=np.zeros((5, 3)))
            >>> log.require_span(0.0, 0.02)
            >>> log.require_span(0.0, 0.05)  # doctest: +ELLIPSIS
            Traceback (most recent call last):
            ...
            torchdeblur.errors.ExposureError: `exposure` [0, 0.05] s crosses a gap in the IMU log ...
        """
        start, end = _check_real(start, f"{name} start"), _check_real(end, f"{name} end")
        factor = _check_factor(gap_factor, "gap_factor")
        window = f"`{name}` [{start:.6g}, {end:.6g}] s"
        if end < start:
            raise ExposureError(f"{window} is empty: its end is before its start")
        t0, t1 = float(self.time[0]), float(self.time[-1])
        if start < t0 or end > t1:
            side = []
            if start < t0:
                side.append(f"starts {t0 - start:.6g} s before the first sample")
            if end > t1:
                side.append(f"ends {end - t1:.6g} s after the last sample")
            origin = ""
            if "time_origin" in self.meta:
                origin = (f" (time is re-based: t = 0 is {self.meta['time_origin']!r} s on the source clock, "
                          "meta['time_origin'])")
            raise ExposureError(
                f"{window} is not covered by the IMU log, which spans [{t0:.6g}, {t1:.6g}] s{origin}: it "
                + " and ".join(side)
            )
        gaps = _gap_intervals(self.time, factor)
        hit = gaps[(gaps[:, 0] < end) & (gaps[:, 1] > start)] if gaps.size else gaps
        if hit.size:
            a, b = hit[0]
            dt = float(np.median(np.diff(self.time)))
            raise ExposureError(
                f"{window} crosses a gap in the IMU log from {a:.6g} s to {b:.6g} s ({b - a:.4g} s, "
                f"{(b - a) / dt:.3g}x the median sample interval); the motion there is unknown"
                + (f" ({len(hit)} gaps in the window)" if len(hit) > 1 else "")
            )

    # ----- derived logs -----

    def slice(self, start: float, end: float, margin: float = 0.0) -> "ImuLog":
        """The samples covering ``[start - margin, end + margin]``, on the same timeline.

        Keeps every sample inside the window and the nearest sample beyond each end (where the
        log has one), so the result covers the window wherever this log does: a window that
        passes :meth:`require_span` here passes it on the slice too.

        Args:
            start, end: seconds, ``start <= end``.
            margin: seconds >= 0 added on both sides (room for splines).

        Returns:
            ImuLog with the same ``meta``.

        Raises:
            ExposureError: ``end < start`` or the window does not overlap the log.

        Example:
            >>> log = ImuLog(time=np.arange(10) * 0.01, gyro=np.zeros((10, 3)))
            >>> log.slice(0.025, 0.045).time.round(3).tolist()
            [0.02, 0.03, 0.04, 0.05]
        """
        start, end = _check_real(start, "start"), _check_real(end, "end")
        margin = _check_real(margin, "margin")
        if margin < 0:
            raise InputValueError(f"`margin` must be >= 0, got {margin}")
        if end < start:
            raise ExposureError(f"the window [{start:.6g}, {end:.6g}] s is empty: `end` is before `start`")
        lo, hi = start - margin, end + margin
        t = self.time
        if hi < t[0] or lo > t[-1]:
            raise ExposureError(
                f"the window [{lo:.6g}, {hi:.6g}] s (margin included) does not overlap the IMU log, which spans "
                f"[{t[0]:.6g}, {t[-1]:.6g}] s"
            )
        i0 = max(int(np.searchsorted(t, lo, side="right")) - 1, 0)
        i1 = min(int(np.searchsorted(t, hi, side="left")) + 1, t.size)
        part = np.s_[i0:i1]
        return self._derive(
            time=t[part], gyro=self.gyro[part],
            accel=None if self.accel is None else self.accel[part],
            gravity=None if self.gravity is None else self.gravity[part],
        )

    def shifted(self, dt: float) -> "ImuLog":
        """The same log with ``time + dt`` (e.g. a measured IMU-to-camera clock offset).

        ``meta["time_shift"]`` accumulates the shifts, so a sample's time on the source clock
        stays ``meta["time_origin"] + time - meta["time_shift"]``.

        Example:
            >>> ImuLog(time=[0.0, 0.01], gyro=np.zeros((2, 3))).shifted(0.5).time.tolist()
            [0.5, 0.51]
        """
        dt = _check_real(dt, "dt")
        with np.errstate(over="ignore"):
            t = self.time + dt
        _check_finite_rows(t, "time + dt")
        _check_increasing(t, "time + dt", " (the shift is too large for float64 to keep the samples apart)")
        meta = dict(self.meta)
        meta["time_shift"] = float(meta.get("time_shift", 0.0)) + dt
        return self._derive(time=t, meta=meta)

    def to_csv(self, path: PathLike) -> Path:
        """Write the generic CSV of DESIGN section 5 (the timeline as is); :func:`read_imu` reads it back.

        Values are written with 17 significant digits, so the round trip is exact.

        Returns:
            the path written.
        """
        cols = ["time", "gyro_x", "gyro_y", "gyro_z"]
        data = [self.time[:, None], self.gyro]
        for label, arr in (("accel", self.accel), ("gravity", self.gravity)):
            if arr is not None:
                cols += [f"{label}_{a}" for a in "xyz"]
                data.append(arr)
        path = Path(path)
        np.savetxt(path, np.hstack(data), delimiter=",", header=",".join(cols), comments="", fmt="%.17g")
        return path

    # ----- other constructors -----

    @classmethod
    def from_streams(
        cls,
        gyro: Tuple[Any, Any],
        accel: Optional[Tuple[Any, Any]] = None,
        gravity: Optional[Tuple[Any, Any]] = None,
        *,
        meta: Optional[Mapping[str, Any]] = None,
        gap_factor: float = DEFAULT_GAP_FACTOR,
    ) -> "ImuLog":
        """Put sensors logged at their own times or rates onto the gyroscope's timeline.

        The result keeps the gyroscope samples inside the span that every stream covers (cropped
        to ``[max of starts, min of ends]``) and linearly interpolates the others there. Gyro
        samples that fall inside a gap of another stream are dropped rather than bridged, so the
        gap stays visible to :meth:`gaps` and :meth:`require_span`.

        Args:
            gyro: ``(t, w)``: ``(M,)`` seconds and ``(M, 3)`` rad/s.
            accel: ``(t, a)``: ``(K,)`` seconds and ``(K, 3)`` m/s² (total), or ``None``.
            gravity: ``(t, g)``: ``(L,)`` seconds and ``(L, 3)`` g, or ``None``.
            meta: copied into the log; ``meta["alignment"]`` records what was cropped/dropped.
            gap_factor: > 1, see :meth:`gaps`.

        Returns:
            ImuLog on (a subset of) the gyro timeline.

        Raises:
            InputValueError: the streams do not overlap (the message lists each stream's span),
                or a stream is unsorted / not finite (named ``gyro[0]``, ``accel[1]``, ...).
            ShapeError, InputTypeError: as the constructor.

        Convention:
            All streams must be on one clock, in seconds; no clock offset is estimated here.

        Example:
            >>> tg = np.arange(0.0, 1.0, 0.01)                    # gyro, 100 Hz
            >>> ta = np.arange(0.003, 1.2, 0.02)                  # accel, 50 Hz, other start
            >>> a = np.stack([9.8 + ta, ta * 0, ta * 0], axis=1)
            >>> log = ImuLog.from_streams(gyro=(tg, np.zeros((100, 3))), accel=(ta, a))
            >>> round(float(log.time[0]), 3), round(float(log.accel[0, 0] - log.time[0]), 12)
            (0.01, 9.8)
        """
        factor = _check_factor(gap_factor, "gap_factor")
        t_g, w = _unpack_stream(gyro, "gyro")
        others = {k: _unpack_stream(s, k) for k, s in (("accel", accel), ("gravity", gravity)) if s is not None}
        t, w, values, info = _align(t_g, w, others, factor)
        if meta is not None and not isinstance(meta, Mapping):
            raise InputTypeError(f"`meta` must be a mapping (dict) or None, got {type(meta).__name__}")
        meta = dict(meta or {})
        meta.setdefault("alignment", info)
        return cls(t, w, accel=values.get("accel"), gravity=values.get("gravity"), meta=meta)

    @classmethod
    def sanitized(
        cls,
        time: Any,
        gyro: Any,
        accel: Any = None,
        gravity: Any = None,
        meta: Optional[Mapping[str, Any]] = None,
    ) -> "ImuLog":
        """Repair then construct: sort by time, drop rows with NaN/Inf and duplicated timestamps.

        The first of duplicated timestamps is kept. A :class:`TorchDeblurWarning` says how many
        rows were sorted or dropped; ``meta["repair"]`` holds the counts.

        Raises:
            InputValueError: no valid sample remains. Otherwise as the constructor.

        Example:
            >>> import warnings
            >>> with warnings.catch_warnings(record=True) as caught:
            ...     warnings.simplefilter("always")
            ...     log = ImuLog.sanitized([0.0, 0.02, 0.01, 0.01], np.zeros((4, 3)))
            >>> log.time.tolist(), log.meta["repair"]["duplicates"], len(caught)
            ([0.0, 0.01, 0.02], 1, 1)
        """
        t = _as_float_array(time, "time")
        if t.ndim != 1:
            raise ShapeError(f"`time` must have shape (N,), got {t.shape}")
        arrays = {}
        for name, arr in (("gyro", gyro), ("accel", accel), ("gravity", gravity)):
            if arr is None and name != "gyro":
                continue
            a = _as_float_array(arr, name)
            if a.shape != (t.size, 3):
                raise ShapeError(
                    f"`{name}` must have shape (N, 3) with N = {t.size} (the length of `time`), got {a.shape}")
            arrays[name] = a
        if meta is not None and not isinstance(meta, Mapping):
            raise InputTypeError(f"`meta` must be a mapping (dict) or None, got {type(meta).__name__}")
        idx, counts = _repair_index(t, list(arrays.values()))
        if idx.size == 0:
            raise InputValueError(
                f"`time`, `gyro`, ...: no valid sample remains after dropping {counts['nonfinite']} row(s) "
                "with NaN/Inf")
        msg = _repair_message("ImuLog.sanitized", counts)
        if msg:
            _warn(msg, stacklevel=2)
        meta = dict(meta or {})
        meta["repair"] = counts
        return cls(t[idx], arrays["gyro"][idx], accel=arrays["accel"][idx] if "accel" in arrays else None,
                   gravity=arrays["gravity"][idx] if "gravity" in arrays else None, meta=meta)


# --------------------------------------------------------------------------------------------
# text tables with line numbers
# --------------------------------------------------------------------------------------------


class _Table(NamedTuple):
    source: str
    header: Optional[List[str]]
    lines: np.ndarray  # 1-based line number of each data row
    rows: List[List[str]]
    header_line: int = 0  # 1-based line number of the header row (0: none)


def _read_text(path: Path) -> str:
    data = path.read_bytes()
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ImuFormatError(f"{path}: not a UTF-8 text file ({exc.reason} at byte {exc.start})") from None
    if "\x00" in text:
        raise ImuFormatError(f"{path}: not a text file (it holds NUL bytes)")
    return text


def _split(line: str, delimiter: Optional[str]) -> List[str]:
    if delimiter is None:
        return line.replace(",", " ").split()
    return [f.strip().strip('"').strip() for f in line.split(delimiter)]


def _parse_table(source: str, text_lines: List[Tuple[int, str]], delimiter: Optional[str], header: bool,
                 skip_comments: bool = False) -> _Table:
    """Split numbered lines into fields; every data row must have as many fields as the first."""
    rows: List[List[str]] = []
    lines: List[int] = []
    head: Optional[List[str]] = None
    head_ln = 0
    width = None
    for ln, raw in text_lines:
        line = raw.strip()
        if not line or (skip_comments and line.startswith("#")):
            continue
        fields = _split(line, delimiter)
        if header and head is None:
            head, head_ln = [f.lower() for f in fields], ln
            width = len(head)
            continue
        if width is None:
            width = len(fields)
        if len(fields) != width:
            expect = f" ({', '.join(head)})" if head else ""
            raise ImuFormatError(
                f"{source}, line {ln}: expected {width} fields{expect}, got {len(fields)} "
                f"({'truncated row?' if len(fields) < width else 'extra fields?'})"
            )
        rows.append(fields)
        lines.append(ln)
    if header and head is None:
        raise ImuFormatError(f"{source}: empty file (no header row)")
    if not rows:
        raise ImuFormatError(f"{source}: no data rows{' after the header' if header else ''} (empty file?)")
    return _Table(source, head, np.asarray(lines, dtype=np.int64), rows, head_ln)


def _numbered(text: str, start: int = 1) -> List[Tuple[int, str]]:
    return list(enumerate(text.replace("\r\n", "\n").replace("\r", "\n").split("\n"), start=start))


def _floats(table: _Table, j: int, label: str) -> np.ndarray:
    """Column ``j`` as float64; an unparsable entry raises naming the line and column."""
    tokens = [row[j] for row in table.rows]
    try:
        return np.asarray(tokens, dtype=np.float64)
    except (ValueError, OverflowError):
        pass
    out = np.empty(len(tokens))
    for i, tok in enumerate(tokens):
        try:
            out[i] = float(tok)
        except (ValueError, OverflowError):
            what = "empty value" if not tok else f"{tok[:40]!r} is not a number"
            raise ImuFormatError(f"{table.source}, line {table.lines[i]}, column {label!r}: {what}") from None
    return out


_INT_RE = re.compile(r"[+-]?\d+")


def _nanoseconds(table: _Table, j: int, label: str) -> np.ndarray:
    """Column ``j`` as int64 nanoseconds (integers, or floats such as ``1.2E15``)."""
    tokens = [row[j] for row in table.rows]
    out = np.empty(len(tokens), dtype=np.int64)
    for i, tok in enumerate(tokens):
        try:
            v = int(tok) if _INT_RE.fullmatch(tok) else float(tok)
        except (ValueError, OverflowError):
            what = "empty value" if not tok else f"{tok[:40]!r} is not a number"
            raise ImuFormatError(f"{table.source}, line {table.lines[i]}, column {label!r}: {what}") from None
        if not (isinstance(v, int) or math.isfinite(v)) or not -_NS_LIMIT < v < _NS_LIMIT:
            raise ImuFormatError(
                f"{table.source}, line {table.lines[i]}, column {label!r}: timestamp {tok[:40]!r} is out of range "
                f"for nanoseconds (|t| < 2**62)")
        if isinstance(v, float) and v != round(v) and abs(v) < 1e12:
            raise ImuFormatError(
                f"{table.source}, line {table.lines[i]}, column {label!r}: {tok[:40]!r} is not a whole number of "
                "nanoseconds (is this column in seconds?)")
        out[i] = int(round(v))
    return out


def _vectors(table: _Table, cols: List[int], labels: List[str]) -> np.ndarray:
    return np.stack([_floats(table, j, lab) for j, lab in zip(cols, labels)], axis=1)


def _columns_by_name(table: _Table, wanted: Dict[str, List[str]], required: Tuple[str, ...]) -> Dict[str, List[int]]:
    """Map each group (e.g. ``"gyro": ["gyro_x", "gyro_y", "gyro_z"]``) to its column indices."""
    head = table.header or []
    seen: Dict[str, int] = {}
    for j, name in enumerate(head):
        if name in seen:
            raise ImuFormatError(f"{table.source}, line {table.header_line}: column {name!r} appears twice "
                                 f"(columns {seen[name] + 1} and {j + 1})")
        seen[name] = j
    found: Dict[str, List[int]] = {}
    for group, names in wanted.items():
        present = [n for n in names if n in seen]
        if not present and group not in required:
            continue
        missing = [n for n in names if n not in seen]
        if missing:
            raise ImuFormatError(
                f"{table.source}: missing column(s) {', '.join(repr(m) for m in missing)} in the header; found "
                f"{', '.join(repr(h) for h in head)}")
        found[group] = [seen[n] for n in names]
    return found


# --------------------------------------------------------------------------------------------
# streams: per-file checks with line numbers, then one log
# --------------------------------------------------------------------------------------------


class _Stream(NamedTuple):
    time: np.ndarray  # (M,) seconds relative to the reader's origin
    values: np.ndarray  # (M, 3)
    source: str  # file (and variable) it came from
    lines: Optional[np.ndarray]  # 1-based line numbers, or None (then 0-based sample indices)


def _where(s: _Stream, i: int) -> str:
    return f"{s.source}, line {int(s.lines[i])}" if s.lines is not None else f"{s.source}, sample {i}"


def _checked(s: _Stream, name: str, repair: bool) -> _Stream:
    """Check a stream as read from its file (errors name the line), or repair it with a warning."""
    if s.time.size == 0:
        raise ImuFormatError(f"{s.source}: no samples")
    if repair:
        idx, counts = _repair_index(s.time, [s.values])
        if idx.size == 0:
            raise ImuFormatError(
                f"{s.source}: no valid sample remains after dropping {counts['nonfinite']} row(s) with NaN/Inf")
        msg = _repair_message(f"read_imu(repair=True), {s.source} ({name})", counts)
        if msg:
            _warn(msg, stacklevel=4)
        return _Stream(s.time[idx], s.values[idx], s.source, None if s.lines is None else s.lines[idx])
    bad = ~(np.isfinite(s.time) & np.isfinite(s.values).all(axis=1))
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ImuFormatError(
            f"{_where(s, i)}: non-finite {name} sample (time {s.time[i]:.6g}, values {_fmt_row(s.values[i])}); "
            f"{int(bad.sum())} such row(s) in all; pass repair=True to drop them")
    with np.errstate(over="ignore", invalid="ignore"):
        step = np.flatnonzero(~(np.diff(s.time) > 0))
    if step.size:
        i = int(step[0]) + 1
        dup = s.time[i] == s.time[i - 1]
        prev = f"line {int(s.lines[i - 1])}" if s.lines is not None else f"sample {i - 1}"
        raise ImuFormatError(
            f"{_where(s, i)}: timestamp is {'the same as' if dup else 'before'} that of {prev} "
            f"({'duplicated' if dup else 'unsorted'}; {step.size} such step(s) in all); pass repair=True to sort the "
            "samples and drop duplicates")
    return s


def _build_log(streams: Dict[str, _Stream], meta: Dict[str, Any], origin_s: float, origin_ns: Optional[int]) -> ImuLog:
    """Align the streams on the gyro timeline, re-base time to the first sample, record the origin."""
    gyro = streams["gyro"]
    others = {k: (s.time, s.values) for k, s in streams.items() if k != "gyro" and s is not None}
    try:
        t, w, values, info = _align(gyro.time, gyro.values, others, DEFAULT_GAP_FACTOR)
    except InputValueError as exc:
        raise ImuFormatError(f"{meta.get('source', 'IMU log')}: {exc}") from None
    t0 = float(t[0])
    meta = dict(meta)
    meta["time_origin"] = origin_s + t0
    if origin_ns is not None:
        meta["time_origin_ns"] = int(origin_ns + round(t0 * 1e9))
    meta["raw_samples"] = {k: int(s.time.size) for k, s in streams.items() if s is not None}
    if "accel" not in streams and "gravity" not in streams:
        meta["accel_convention"] = None
    meta["alignment"] = {"cropped": info["cropped"], "dropped_in_gaps": info["dropped_in_gaps"]}
    with np.errstate(over="ignore", invalid="ignore"):
        t = t - t0
    try:  # re-basing extreme timestamps can merge samples or overflow in float64
        return ImuLog(t, w, accel=values.get("accel"), gravity=values.get("gravity"), meta=meta)
    except InputValueError as exc:
        raise ImuFormatError(f"{meta.get('source', 'IMU log')}: {exc}") from None


def _ns_streams(raw: Dict[str, Tuple[np.ndarray, np.ndarray, str, np.ndarray]]):
    """int64-ns streams to float seconds relative to the earliest first sample (exact differences)."""
    origin_ns = min(int(v[0].min()) for v in raw.values())
    out = {k: _Stream((t - origin_ns).astype(np.float64) * 1e-9, x, src, ln) for k, (t, x, src, ln) in raw.items()}
    return out, origin_ns


# --------------------------------------------------------------------------------------------
# readers
# --------------------------------------------------------------------------------------------

_AXES = ("x", "y", "z")


def _read_csv(path: Path, repair: bool) -> ImuLog:
    """Generic CSV of DESIGN section 5, columns matched by name."""
    text = _read_text(path)
    first = next((line for line in text.splitlines() if line.strip()), "")
    delim = next((d for d in (",", ";", "\t") if d in first), ",")
    table = _parse_table(str(path), _numbered(text), delim, header=True)
    wanted = {"time": ["time"], "gyro": [f"gyro_{a}" for a in _AXES],
              "accel": [f"accel_{a}" for a in _AXES], "gravity": [f"gravity_{a}" for a in _AXES]}
    cols = _columns_by_name(table, wanted, required=("time", "gyro"))
    t = _floats(table, cols["time"][0], "time")
    streams = {}
    for group in ("gyro", "accel", "gravity"):
        if group in cols:
            v = _vectors(table, cols[group], wanted[group])
            streams[group] = _checked(_Stream(t, v, str(path), table.lines), group, repair)
    used = {j for js in cols.values() for j in js}
    meta = {"format": "csv", "source": str(path), "clock": "as written in the file's `time` column",
            "accel_convention": "as written (DESIGN section 5: total, gravity included)",
            "ignored_columns": [h for j, h in enumerate(table.header) if j not in used]}
    return _build_log(streams, meta, 0.0, None)


def _files_by_lower_name(folder: Path) -> Dict[str, Path]:
    return {p.name.lower(): p for p in folder.iterdir() if p.is_file()}


def _sensorlogger_file(path: Path, repair: bool, name: str) -> Tuple[_Stream, Optional[float]]:
    """One Sensor Logger CSV: ``time`` (ns, Unix), ``seconds_elapsed``, then ``z, y, x`` by name."""
    text = _read_text(path)
    table = _parse_table(str(path), _numbered(text), ",", header=True)
    cols = _columns_by_name(table, {"xyz": list(_AXES)}, required=("xyz",))
    head = table.header
    if "seconds_elapsed" in head:
        t = _floats(table, head.index("seconds_elapsed"), "seconds_elapsed")
    elif "time" in head:
        t = None
    else:
        raise ImuFormatError(
            f"{path}: missing column 'seconds_elapsed' (or 'time'); found {', '.join(map(repr, head))}")
    start_unix = None
    if "time" in head:
        ns = _nanoseconds(table, head.index("time"), "time")
        if t is None:
            t = (ns - ns[0]).astype(np.float64) * 1e-9
        else:  # Unix time of seconds_elapsed = 0
            start_unix = (int(ns[0]) - int(round(t[0] * 1e9))) * 1e-9 if np.isfinite(t[0]) else None
    v = _vectors(table, cols["xyz"], list(_AXES))  # columns found by name: z, y, x in the file -> x, y, z
    return _checked(_Stream(t, v, str(path), table.lines), name, repair), start_unix


def _sensorlogger_metadata(files: Dict[str, Path]) -> Dict[str, str]:
    p = files.get("metadata.csv")
    if p is None:
        return {}
    try:
        rows = [r for r in p.read_text(encoding="utf-8-sig").splitlines() if r.strip()]
        keys, vals = rows[0].split(","), rows[1].split(",")
    except (OSError, UnicodeDecodeError, IndexError):
        return {}  # metadata is informative only; the sensor files are checked strictly
    return dict(zip(keys, vals)) if len(keys) == len(vals) else {}


def _read_sensorlogger(path: Path, repair: bool) -> ImuLog:
    """iPhone Sensor Logger recording folder (a file inside it reads its folder)."""
    folder = path if path.is_dir() else path.parent
    files = _files_by_lower_name(folder)
    if "gyroscope.csv" not in files:
        raise ImuFormatError(
            f"{folder}: not a Sensor Logger recording (no Gyroscope.csv); found {sorted(files) or 'nothing'}")
    gyro, start_unix = _sensorlogger_file(files["gyroscope.csv"], repair, "gyro")
    streams: Dict[str, _Stream] = {"gyro": gyro}
    source_accel = None
    if "gravity.csv" in files:
        grav, _ = _sensorlogger_file(files["gravity.csv"], repair, "gravity")
        streams["gravity"] = grav._replace(values=grav.values / STANDARD_GRAVITY)
        if "accelerometer.csv" in files:
            user, _ = _sensorlogger_file(files["accelerometer.csv"], repair, "accel")
            try:  # total = user + gravity, on the gravity timeline
                t, g, vals, _ = _align(grav.time, grav.values, {"user": (user.time, user.values)}, DEFAULT_GAP_FACTOR)
            except InputValueError as exc:
                raise ImuFormatError(f"{folder}: Accelerometer.csv and Gravity.csv: {exc}") from None
            streams["accel"] = _Stream(t, vals["user"] + g, f"{user.source} + {grav.source}", None)
            source_accel = "Accelerometer.csv (user) + Gravity.csv"
    if "accel" not in streams and "accelerometeruncalibrated.csv" in files:
        raw, _ = _sensorlogger_file(files["accelerometeruncalibrated.csv"], repair, "accel")
        streams["accel"] = raw._replace(values=raw.values * STANDARD_GRAVITY)  # g, gravity included
        source_accel = "AccelerometerUncalibrated.csv (g) * 9.80665"
    elif "accel" not in streams and "accelerometer.csv" in files:
        _warn(f"{folder}: Accelerometer.csv holds user acceleration (gravity removed) and Gravity.csv is missing, so "
              "the total acceleration cannot be formed: accel is left out", stacklevel=3)
    info = _sensorlogger_metadata(files)
    platform = info.get("platform", "").lower()
    if platform == "ios":  # iOS reports minus the specific force: flip to the library's sign
        for key in ("accel", "gravity"):
            if key in streams:
                streams[key] = streams[key]._replace(values=-streams[key].values)
    meta = {"format": "sensorlogger", "source": str(folder),
            "clock": "Unix time, seconds" if start_unix is not None else "seconds since the recording started",
            "accel_convention": "specific_force (iOS signs flipped)" if platform == "ios" else "unknown",
            "accel_source": source_accel, "device": info}
    return _build_log(streams, meta, start_unix or 0.0, None)


def _read_android(path: Path, repair: bool) -> ImuLog:
    """Plain text ``t_ns wx wy wz`` (spaces, tabs or commas): a folder or a single gyro file."""
    if path.is_dir():
        files = _files_by_lower_name(path)
        if "gyroscope.txt" not in files:
            raise ImuFormatError(f"{path}: no gyroscope.txt in the folder; found {sorted(files) or 'nothing'}")
        sources = {"gyro": files["gyroscope.txt"]}
        if "accelerometer.txt" in files:
            sources["accel"] = files["accelerometer.txt"]
    else:
        if "acc" in path.name.lower():
            raise ImuFormatError(
                f"{path}: this looks like an accelerometer file; pass the gyroscope file or the folder")
        sources = {"gyro": path}
    raw = {}
    for name, p in sources.items():
        numbered = _numbered(_read_text(p))
        first = next(((ln, s) for ln, s in numbered if s.strip() and not s.strip().startswith("#")), None)
        if first is not None and not any(_looks_numeric(f) for f in _split(first[1].strip(), None)):
            numbered = [(ln, s) for ln, s in numbered if ln != first[0]]  # a header line: no field is a number
        table = _parse_table(str(p), numbered, None, header=False, skip_comments=True)
        if len(table.rows[0]) != 4:
            raise ImuFormatError(
                f"{p}, line {table.lines[0]}: expected 4 fields (t_ns, x, y, z), got {len(table.rows[0])}")
        ns = _nanoseconds(table, 0, "t_ns")
        v = _vectors(table, [1, 2, 3], list(_AXES))
        raw[name] = (ns, v, str(p), table.lines)
    streams, origin_ns = _ns_streams(raw)
    streams = {k: _checked(s, k, repair) for k, s in streams.items()}
    g = streams["gyro"].time
    if g.size > 1 and np.median(np.diff(g)) < 1e-5:  # above 100 kHz
        raise ImuFormatError(f"{sources['gyro']}: the median sample interval is {np.median(np.diff(g)) * 1e9:.3g} "
                             "units: the timestamps do not look like nanoseconds")
    meta = {"format": "android", "source": str(path), "clock": "device clock, nanoseconds (as logged)",
            "accel_convention": "specific_force"}
    return _build_log(streams, meta, origin_ns * 1e-9, origin_ns)


def _first_token(line: str) -> str:
    fields = _split(line.strip(), None)
    return fields[0] if fields else ""


def _looks_numeric(token: str) -> bool:
    try:
        float(token)
        return True
    except ValueError:
        return False


def _import_matio():
    try:
        import matio  # noqa: PLC0415 (optional dependency, imported when a .mat is read)
    except ImportError as exc:
        raise ImportError(
            "reading MATLAB Mobile .mat logs needs the optional package mat-io: `pip install mat-io` "
            "(or `pip install torchdeblur[mat]`); scipy.io.loadmat cannot decode timetables") from exc
    return matio


def _timetable_stream(table: Any, var: str, path: Path) -> Tuple[np.ndarray, np.ndarray]:
    """``(int64 ns, (M, 3))`` from a timetable read by mat-io (a DataFrame indexed by time)."""
    where = f"{path}, variable {var!r}"
    index, columns = getattr(table, "index", None), getattr(table, "columns", None)
    if index is None or columns is None:
        raise ImuFormatError(f"{where}: expected a timetable, got {type(table).__name__}")
    names = {str(c).upper(): c for c in columns}
    missing = [a for a in "XYZ" if a not in names]
    if missing:
        raise ImuFormatError(f"{where}: missing variable(s) {', '.join(missing)}; found {', '.join(map(str, columns))}")
    try:
        values = np.stack([np.asarray(table[names[a]], dtype=np.float64) for a in "XYZ"], axis=1)
        stamps = np.asarray(index)
        if stamps.dtype.kind == "M":
            ns = stamps.astype("datetime64[ns]").astype(np.int64)
        elif stamps.dtype.kind == "m":
            ns = stamps.astype("timedelta64[ns]").astype(np.int64)
        else:
            ns = np.round(np.asarray(stamps, dtype=np.float64) * 1e9).astype(np.int64)
    except (TypeError, ValueError, OverflowError) as exc:
        raise ImuFormatError(f"{where}: could not read its times and values ({exc})") from None
    if ns.size == 0:
        raise ImuFormatError(f"{where}: no samples")
    return ns, values


def _read_matlab(path: Path, repair: bool) -> ImuLog:
    """MATLAB Mobile sensor log (.mat with timetables), read with mat-io."""
    matio = _import_matio()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # mat-io warns that datetime display formats are dropped
            data = matio.load_from_mat(str(path))
    except Exception as exc:  # noqa: BLE001 (mat-io raises its own and built-in types on corrupt files)
        raise ImuFormatError(f"{path}: could not read the MAT-file ({type(exc).__name__}: {exc})") from None
    if not isinstance(data, Mapping) or "AngularVelocity" not in data:
        found = ", ".join(sorted(str(k) for k in data if not str(k).startswith("__"))) if isinstance(data, Mapping) else ""
        raise ImuFormatError(
            f"{path}: no 'AngularVelocity' timetable (a MATLAB Mobile sensor log has one); found {found or 'nothing'}")
    raw = {"gyro": _timetable_stream(data["AngularVelocity"], "AngularVelocity", path)}
    if "Acceleration" in data:
        raw["accel"] = _timetable_stream(data["Acceleration"], "Acceleration", path)
    var = {"gyro": "AngularVelocity", "accel": "Acceleration"}
    streams, origin_ns = _ns_streams({k: (ns, v, f"{path}, variable {var[k]!r}", None) for k, (ns, v) in raw.items()})
    streams = {k: _checked(s, k, repair) for k, s in streams.items()}
    meta = {"format": "matlab", "source": str(path),
            "clock": "MATLAB datetime without time zone, seconds since 1970-01-01 (as logged)",
            "accel_convention": "specific_force",
            "ignored_streams": sorted(str(k) for k in data if k not in var.values() and not str(k).startswith("__"))}
    return _build_log(streams, meta, origin_ns * 1e-9, origin_ns)


def gcsv_orientation_matrix(orientation: str) -> np.ndarray:
    """The signed permutation a Gyroflow ``orientation`` string stands for.

    Letter ``i`` of the string names the sensor axis that becomes axis ``i`` of Gyroflow's
    frame, lower case meaning negated (Gyroflow's ``orient``): ``out[i] = ±raw[axis]``. The
    result ``M`` maps raw gcsv vectors: ``out = M @ raw``.

    Args:
        orientation: three letters, each of x, y, z once, in either case (e.g. ``"YxZ"``).

    Returns:
        ``(3, 3)`` float64 with one ±1 per row and column. Its determinant can be -1 (a mirror):
        such a matrix cannot serve as ``cam_R_imu`` by itself.

    Raises:
        InputValueError: not a valid orientation string.

    Example:
        >>> gcsv_orientation_matrix("YxZ")
        array([[ 0.,  1.,  0.],
               [-1.,  0.,  0.],
               [ 0.,  0.,  1.]])
    """
    check_type(orientation, str, "orientation")
    if len(orientation) != 3 or sorted(orientation.lower()) != ["x", "y", "z"]:
        raise InputValueError(
            "`orientation` must be three letters naming x, y and z once each (lower case = negated), "
            f"got {orientation!r}")
    m = np.zeros((3, 3))
    for i, c in enumerate(orientation):
        m[i, "xyz".index(c.lower())] = 1.0 if c.isupper() else -1.0
    return m


def _read_gcsv(path: Path, repair: bool) -> ImuLog:
    """Gyroflow ``.gcsv``: a header block, then ``t,gx,gy,gz[,ax,ay,az[,mx,my,mz]]`` raw values."""
    text = _read_text(path)
    numbered = _numbered(text)
    content = [(ln, s.strip()) for ln, s in numbered if s.strip()]
    if not content:
        raise ImuFormatError(f"{path}: empty file")
    ln0, magic = content[0]
    if magic.upper() not in ("GYROFLOW IMU LOG", "CAMERA IMU LOG"):
        raise ImuFormatError(f"{path}, line {ln0}: expected 'GYROFLOW IMU LOG' or 'CAMERA IMU LOG', got {magic[:40]!r}")
    header: Dict[str, str] = {}
    col_line = None
    for ln, s in content[1:]:
        key, _, value = s.partition(",")
        key = key.strip()
        if key.lower() in ("t", "time"):
            col_line = ln
            break
        header[key] = value.strip()
    if col_line is None:
        raise ImuFormatError(f"{path}: no column header line such as 't,gx,gy,gz' after the metadata block")
    table = _parse_table(str(path), [(ln, s) for ln, s in numbered if ln >= col_line], ",", header=True)
    table.header[0] = "t"
    wanted = {"t": ["t"], "gyro": ["gx", "gy", "gz"], "accel": ["ax", "ay", "az"]}
    cols = _columns_by_name(table, wanted, required=("t", "gyro"))

    def scale(key: str) -> float:
        if key not in header:
            raise ImuFormatError(f"{path}: missing header line '{key},<scale>' (mandatory in the gcsv format)")
        try:
            value = float(header[key])
        except ValueError:
            value = float("nan")
        if not math.isfinite(value) or value <= 0:
            raise ImuFormatError(f"{path}: header '{key}' must be a positive number, got {header[key][:40]!r}")
        return value

    tscale, gscale = scale("tscale"), scale("gscale")
    with np.errstate(over="ignore", invalid="ignore"):
        t = _floats(table, cols["t"][0], "t") * tscale  # seconds
        streams = {"gyro": _Stream(t, _vectors(table, cols["gyro"], wanted["gyro"]) * gscale, str(path), table.lines)}
        if "accel" in cols:  # ascale gives g; ImuLog.accel is m/s²
            accel = _vectors(table, cols["accel"], wanted["accel"]) * (scale("ascale") * STANDARD_GRAVITY)
            streams["accel"] = _Stream(t, accel, str(path), table.lines)
    streams = {k: _checked(s, k, repair) for k, s in streams.items()}
    orientation = header.get("orientation")
    meta = {"format": "gcsv", "source": str(path), "clock": "logger clock, t * tscale seconds",
            "accel_convention": "specific_force", "header": dict(header), "orientation": orientation,
            "orientation_applied": False}
    if orientation is not None:
        try:
            meta["orientation_matrix"] = gcsv_orientation_matrix(orientation)
        except InputValueError as exc:
            raise ImuFormatError(f"{path}: header 'orientation': {exc}") from None
    return _build_log(streams, meta, 0.0, None)


_Reader = Callable[[Path, bool], ImuLog]
_READERS: Dict[str, _Reader] = {
    "csv": _read_csv,
    "sensorlogger": _read_sensorlogger,
    "matlab": _read_matlab,
    "android": _read_android,
    "gcsv": _read_gcsv,
}
IMU_FORMATS: Tuple[str, ...] = tuple(_READERS)
"""Names :func:`read_imu` accepts as ``format``."""


def _detect_format(path: Path) -> str:
    """Tell the format from a folder's files or a file's first bytes and suffix."""
    if path.is_dir():
        files = _files_by_lower_name(path)
        if "gyroscope.csv" in files:
            return "sensorlogger"
        if "gyroscope.txt" in files:
            return "android"
        raise ImuFormatError(f"{path}: cannot tell the format of this folder (expected Gyroscope.csv for Sensor Logger "
                             f"or gyroscope.txt for Android text); found {sorted(files) or 'nothing'}")
    with open(path, "rb") as fh:
        head = fh.read(2048)
    if head.startswith(b"MATLAB") or head.startswith(b"\x89HDF") or path.suffix.lower() == ".mat":
        return "matlab"
    text = head.decode("utf-8-sig", errors="replace").lstrip()
    if not text.strip():
        raise ImuFormatError(f"{path}: empty file")
    upper = text[:20].upper()
    if upper.startswith("GYROFLOW IMU LOG") or upper.startswith("CAMERA IMU LOG") or path.suffix.lower() == ".gcsv":
        return "gcsv"
    first = text.splitlines()[0]
    if "seconds_elapsed" in first.lower():
        return "sensorlogger"
    if _looks_numeric(_first_token(first)) or ("," not in first and len(first.split()) == 4):
        return "android"  # t_ns x y z, or a whitespace-separated header such as "t_ns wx wy wz"
    return "csv"


def read_imu(path: PathLike, format: Optional[str] = None, *, repair: bool = False) -> ImuLog:
    """Read an IMU log file or folder into an :class:`ImuLog`.

    Formats (``format=None`` tells them from the file or folder):

    * ``"csv"``: the generic CSV of DESIGN section 5: a header row naming ``time`` (s),
      ``gyro_x, gyro_y, gyro_z`` (rad/s) and optionally ``accel_x..z`` (m/s², total) and
      ``gravity_x..z`` (g), in any order; other columns are ignored (listed in
      ``meta["ignored_columns"]``).
    * ``"sensorlogger"``: an iPhone Sensor Logger recording folder (or a file in it). Axis columns
      are matched by name (the app writes them z, y, x); time is ``seconds_elapsed``.
      ``accel = Accelerometer.csv (user acceleration) + Gravity.csv`` in m/s²,
      ``gravity = Gravity.csv / 9.80665`` in g; without Gravity.csv the total comes from
      AccelerometerUncalibrated.csv (g). Streams are aligned with :meth:`ImuLog.from_streams`.
    * ``"matlab"``: a MATLAB Mobile ``.mat`` with timetables ``AngularVelocity`` (rad/s) and
      ``Acceleration`` (m/s², gravity included), read with the optional package mat-io.
    * ``"android"``: space/tab-separated ``t_ns wx wy wz`` text: a folder with ``gyroscope.txt``
      (and ``accelerometer.txt``, m/s² with gravity) or a single gyroscope file.
    * ``"gcsv"``: Gyroflow's ``.gcsv``: ``t * tscale`` s, ``g * gscale`` rad/s, ``a * ascale``
      g (converted to m/s²). The ``orientation`` header is **recorded, not applied**: the columns
      stay in the logger's own IMU frame (DESIGN section 3); ``meta["orientation"]`` and
      ``meta["orientation_matrix"]`` (:func:`gcsv_orientation_matrix`, Gyroflow's axis mapping,
      whose target frame is Gyroflow's, not OpenCV's) are there for building ``cam_R_imu``.

    Time is re-based so that the first sample of the log is ``t = 0``.

    Args:
        path: file or folder.
        format: one of :data:`IMU_FORMATS`, or ``None`` to detect.
        repair: sort samples, drop duplicated timestamps and rows with NaN/Inf (with a warning
            saying how many) instead of raising.

    Returns:
        ImuLog; ``meta`` holds ``format``, ``source``, ``time_origin`` (what ``t = 0`` is on the
        source clock, seconds; ``time_origin_ns`` too for nanosecond clocks), ``clock`` (which
        clock that is), ``accel_convention`` (``"specific_force"``, ``"ios"`` or other, see the
        module docstring), ``raw_samples`` (per stream, before alignment) and format details.

    Raises:
        FileNotFoundError: ``path`` does not exist.
        ImuFormatError: the file cannot be parsed (missing columns, text in numbers, empty file,
            truncated rows, unsorted or non-finite samples without ``repair``): the message
            names the file and, where there is one, the line and column.
        ImportError: a ``.mat`` file and mat-io is not installed.
        InputValueError, InputTypeError: bad ``format`` or ``path``.

    Convention:
        IMU (device) frame as the device reports it, seconds, rad/s, m/s² total, g.

    Example:
        >>> import tempfile, pathlib
        >>> folder = pathlib.Path(tempfile.mkdtemp())
        >>> _ = (folder / "log.csv").write_text(
        ...     "gyro_z,time,gyro_x,gyro_y\\n0.3,100.0,0.1,0.2\\n0.6,100.01,0.4,0.5\\n")
        >>> log = read_imu(folder / "log.csv")
        >>> log.gyro.tolist(), log.time.round(9).tolist(), log.meta["time_origin"]
        ([[0.1, 0.2, 0.3], [0.4, 0.5, 0.6]], [0.0, 0.01], 100.0)
    """
    if not isinstance(path, (str, os.PathLike)):
        raise InputTypeError(f"`path` must be a str or path, got {type(path).__name__}")
    if not isinstance(repair, bool):
        raise InputTypeError(f"`repair` must be a bool, got {type(repair).__name__}")
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"IMU log not found: {path}")
    if format is None:
        format = _detect_format(path)
    else:
        check_type(format, str, "format")
        format = format.lower()
        check_choice(format, IMU_FORMATS, "format")
    if path.is_dir() and format not in ("sensorlogger", "android"):
        raise ImuFormatError(f"{path} is a folder; format {format!r} reads a single file")
    return _READERS[format](path, repair)
