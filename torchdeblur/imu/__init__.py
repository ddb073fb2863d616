"""IMU logs: gyroscope (and optional accelerometer, gravity) samples on one timeline, and readers.

:class:`ImuLog` is what the rest of torchdeblur consumes; :func:`read_imu` turns the files phones
and loggers write into one.

Convention:
    Every array is float64 NumPy and in the **IMU (device) frame**, as the device reports it
    (DESIGN section 3; the camera profile's ``cam_R_imu`` maps it into the camera frame later).
    ``time`` is in seconds, ``gyro`` in rad/s, ``accel`` in m/s² *total* (gravity included, as an
    accelerometer measures it), ``gravity`` in g (1 g = :data:`STANDARD_GRAVITY` = 9.80665 m/s²).
    All channels share one timeline (``time``); sensors logged on their own clocks or rates are
    put on the gyroscope's timeline by :meth:`ImuLog.from_streams`. :func:`read_imu` keeps the
    file's own clock (never re-based), so exposures and frame times are read on that clock;
    ``meta["time_origin"]`` says when the first sample was on it.

    Signs: ``accel`` and ``gravity`` follow the *specific force* convention (at rest the
    accelerometer and the gravity channel point away from the earth), as Android, MATLAB Mobile
    and Gyroflow loggers report them, so ``accel - STANDARD_GRAVITY * gravity`` is the linear
    acceleration of the device. iOS (Sensor Logger) reports the negative of both; its reader
    flips them (``meta["accel_convention"]`` says so).

A sample interval counts as a *gap* when it is longer than ``gap_factor`` (default
:data:`DEFAULT_GAP_FACTOR` = 2.5) times the median interval: one dropped sample (2x) is not a
gap, two are. Motion is not integrated across a gap (:meth:`ImuLog.require_span`).

Modules: :mod:`~torchdeblur.imu.log` (:class:`ImuLog`), :mod:`~torchdeblur.imu.timeline` (gaps, alignment,
repair), one reader per format
(:mod:`~torchdeblur.imu.generic_csv`, :mod:`~torchdeblur.imu.sensorlogger`,
:mod:`~torchdeblur.imu.matlab`, :mod:`~torchdeblur.imu.android`, :mod:`~torchdeblur.imu.gcsv`) and
:mod:`~torchdeblur.imu.detect` (:func:`read_imu`, which tells them apart).
"""

from .detect import IMU_FORMATS, read_imu
from .gcsv import gcsv_orientation_matrix
from .log import DEFAULT_GAP_FACTOR, STANDARD_GRAVITY, ImuLog

__all__ = [
    "ImuLog",
    "read_imu",
    "gcsv_orientation_matrix",
    "IMU_FORMATS",
    "STANDARD_GRAVITY",
    "DEFAULT_GAP_FACTOR",
]
