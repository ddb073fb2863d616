"""MATLAB Mobile sensor logs: a ``.mat`` with timetables ``AngularVelocity`` (rad/s) and
``Acceleration`` (m/s², gravity included), read with the optional package mat-io.
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any, Mapping, Tuple

import numpy as np

from ..errors import ImuFormatError
from .log import ImuLog
from ._parse import build_log, checked, ns_streams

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


def read(path: Path, repair: bool) -> ImuLog:
    """Read a MATLAB Mobile sensor log (.mat with timetables) with mat-io."""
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
    streams, origin_ns = ns_streams({k: (ns, v, f"{path}, variable {var[k]!r}", None) for k, (ns, v) in raw.items()})
    streams = {k: checked(s, k, repair) for k, s in streams.items()}
    meta = {"format": "matlab", "source": str(path),
            "clock": "MATLAB datetime without time zone, seconds since 1970-01-01 (as logged)",
            "accel_convention": "specific_force",
            "ignored_streams": sorted(str(k) for k in data if k not in var.values() and not str(k).startswith("__"))}
    return build_log(streams, meta, origin_ns * 1e-9, origin_ns)
