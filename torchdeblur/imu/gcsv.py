"""Gyroflow's ``.gcsv``: ``t * tscale`` s, ``g * gscale`` rad/s, ``a * ascale`` g (converted to m/s²).

The ``orientation`` header is recorded, not applied (:func:`gcsv_orientation_matrix`).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Dict

import numpy as np

from .._check import check_type
from ..errors import ImuFormatError, InputValueError
from .log import STANDARD_GRAVITY, ImuLog
from ._parse import (
    Stream, build_log, checked, columns_by_name, floats, numbered_lines, parse_table, read_text, vectors
)

__all__ = ["gcsv_orientation_matrix"]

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


def read(path: Path, repair: bool) -> ImuLog:
    """Read a Gyroflow ``.gcsv``: a header block, then ``t,gx,gy,gz[,ax,ay,az[,mx,my,mz]]`` raw values."""
    text = read_text(path)
    numbered = numbered_lines(text)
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
    table = parse_table(str(path), [(ln, s) for ln, s in numbered if ln >= col_line], ",", header=True)
    table.header[0] = "t"
    wanted = {"t": ["t"], "gyro": ["gx", "gy", "gz"], "accel": ["ax", "ay", "az"]}
    cols = columns_by_name(table, wanted, required=("t", "gyro"))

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
        t = floats(table, cols["t"][0], "t") * tscale  # seconds
        streams = {"gyro": Stream(t, vectors(table, cols["gyro"], wanted["gyro"]) * gscale, str(path), table.lines)}
        if "accel" in cols:  # ascale gives g; ImuLog.accel is m/s²
            accel = vectors(table, cols["accel"], wanted["accel"]) * (scale("ascale") * STANDARD_GRAVITY)
            streams["accel"] = Stream(t, accel, str(path), table.lines)
    streams = {k: checked(s, k, repair) for k, s in streams.items()}
    orientation = header.get("orientation")
    meta = {"format": "gcsv", "source": str(path), "clock": "logger clock, t * tscale seconds",
            "accel_convention": "specific_force", "header": dict(header), "orientation": orientation,
            "orientation_applied": False}
    if orientation is not None:
        try:
            meta["orientation_matrix"] = gcsv_orientation_matrix(orientation)
        except InputValueError as exc:
            raise ImuFormatError(f"{path}: header 'orientation': {exc}") from None
    return build_log(streams, meta, 0.0, None)
