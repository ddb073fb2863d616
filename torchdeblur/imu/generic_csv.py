"""The generic CSV of DESIGN section 5: a header row naming ``time``, ``gyro_x..z`` and optional
``accel_x..z`` (m/s², total) and ``gravity_x..z`` (g), in any order; or the file's own column
names, given as ``columns``, and a time unit.
"""

from __future__ import annotations

from pathlib import Path
from typing import Dict, List, Mapping, Optional

import numpy as np

from .._check import check_choice
from ..errors import ImuFormatError, InputTypeError, InputValueError
from .log import ImuLog
from ._parse import (
    AXES, Stream, build_log, checked, columns_by_name, floats, nanoseconds, numbered_lines, parse_table, read_text,
    vectors
)

DEFAULT_COLUMNS: Dict[str, List[str]] = {"time": ["time"], "gyro": [f"gyro_{a}" for a in AXES],
                                         "accel": [f"accel_{a}" for a in AXES], "gravity": [f"gravity_{a}" for a in AXES]}
"""The column names of DESIGN section 5, per group."""
TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}
"""What ``time_unit`` accepts: seconds per unit."""
COLUMNS_HINT = ("name the file's own columns with read_imu(path, columns={'time': 'NAME', 'gyro': ['X', 'Y', 'Z'], "
                "'accel': [...], 'gravity': [...]}) or --columns time=NAME,gyro=X:Y:Z (gyro in rad/s, accel in m/s², "
                "gravity in g; time_unit= / --time-unit for ms, us or ns)")


def check_columns(columns: Optional[Mapping]) -> Dict[str, List[str]]:
    """The column names per group: ``columns`` (lower-cased) over :data:`DEFAULT_COLUMNS`.

    Raises:
        InputTypeError, InputValueError: ``columns`` is not a mapping of ``"time"`` to a name and
            ``"gyro"``, ``"accel"``, ``"gravity"`` to three names each (the message names the entry).
    """
    if columns is None:
        return {k: list(v) for k, v in DEFAULT_COLUMNS.items()}
    if not isinstance(columns, Mapping):
        raise InputTypeError(f"`columns` must be a mapping such as {{'time': 'timestamp', 'gyro': ['wx', 'wy', 'wz']}}, "
                             f"got {type(columns).__name__}")
    unknown = sorted(set(map(str, columns)) - set(DEFAULT_COLUMNS))
    if unknown:
        raise InputValueError(f"`columns` has unknown key(s) {unknown}; allowed: {sorted(DEFAULT_COLUMNS)}")
    out = {k: list(v) for k, v in DEFAULT_COLUMNS.items()}
    for key, names in columns.items():
        want = 1 if key == "time" else 3
        names = [names] if key == "time" and isinstance(names, str) else names
        if isinstance(names, str) or not isinstance(names, (list, tuple)) or len(names) != want \
                or not all(isinstance(n, str) and n.strip() for n in names):
            raise InputValueError(f"`columns[{key!r}]` must be {'a column name' if want == 1 else 'three column names (x, y, z)'}, "
                                  f"got {names!r}")
        out[key] = [n.strip().lower() for n in names]
    return out


def read(path: Path, repair: bool, columns: Optional[Mapping] = None, time_unit: str = "s") -> ImuLog:
    """Read the generic CSV, columns matched by name (see :func:`~torchdeblur.imu.read_imu`)."""
    wanted = check_columns(columns)
    check_choice(time_unit, tuple(TIME_UNITS), "time_unit")
    text = read_text(path)
    first = next((line for line in text.splitlines() if line.strip()), "")
    delim = next((d for d in (",", ";", "\t") if d in first), ",")
    table = parse_table(str(path), numbered_lines(text), delim, header=True)
    given = set(columns or ())
    head = table.header or []
    for key in sorted(given):
        missing = [n for n in wanted[key] if n not in head]
        if missing:
            raise ImuFormatError(f"{path}: `columns[{key!r}]` names {', '.join(map(repr, missing))}, not in the header; "
                                 f"found {', '.join(map(repr, head))}")
    try:
        cols = columns_by_name(table, wanted, required=("time", "gyro"))
    except ImuFormatError as exc:
        raise ImuFormatError(f"{exc}: {COLUMNS_HINT}") from None
    label = wanted["time"][0]
    origin_s, origin_ns = 0.0, None
    if time_unit == "ns":  # integers: exact differences from the earliest sample
        ns = nanoseconds(table, cols["time"][0], label)
        origin_ns = int(ns.min())
        t = (ns - origin_ns).astype(np.float64) * 1e-9
        origin_s = origin_ns * 1e-9
    else:
        t = floats(table, cols["time"][0], label) * TIME_UNITS[time_unit]
    streams = {}
    for group in ("gyro", "accel", "gravity"):
        if group in cols:
            v = vectors(table, cols[group], wanted[group])
            streams[group] = checked(Stream(t, v, str(path), table.lines), group, repair)
    used = {j for js in cols.values() for j in js}
    meta = {"format": "csv", "source": str(path), "clock": f"as written in the file's `{label}` column, {time_unit}",
            "accel_convention": "as written (DESIGN section 5: total, gravity included)",
            "columns": {k: wanted[k] for k in cols}, "ignored_columns": [h for j, h in enumerate(head) if j not in used]}
    return build_log(streams, meta, origin_s, origin_ns)
