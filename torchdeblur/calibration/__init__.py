"""Camera-IMU calibration from the photos (:mod:`~torchdeblur.calibration.frames`) or from poses
(:mod:`~torchdeblur.calibration.poses`): time offset, rolling-shutter readout, gyro scale.

The gyro predicts how the image moves between two frames; the frames themselves show how it
moved. :func:`calibrate` fits the camera's ``time_offset``, ``readout_time``, ``gyro_scale``
(and optionally a small ``cam_R_imu`` correction) so that the two agree: a coarse scan of the
time offset, then a robust local least-squares fit (:mod:`~torchdeblur.calibration.fit`), with a
1-sigma uncertainty per fitted value; :class:`Calibration` (:mod:`~torchdeblur.calibration.result`)
is what it found. :mod:`~torchdeblur.calibration.exif` says where a photo's values come from (the
focal length's precedence, EXIF frame times). ``torchdeblur.calibration`` also serves the names
of the former module of that name.

Convention:
    ``time_offset`` is added to camera times to find them on the log's clock, as in
    :class:`~torchdeblur.motion.camera.Camera`.
"""

from typing import Optional, Sequence

from .._check import check_positive
from ..errors import InputTypeError, InputValueError
from ..motion.camera import Camera
from .exif import exif_frame_times
from .fit import FRAME_FIT, IMPROVEMENT, MIN_SENSITIVITY_PX, PARAMETERS, POSE_FIT, SCAN_STEP, UNIT, _check_fit
from .frames import (CENTROID_ITERATIONS, CROSS_MATCHES, CROSS_PATCH, CROSS_SCALE, EXPOSURE_SAMPLES, MIN_MATCHES, ORB_KEYPOINTS,
                     PATCH, RANSAC_THRESHOLD_PX, READOUT_ALLOWANCE, READOUT_STARTS, ROW_KNOTS, SOFT_L1_SCALE_PX, _fit_frames)
from .poses import POSE_WINDOW, SOFT_L1_SCALE_RAD, _fit_poses
from .result import Calibration


def calibrate(
    log,
    camera: Camera,
    *,
    frames=None,
    frame_times=None,
    exposure_time: Optional[float] = None,
    poses=None,
    pose_times=None,
    fit: Optional[Sequence[str]] = None,
    search: float = 0.1,
    feature_scale: float = 1.0,
    refine: bool = True,
    cross_blur: bool = True,
) -> Calibration:
    """Fit the camera's time offset, readout and gyro scale to what the photos show.

    Args:
        log: :class:`~torchdeblur.imu.ImuLog` covering the frames (plus ``search`` either side).
        camera: the camera to start from (its values are the nominal ones); ``image_size`` = the
            frames'.
        frames: ``(N, C, H, W)`` values in [0, 1] (tensor or array), or a list of image paths;
            ``N >= 2``. Consecutive frames are matched.
        frame_times: ``(N,)`` exposure start of each frame's first row, camera clock, seconds.
        exposure_time: seconds, the same for every frame.
        poses: ``(M, 3, 3)`` camera orientations ``world_R_cam`` from another source (e.g.
            structure-from-motion), instead of frames.
        pose_times: ``(M,)`` their times, camera clock, seconds.
        fit: names among :data:`PARAMETERS`; ``None`` = :data:`FRAME_FIT` for frames,
            :data:`POSE_FIT` for poses. ``"cam_R_imu"`` is a small rotation correction with
            frames, and the whole IMU-to-camera rotation (Kabsch, then refined) with poses.
        search: half-width, seconds, of the coarse time-offset scan around ``camera.time_offset``.
        feature_scale: frames are resampled by this factor for feature detection (``0.5`` is
            faster at a similar number of matches on 360 x 480 bursts).
        refine: refine each match by patch cross-correlation at full resolution.
        cross_blur: after the fit to the matches, refine it on blur-invariant photometric
            residuals (:class:`_CrossBlurModel`); the uncertainties still come from the matches' robust
            Jacobian at the final values (the photometric residuals are correlated within a patch).

    Returns:
        :class:`Calibration`; ``.camera`` is the fitted camera.

    Raises:
        CalibrationError: fewer than two frames or poses; no frame pair with enough matches
            (:data:`MIN_MATCHES`; the message names each pair and its counts); a fitted parameter
            that the observations cannot determine (no rotation in the burst, or too few usable
            pairs; the message names it); ``readout_time`` asked of poses.
        ExposureError: the frames (or poses) lie outside the log on its clock.
        InputValueError, ShapeError, InputTypeError: malformed arguments (named).

    Warns:
        TorchDeblurWarning: the fit did not lower the residual; the input values are kept. A frame
            pair with too few matches (named, with its counts) is left out of the fit, while
            another pair remains.
    """
    if (frames is None) == (poses is None):
        raise InputValueError("pass either `frames` (with frame_times, exposure_time) or `poses` (with pose_times), not "
                              + ("both" if frames is not None else "neither"))
    if not isinstance(camera, Camera):
        raise InputTypeError(f"`camera` must be a Camera, got {type(camera).__name__}")
    search = check_positive(search, "search")
    if frames is not None:
        fit = _check_fit(fit, FRAME_FIT, "frames")
        feature_scale = check_positive(feature_scale, "feature_scale")
        return _fit_frames(log, camera, frames, frame_times, exposure_time, fit, search, feature_scale, refine, cross_blur)
    fit = _check_fit(fit, POSE_FIT, "poses")
    return _fit_poses(log, camera, poses, pose_times, fit, search)


__all__ = ["CENTROID_ITERATIONS", "CROSS_MATCHES", "CROSS_PATCH", "CROSS_SCALE", "EXPOSURE_SAMPLES", "FRAME_FIT", "IMPROVEMENT",
           "MIN_MATCHES", "MIN_SENSITIVITY_PX", "ORB_KEYPOINTS", "PARAMETERS", "PATCH", "POSE_FIT", "POSE_WINDOW",
           "RANSAC_THRESHOLD_PX", "READOUT_ALLOWANCE", "READOUT_STARTS", "ROW_KNOTS", "SCAN_STEP", "SOFT_L1_SCALE_PX",
           "SOFT_L1_SCALE_RAD", "UNIT", "Calibration", "calibrate", "exif_frame_times"]
