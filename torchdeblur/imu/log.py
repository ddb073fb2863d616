"""ImuLog: gyroscope (and optional accelerometer, gravity) samples on one timeline.

Checks and never repairs in the constructor; :meth:`ImuLog.sanitized` repairs (sorting,
dropping duplicated and non-finite rows), :meth:`ImuLog.from_streams` aligns sensors logged on
their own times or rates onto the gyroscope's timeline. The conventions (frames, units, signs,
gaps) are those of :mod:`torchdeblur.imu`.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Optional, Tuple

import numpy as np

from .._check import PathLike, as_real_array, check_finite_rows, check_increasing, check_real, format_time
from ..errors import ExposureError, InputTypeError, InputValueError, ShapeError, TorchDeblurWarning
from .timeline import align_streams, gap_intervals, repair_index, repair_message


__all__ = ["ImuLog", "STANDARD_GRAVITY", "DEFAULT_GAP_FACTOR"]



STANDARD_GRAVITY = 9.80665
"""Standard gravity, m/s² per g (fixed by the 3rd CGPM, 1901); the g of the gravity channel."""



DEFAULT_GAP_FACTOR = 2.5
"""An interval longer than this many median sample intervals is a gap."""



_GYRO_DEG_S_LIMIT = 35.0  # rad/s; 2000 deg/s, the full range of phone gyroscopes, is 34.9 rad/s



# median norms that say which unit a channel was logged in (the log's own is warned about otherwise)
GRAVITY_IN_G = (0.5, 1.5)  # a gravity channel in g: about 1



GRAVITY_IN_MS2 = (4.0, 20.0)  # a gravity channel in m/s² by mistake: about 9.8



ACCEL_IN_G = (0.5, 2.0)  # a total acceleration in g by mistake (below it: gravity removed)



def _check_factor(factor: Any, name: str = "factor") -> float:
    f = check_real(factor, name)
    if f <= 1.0:
        raise InputValueError(f"`{name}` must be > 1 (a multiple of the median sample interval), got {f}")
    return f



_REPAIR_HINT = "; ImuLog.sanitized(...) or read_imu(..., repair=True) sorts, drops duplicates and NaN rows"



def _validated(time: Any, gyro: Any, accel: Any, gravity: Any, names: Tuple[str, str, str, str],
               hint: str = _REPAIR_HINT) -> tuple:
    """Convert and check the four arrays of one timeline; return them (read-only float64)."""
    n_time, n_gyro, n_accel, n_gravity = names
    t = as_real_array(time, n_time)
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
        a = as_real_array(arr, name)
        if a.shape != (n, 3):
            raise ShapeError(f"`{name}` must have shape (N, 3) with N = {n} (the length of `{n_time}`), got {a.shape}")
        out.append(a)
    for a, name in zip(out, names):
        if a is not None:
            check_finite_rows(a, name, hint)
    check_increasing(t, n_time, hint)
    if n > 1:
        with np.errstate(over="ignore", divide="ignore"):
            too_close = np.flatnonzero(~np.isfinite(1.0 / np.diff(t)))
        if too_close.size:
            i = int(too_close[0]) + 1
            raise InputValueError(
                f"`{n_time}`[{i - 1}] and [{i}] are {float(t[i] - t[i - 1])!r} s apart: too close for their rate to "
                "exist in float64 (check the time unit)")
    for a in out:
        if a is not None:
            a.flags.writeable = False
    return tuple(out)



def _set_clock(log: "ImuLog", time_base: float, elapsed: np.ndarray) -> None:
    """Store ``time_base`` and a read-only copy of ``elapsed`` on a (frozen) log."""
    e = np.array(elapsed, dtype=np.float64)
    e.flags.writeable = False
    object.__setattr__(log, "time_base", float(time_base))
    object.__setattr__(log, "elapsed", e)



def warn_input(msg: str, stacklevel: int = 3) -> None:
    """A :class:`TorchDeblurWarning` ``stacklevel`` frames above the caller (questionable but usable input)."""
    warnings.warn(msg, TorchDeblurWarning, stacklevel=stacklevel + 1)



def _warn_units(gyro: np.ndarray, accel: Optional[np.ndarray], gravity: Optional[np.ndarray], stacklevel: int) -> None:
    """Warn where the values look like the wrong unit (deg/s gyro, m/s² gravity, g accel)."""
    with np.errstate(over="ignore", invalid="ignore"):
        peak = float(np.max(np.abs(gyro)))
        if peak > _GYRO_DEG_S_LIMIT:
            warn_input(
                f"`gyro` reaches |{peak:.4g}| rad/s, above {_GYRO_DEG_S_LIMIT:g} rad/s (2000 deg/s, the range of phone "
                "gyroscopes): it looks like deg/s; convert with np.deg2rad(gyro)", stacklevel)
        if gravity is not None:
            g = float(np.median(np.linalg.norm(gravity, axis=1)))
            if GRAVITY_IN_MS2[0] <= g <= GRAVITY_IN_MS2[1]:
                warn_input(f"`gravity` has median norm {g:.4g}: it looks like m/s², but gravity is in g; divide by "
                           f"{STANDARD_GRAVITY}", stacklevel)
            elif not GRAVITY_IN_G[0] <= g <= GRAVITY_IN_G[1]:
                warn_input(f"`gravity` has median norm {g:.4g}, expected about 1 (gravity is in g)", stacklevel)
        if accel is not None:
            a = float(np.median(np.linalg.norm(accel, axis=1)))
            if ACCEL_IN_G[0] <= a <= ACCEL_IN_G[1]:
                warn_input(f"`accel` has median norm {a:.4g}: it looks like g, but accel is in m/s²; multiply by "
                           f"{STANDARD_GRAVITY}", stacklevel)
            elif a < ACCEL_IN_G[0]:
                warn_input(f"`accel` has median norm {a:.4g} m/s²: it looks like user acceleration with gravity "
                           "removed, but accel is the total (gravity included, about 9.8 m/s² at rest)", stacklevel)



def _unpack_stream(pair: Any, name: str) -> Tuple[np.ndarray, np.ndarray]:
    if not isinstance(pair, (tuple, list)) or len(pair) != 2:
        raise InputTypeError(
            f"`{name}` must be a pair (time, values) of arrays (M,) and (M, 3), got {type(pair).__name__}")
    t, v, *_ = _validated(pair[0], pair[1], None, None, (f"{name}[0]", f"{name}[1]", "", ""), hint="")
    return t, v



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
        time: ``(N,)`` seconds, strictly increasing, on the log's own clock (as written in its
            file: never re-based, so exposures and frame times are read on that clock).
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

    Attributes:
        time_base, elapsed: ``time`` as ``time_base + elapsed`` (seconds; ``time_base`` is a time
            at or near the first sample, ``elapsed`` ``(N,)`` seconds from it). Everything that computes
            with the times (rates, gaps, splines) uses ``elapsed``, which keeps the sample
            spacing to full float64 precision on a clock far from zero (Unix nanoseconds: the
            readers fill it from the integers); ``time`` rounds it to the nearest float64.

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
        if not hasattr(self, "elapsed"):  # set by from_elapsed, which knows the spacing better than `time`
            e = t - t[0]
            if t.size > 1 and not np.all(np.diff(e) > 0):  # times near 0 that the subtraction would merge
                _set_clock(self, 0.0, t)
            else:
                _set_clock(self, float(t[0]), e)
        _warn_units(w, a, g, stacklevel=4)

    @classmethod
    def from_elapsed(cls, time_base: float, elapsed: Any, gyro: Any, accel: Any = None, gravity: Any = None,
                     meta: Optional[Mapping[str, Any]] = None) -> "ImuLog":
        """A log whose times are ``time_base + elapsed``, with ``elapsed`` kept at its own precision.

        For readers of clocks far from zero (Unix nanoseconds): ``elapsed`` ``(N,)`` seconds from
        ``time_base`` (from the file's integers, exact to the nanosecond), ``time`` its float64
        rounding. Checked as the constructor.
        """
        base = check_real(time_base, "time_base")
        e = _validated(elapsed, gyro, None, None, ("elapsed", "gyro", "", ""))[0]
        with np.errstate(over="ignore", invalid="ignore"):
            t = base + e
        new = object.__new__(cls)
        _set_clock(new, base, e)
        for key, value in (("time", t), ("gyro", gyro), ("accel", accel), ("gravity", gravity), ("meta", meta)):
            object.__setattr__(new, key, value)
        new.__post_init__()
        return new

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
        _set_clock(new, changes.get("time_base", self.time_base), changes.get("elapsed", self.elapsed))
        return new

    def elapsed_at(self, times: Any) -> np.ndarray:
        """``times`` (seconds on the log's clock) as seconds since :attr:`time_base`, float64."""
        return np.asarray(times, dtype=np.float64) - self.time_base

    # ----- size and rate -----

    def __len__(self) -> int:
        return int(self.time.size)

    def __repr__(self) -> str:
        chans = ", ".join(k for k in ("gyro", "accel", "gravity") if getattr(self, k) is not None)
        rate = f", {self.rate:.4g} Hz" if len(self) > 1 else ""
        fmt = f", format={self.meta['format']!r}" if "format" in self.meta else ""
        return f"ImuLog({len(self)} samples, [{format_time(self.time[0])}, {format_time(self.time[-1])}] s{rate}, {chans}{fmt})"

    @property
    def duration(self) -> float:
        """``time[-1] - time[0]``, seconds (0 for a single sample)."""
        return float(self.elapsed[-1] - self.elapsed[0])

    @property
    def rate(self) -> float:
        """Median sample rate, Hz: ``1 / median(diff(time))``.

        Raises:
            InputValueError: the log has a single sample.
        """
        if len(self) < 2:
            raise InputValueError("`rate` needs at least 2 samples, the log has 1")
        return float(1.0 / np.median(np.diff(self.elapsed)))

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
        return gap_intervals(self.elapsed, _check_factor(factor)) + self.time_base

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
        start, end = check_real(start, f"{name} start"), check_real(end, f"{name} end")
        factor = _check_factor(gap_factor, "gap_factor")
        window = f"`{name}` [{format_time(start)}, {format_time(end)}] s"
        if end < start:
            raise ExposureError(f"{window} is empty: its end is before its start")
        t0, t1 = float(self.time[0]), float(self.time[-1])
        if start < t0 or end > t1:
            side = []
            if start < t0:
                side.append(f"starts {t0 - start:.6g} s before the first sample")
            if end > t1:
                side.append(f"ends {end - t1:.6g} s after the last sample")
            clock = f" on its clock ({self.meta['clock']})" if "clock" in self.meta else ""
            raise ExposureError(
                f"{window} is not covered by the IMU log, which spans [{format_time(t0)}, {format_time(t1)}] s{clock}: it "
                + " and ".join(side)
            )
        gaps = self.gaps(factor)
        hit = gaps[(gaps[:, 0] < end) & (gaps[:, 1] > start)] if gaps.size else gaps
        if hit.size:
            a, b = hit[0]
            dt = 1.0 / self.rate
            raise ExposureError(
                f"{window} crosses a gap in the IMU log from {format_time(a)} s to {format_time(b)} s ({b - a:.4g} s, "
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
        start, end = check_real(start, "start"), check_real(end, "end")
        margin = check_real(margin, "margin")
        if margin < 0:
            raise InputValueError(f"`margin` must be >= 0, got {margin}")
        if end < start:
            raise ExposureError(f"the window [{format_time(start)}, {format_time(end)}] s is empty: `end` is before `start`")
        lo, hi = start - margin, end + margin
        t = self.time
        if hi < t[0] or lo > t[-1]:
            raise ExposureError(
                f"the window [{format_time(lo)}, {format_time(hi)}] s (margin included) does not overlap the IMU "
                f"log, which spans [{format_time(t[0])}, {format_time(t[-1])}] s"
            )
        i0 = max(int(np.searchsorted(t, lo, side="right")) - 1, 0)
        i1 = min(int(np.searchsorted(t, hi, side="left")) + 1, t.size)
        part = np.s_[i0:i1]
        return self._derive(
            time=t[part], elapsed=self.elapsed[part], gyro=self.gyro[part],
            accel=None if self.accel is None else self.accel[part],
            gravity=None if self.gravity is None else self.gravity[part],
        )

    def shifted(self, dt: float) -> "ImuLog":
        """The same log with ``time + dt`` (e.g. a measured IMU-to-camera clock offset).

        ``meta["time_shift"]`` accumulates the shifts, so a sample's time on the file's clock
        stays ``time - meta["time_shift"]``; :attr:`elapsed` is kept and :attr:`time_base` moves.

        Example:
            >>> ImuLog(time=[0.0, 0.01], gyro=np.zeros((2, 3))).shifted(0.5).time.tolist()
            [0.5, 0.51]
        """
        dt = check_real(dt, "dt")
        with np.errstate(over="ignore"):
            t = self.time + dt
        check_finite_rows(t, "time + dt")
        check_increasing(t, "time + dt", " (the shift is too large for float64 to keep the samples apart)")
        meta = dict(self.meta)
        meta["time_shift"] = float(meta.get("time_shift", 0.0)) + dt
        return self._derive(time=t, meta=meta, time_base=self.time_base + dt)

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
        t, w, values, info = align_streams(t_g, w, others, factor)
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
        t = as_real_array(time, "time")
        if t.ndim != 1:
            raise ShapeError(f"`time` must have shape (N,), got {t.shape}")
        arrays = {}
        for name, arr in (("gyro", gyro), ("accel", accel), ("gravity", gravity)):
            if arr is None and name != "gyro":
                continue
            a = as_real_array(arr, name)
            if a.shape != (t.size, 3):
                raise ShapeError(
                    f"`{name}` must have shape (N, 3) with N = {t.size} (the length of `time`), got {a.shape}")
            arrays[name] = a
        if meta is not None and not isinstance(meta, Mapping):
            raise InputTypeError(f"`meta` must be a mapping (dict) or None, got {type(meta).__name__}")
        idx, counts = repair_index(t, list(arrays.values()))
        if idx.size == 0:
            raise InputValueError(
                f"`time`, `gyro`, ...: no valid sample remains after dropping {counts['nonfinite']} row(s) "
                "with NaN/Inf")
        msg = repair_message("ImuLog.sanitized", counts)
        if msg:
            warn_input(msg, stacklevel=2)
        meta = dict(meta or {})
        meta["repair"] = counts
        return cls(t[idx], arrays["gyro"][idx], accel=arrays["accel"][idx] if "accel" in arrays else None,
                   gravity=arrays["gravity"][idx] if "gravity" in arrays else None, meta=meta)
