"""Camera-IMU calibration from the photos or from poses, and where a photo's values come from.

Modules: :mod:`~torchdeblur.calibration.frames` (:func:`calibrate`, :class:`Calibration`),
:mod:`~torchdeblur.calibration.exif` (the focal length's precedence, EXIF frame times).
``torchdeblur.calibration`` also serves the names of the former module of that name.
"""

from .exif import exif_frame_times
from .frames import (CENTROID_ITERATIONS, CROSS_MATCHES, CROSS_PATCH, CROSS_SCALE, EXPOSURE_SAMPLES, FRAME_FIT, IMPROVEMENT,
                     MIN_MATCHES, MIN_SENSITIVITY_PX, ORB_KEYPOINTS, PARAMETERS, PATCH, POSE_FIT, POSE_WINDOW,
                     RANSAC_THRESHOLD_PX, READOUT_ALLOWANCE, READOUT_STARTS, ROW_KNOTS, SCAN_STEP, SOFT_L1_SCALE_PX,
                     SOFT_L1_SCALE_RAD, UNIT, Calibration, calibrate)

__all__ = ["CENTROID_ITERATIONS", "CROSS_MATCHES", "CROSS_PATCH", "CROSS_SCALE", "EXPOSURE_SAMPLES", "FRAME_FIT", "IMPROVEMENT",
           "MIN_MATCHES", "MIN_SENSITIVITY_PX", "ORB_KEYPOINTS", "PARAMETERS", "PATCH", "POSE_FIT", "POSE_WINDOW",
           "RANSAC_THRESHOLD_PX", "READOUT_ALLOWANCE", "READOUT_STARTS", "ROW_KNOTS", "SCAN_STEP", "SOFT_L1_SCALE_PX",
           "SOFT_L1_SCALE_RAD", "UNIT", "Calibration", "calibrate", "exif_frame_times"]
