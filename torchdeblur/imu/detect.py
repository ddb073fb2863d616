"""Which reader a file or folder needs, and :func:`read_imu`, which reads it into an :class:`ImuLog`."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Callable, Dict, Mapping, Optional, Sequence, Tuple, Union

from .._check import PathLike, check_choice, check_type
from ..errors import ImuFormatError, InputTypeError, InputValueError
from . import android, gcsv, generic_csv, matlab, sensorlogger
from .log import ImuLog
from ._parse import files_by_lower_name, first_token, looks_numeric

__all__ = ["read_imu", "detect_format", "IMU_FORMATS"]


_READERS: Dict[str, Callable[[Path, bool], ImuLog]] = {
    "csv": generic_csv.read,
    "sensorlogger": sensorlogger.read,
    "matlab": matlab.read,
    "android": android.read,
    "gcsv": gcsv.read,
}
IMU_FORMATS: Tuple[str, ...] = tuple(_READERS)
"""Names :func:`read_imu` accepts as ``format``."""


def detect_format(path: Path) -> str:
    """The name in :data:`IMU_FORMATS` of the reader ``path`` needs, from a folder's files or a file's
    first bytes and suffix; :class:`ImuFormatError` where it cannot be told."""
    if path.is_dir():
        files = files_by_lower_name(path)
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
    if looks_numeric(first_token(first)) or ("," not in first and len(first.split()) == 4):
        return "android"  # t_ns x y z, or a whitespace-separated header such as "t_ns wx wy wz"
    return "csv"


def read_imu(path: PathLike, format: Optional[str] = None, *, repair: bool = False,
             columns: Optional[Mapping[str, Union[str, Sequence[str]]]] = None, time_unit: Optional[str] = None) -> ImuLog:
    """Read an IMU log file or folder into an :class:`ImuLog`.

    Formats (``format=None`` tells them from the file or folder):

    * ``"csv"``: the generic CSV of DESIGN section 5: a header row naming ``time`` (s),
      ``gyro_x, gyro_y, gyro_z`` (rad/s) and optionally ``accel_x..z`` (m/s², total) and
      ``gravity_x..z`` (g), in any order; other columns are ignored (listed in
      ``meta["ignored_columns"]``). A file with its own column names reads with ``columns``
      (``{"time": "timestamp", "gyro": ["alpha_x", "alpha_y", "alpha_z"], "accel": [...]}``:
      the groups left out keep the names above) and ``time_unit``.
    * ``"sensorlogger"``: an iPhone Sensor Logger recording folder (or a file in it). Axis columns
      are matched by name (the app writes them z, y, x); time is ``seconds_elapsed``.
      ``accel = Accelerometer.csv (user acceleration) + Gravity.csv`` in m/s²,
      ``gravity = Gravity.csv / STANDARD_GRAVITY`` in g; without Gravity.csv the total comes from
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

    Time stays on the file's own clock, in seconds (nanosecond clocks are divided by 1e9; Sensor
    Logger's is ``seconds_elapsed``): exposures, frame times and pose times are read on it.

    Args:
        path: file or folder.
        format: one of :data:`IMU_FORMATS`, or ``None`` to detect.
        repair: sort samples, drop duplicated timestamps and rows with NaN/Inf (with a warning
            saying how many) instead of raising.
        columns: the generic CSV's column names, ``"time"`` to one name and ``"gyro"``,
            ``"accel"``, ``"gravity"`` to three (x, y, z); matched without regard to case.
        time_unit: the generic CSV's time column: ``"s"`` (default), ``"ms"``, ``"us"`` or ``"ns"``.

    Returns:
        ImuLog; ``meta`` holds ``format``, ``source``, ``time_origin`` (the first sample's time on
        the clock, seconds; ``time_origin_ns`` too for nanosecond clocks), ``clock`` (which
        clock that is; Sensor Logger adds ``unix_origin``, the Unix time of its zero),
        ``accel_convention`` (``"specific_force"``, ``"ios"`` or other, see the
        module docstring), ``raw_samples`` (per stream, before alignment) and format details.

    Raises:
        FileNotFoundError: ``path`` does not exist.
        ImuFormatError: the file cannot be parsed (missing columns, or a ``columns`` entry naming
            one the header lacks: the message lists the columns found; text in numbers, empty file,
            truncated rows, unsorted or non-finite samples without ``repair``): the message
            names the file and, where there is one, the line and column.
        ImportError: a ``.mat`` file and mat-io is not installed.
        InputValueError, InputTypeError: bad ``format``, ``path``, ``columns`` or ``time_unit``,
            or ``columns`` / ``time_unit`` for another format than ``"csv"``.

    Convention:
        IMU (device) frame as the device reports it, seconds, rad/s, m/s² total, g.

    Example:
        >>> import tempfile, pathlib
        >>> folder = pathlib.Path(tempfile.mkdtemp())
        >>> _ = (folder / "log.csv").write_text(
        ...     "gyro_z,time,gyro_x,gyro_y\\n0.3,100.0,0.1,0.2\\n0.6,100.01,0.4,0.5\\n")
        >>> log = read_imu(folder / "log.csv")
        >>> log.gyro.tolist(), log.time.tolist(), log.meta["time_origin"]
        ([[0.1, 0.2, 0.3], [0.4, 0.5, 0.6]], [100.0, 100.01], 100.0)
        >>> _ = (folder / "export.csv").write_text(
        ...     "timestamp, a_x, a_y, a_z, alpha_x, alpha_y, alpha_z\\n5000, 0, 0, 9.8, 0.1, 0.2, 0.3\\n5010, 0, 0, 9.8, 0.4, 0.5, 0.6\\n")
        >>> log = read_imu(folder / "export.csv", columns={"time": "timestamp", "gyro": ["alpha_x", "alpha_y", "alpha_z"],
        ...                "accel": ["a_x", "a_y", "a_z"]}, time_unit="ms")
        >>> log.time.tolist(), log.accel[0].tolist()
        ([5.0, 5.01], [0.0, 0.0, 9.8])
    """
    if not isinstance(path, (str, os.PathLike)):
        raise InputTypeError(f"`path` must be a str or path, got {type(path).__name__}")
    if not isinstance(repair, bool):
        raise InputTypeError(f"`repair` must be a bool, got {type(repair).__name__}")
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"IMU log not found: {path}")
    if format is None:
        format = detect_format(path)
    else:
        check_type(format, str, "format")
        format = format.lower()
        check_choice(format, IMU_FORMATS, "format")
    if path.is_dir() and format not in ("sensorlogger", "android"):
        raise ImuFormatError(f"{path} is a folder; format {format!r} reads a single file")
    if format == "csv":
        return generic_csv.read(path, repair, columns=columns, time_unit="s" if time_unit is None else time_unit)
    for name, value in (("columns", columns), ("time_unit", time_unit)):
        if value is not None:
            raise InputValueError(f"`{name}` applies to the generic CSV (format 'csv'); {path} reads as {format!r}, "
                                  "whose columns and units are its format's own")
    return _READERS[format](path, repair)
