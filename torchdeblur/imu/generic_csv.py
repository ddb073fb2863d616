"""The generic CSV of DESIGN section 5: a header row naming ``time``, ``gyro_x..z`` and optional
``accel_x..z`` (m/s², total) and ``gravity_x..z`` (g), in any order.
"""

from __future__ import annotations

from pathlib import Path

from .log import ImuLog
from ._parse import (
    AXES, Stream, build_log, checked, columns_by_name, floats, numbered_lines, parse_table, read_text, vectors
)

def read(path: Path, repair: bool) -> ImuLog:
    """Read the generic CSV of DESIGN section 5, columns matched by name (see :func:`~torchdeblur.imu.read_imu`)."""
    text = read_text(path)
    first = next((line for line in text.splitlines() if line.strip()), "")
    delim = next((d for d in (",", ";", "\t") if d in first), ",")
    table = parse_table(str(path), numbered_lines(text), delim, header=True)
    wanted = {"time": ["time"], "gyro": [f"gyro_{a}" for a in AXES],
              "accel": [f"accel_{a}" for a in AXES], "gravity": [f"gravity_{a}" for a in AXES]}
    cols = columns_by_name(table, wanted, required=("time", "gyro"))
    t = floats(table, cols["time"][0], "time")
    streams = {}
    for group in ("gyro", "accel", "gravity"):
        if group in cols:
            v = vectors(table, cols[group], wanted[group])
            streams[group] = checked(Stream(t, v, str(path), table.lines), group, repair)
    used = {j for js in cols.values() for j in js}
    meta = {"format": "csv", "source": str(path), "clock": "as written in the file's `time` column",
            "accel_convention": "as written (DESIGN section 5: total, gravity included)",
            "ignored_columns": [h for j, h in enumerate(table.header) if j not in used]}
    return build_log(streams, meta, 0.0, None)
