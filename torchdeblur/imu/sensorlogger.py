"""Sensor Logger (iPhone and Android app) recording folders: one CSV per sensor.

``accel = Accelerometer.csv (user acceleration) + Gravity.csv`` in m/s², ``gravity = Gravity.csv /
STANDARD_GRAVITY`` in g; without Gravity.csv the total comes from AccelerometerUncalibrated.csv (g).
iOS reports minus the specific force: its signs are flipped (``meta["accel_convention"]``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Dict, Optional, Tuple

import numpy as np

from ..errors import ImuFormatError, InputValueError
from .log import DEFAULT_GAP_FACTOR, STANDARD_GRAVITY, ImuLog, warn_input
from .timeline import align_streams
from ._parse import (
    AXES, Stream, build_log, checked, columns_by_name, files_by_lower_name, floats, nanoseconds,
    numbered_lines, parse_table, read_text, vectors
)

def _read_file(path: Path, repair: bool, name: str) -> Tuple[Stream, Optional[float]]:
    """One Sensor Logger CSV: ``time`` (ns, Unix), ``seconds_elapsed``, then ``z, y, x`` by name."""
    text = read_text(path)
    table = parse_table(str(path), numbered_lines(text), ",", header=True)
    cols = columns_by_name(table, {"xyz": list(AXES)}, required=("xyz",))
    head = table.header
    if "seconds_elapsed" in head:
        t = floats(table, head.index("seconds_elapsed"), "seconds_elapsed")
    elif "time" in head:
        t = None
    else:
        raise ImuFormatError(
            f"{path}: missing column 'seconds_elapsed' (or 'time'); found {', '.join(map(repr, head))}")
    start_unix = None
    if "time" in head:
        ns = nanoseconds(table, head.index("time"), "time")
        if t is None:  # the Unix clock itself
            t, start_unix = ns.astype(np.float64) * 1e-9, 0.0
        else:  # Unix time of seconds_elapsed = 0
            start_unix = (int(ns[0]) - int(round(t[0] * 1e9))) * 1e-9 if np.isfinite(t[0]) else None
    v = vectors(table, cols["xyz"], list(AXES))  # columns found by name: z, y, x in the file -> x, y, z
    return checked(Stream(t, v, str(path), table.lines), name, repair), start_unix


def _metadata(files: Dict[str, Path]) -> Dict[str, str]:
    p = files.get("metadata.csv")
    if p is None:
        return {}
    try:
        rows = [r for r in p.read_text(encoding="utf-8-sig").splitlines() if r.strip()]
        keys, vals = rows[0].split(","), rows[1].split(",")
    except (OSError, UnicodeDecodeError, IndexError):
        return {}  # metadata is informative only; the sensor files are checked strictly
    return dict(zip(keys, vals)) if len(keys) == len(vals) else {}


def read(path: Path, repair: bool) -> ImuLog:
    """Read a Sensor Logger recording folder (a file inside it reads its folder)."""
    folder = path if path.is_dir() else path.parent
    files = files_by_lower_name(folder)
    if "gyroscope.csv" not in files:
        raise ImuFormatError(
            f"{folder}: not a Sensor Logger recording (no Gyroscope.csv); found {sorted(files) or 'nothing'}")
    gyro, start_unix = _read_file(files["gyroscope.csv"], repair, "gyro")
    streams: Dict[str, Stream] = {"gyro": gyro}
    source_accel = None
    if "gravity.csv" in files:
        grav, _ = _read_file(files["gravity.csv"], repair, "gravity")
        streams["gravity"] = grav._replace(values=grav.values / STANDARD_GRAVITY)
        if "accelerometer.csv" in files:
            user, _ = _read_file(files["accelerometer.csv"], repair, "accel")
            try:  # total = user + gravity, on the gravity timeline
                t, g, vals, _ = align_streams(grav.time, grav.values, {"user": (user.time, user.values)}, DEFAULT_GAP_FACTOR)
            except InputValueError as exc:
                raise ImuFormatError(f"{folder}: Accelerometer.csv and Gravity.csv: {exc}") from None
            streams["accel"] = Stream(t, vals["user"] + g, f"{user.source} + {grav.source}", None)
            source_accel = "Accelerometer.csv (user) + Gravity.csv"
    if "accel" not in streams and "accelerometeruncalibrated.csv" in files:
        raw, _ = _read_file(files["accelerometeruncalibrated.csv"], repair, "accel")
        streams["accel"] = raw._replace(values=raw.values * STANDARD_GRAVITY)  # g, gravity included
        source_accel = f"AccelerometerUncalibrated.csv (g) * {STANDARD_GRAVITY}"
    elif "accel" not in streams and "accelerometer.csv" in files:
        warn_input(f"{folder}: Accelerometer.csv holds user acceleration (gravity removed) and Gravity.csv is missing, "
                   "so the total acceleration cannot be formed: accel is left out", stacklevel=3)
    info = _metadata(files)
    platform = info.get("platform", "").lower()
    if platform == "ios":  # iOS reports minus the specific force: flip to the library's sign
        for key in ("accel", "gravity"):
            if key in streams:
                streams[key] = streams[key]._replace(values=-streams[key].values)
    if start_unix == 0.0:
        clock = "Unix time, seconds (the files' `time` column)"
    elif start_unix is not None:
        clock = "seconds since the recording started (`seconds_elapsed`); Unix time = time + meta['unix_origin']"
    else:
        clock = "seconds since the recording started (`seconds_elapsed`)"
    meta = {"format": "sensorlogger", "source": str(folder), "clock": clock, "unix_origin": start_unix,
            "accel_convention": "specific_force (iOS signs flipped)" if platform == "ios" else "unknown",
            "accel_source": source_accel, "device": info}
    return build_log(streams, meta)
