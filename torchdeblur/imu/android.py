"""Android text logs: ``t_ns x y z`` per line, a folder with ``gyroscope.txt`` (and
``accelerometer.txt``, m/s² with gravity) or a single gyroscope file.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import ImuFormatError
from .log import ImuLog
from ._parse import (
    AXES, build_log, checked, files_by_lower_name, looks_numeric, nanoseconds, ns_streams, numbered_lines,
    parse_table, read_text, split_fields, vectors
)

def read(path: Path, repair: bool) -> ImuLog:
    """Read plain text ``t_ns wx wy wz`` (spaces, tabs or commas): a folder or a single gyro file."""
    if path.is_dir():
        files = files_by_lower_name(path)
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
        numbered = numbered_lines(read_text(p))
        first = next(((ln, s) for ln, s in numbered if s.strip() and not s.strip().startswith("#")), None)
        if first is not None and not any(looks_numeric(f) for f in split_fields(first[1].strip(), None)):
            numbered = [(ln, s) for ln, s in numbered if ln != first[0]]  # a header line: no field is a number
        table = parse_table(str(p), numbered, None, header=False, skip_comments=True)
        if len(table.rows[0]) != 4:
            raise ImuFormatError(
                f"{p}, line {table.lines[0]}: expected 4 fields (t_ns, x, y, z), got {len(table.rows[0])}")
        ns = nanoseconds(table, 0, "t_ns")
        v = vectors(table, [1, 2, 3], list(AXES))
        raw[name] = (ns, v, str(p), table.lines)
    streams, origin_ns = ns_streams(raw)
    streams = {k: checked(s, k, repair) for k, s in streams.items()}
    g = streams["gyro"].time
    if g.size > 1 and np.median(np.diff(g)) < 1e-5:  # above 100 kHz
        raise ImuFormatError(f"{sources['gyro']}: the median sample interval is {np.median(np.diff(g)) * 1e9:.3g} "
                             "units: the timestamps do not look like nanoseconds")
    meta = {"format": "android", "source": str(path), "clock": "device clock, nanoseconds (as logged)",
            "accel_convention": "specific_force"}
    return build_log(streams, meta, origin_ns * 1e-9, origin_ns)
