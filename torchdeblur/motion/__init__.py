"""The camera and its motion: the camera model, rotations, the motion from the IMU log, homographies.

Modules: :mod:`~torchdeblur.motion.camera` (:class:`Camera`, profiles),
:mod:`~torchdeblur.motion.rotation` (SO(3) maps), :mod:`~torchdeblur.motion.motion` (splines,
orientation on SO(3), translation: :class:`Motion`). ``torchdeblur.motion`` also serves the names
of the former module of that name.
"""

from .motion import (FIT_TOLERANCE, INITIAL_VELOCITY, INTEGRATORS, MAX_SUBSTEPS, SPLINE_BREAKDOWN, SPLINE_MARGIN,
                     STANDARD_GRAVITY, SUBSTEP_ANGLE, SUBSTEP_INTERVAL_FRACTION, TIME_SLACK, Motion, Trajectory,
                     estimate_gyro_bias, hat, homography_matrices)

__all__ = ["FIT_TOLERANCE", "INITIAL_VELOCITY", "INTEGRATORS", "MAX_SUBSTEPS", "SPLINE_BREAKDOWN", "SPLINE_MARGIN",
           "STANDARD_GRAVITY", "SUBSTEP_ANGLE", "SUBSTEP_INTERVAL_FRACTION", "TIME_SLACK", "Motion", "Trajectory",
           "estimate_gyro_bias", "hat", "homography_matrices"]
