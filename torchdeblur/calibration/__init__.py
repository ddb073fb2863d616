"""Camera-IMU calibration from the photos (:mod:`~torchdeblur.calibration.frames`) or from poses
(:mod:`~torchdeblur.calibration.poses`): time offset, rolling-shutter readout, gyro scale.

The gyro predicts how the image moves between two frames; the frames themselves show how it
moved. :func:`calibrate` fits the camera's ``time_offset``, ``readout_time``, ``gyro_scale``
(and optionally a small ``cam_R_imu`` correction) so that the two agree: a coarse scan of the
time offset, gyro-guided matches (:mod:`~torchdeblur.calibration.matching`), then a robust
local least-squares fit (:mod:`~torchdeblur.calibration.fit`) of a parallax-free residual
(:mod:`~torchdeblur.calibration.model`), with a 1-sigma uncertainty per fitted value; :class:`Calibration` (:mod:`~torchdeblur.calibration.result`)
is what it found. :mod:`~torchdeblur.calibration.exif` says where a photo's values come from (the
focal length's precedence, EXIF frame times). ``torchdeblur.calibration`` also serves the names
of the former module of that name.

Convention:
    ``time_offset`` is added to camera times to find them on the log's clock, as in
    :class:`~torchdeblur.motion.camera.Camera`.
"""

from typing import Optional, Sequence

from .._check import check_choice, check_positive
from ..errors import InputTypeError, InputValueError
from ..motion.camera import Camera
from .exif import exif_frame_times
from .fit import (FRAME_FIT, IMPROVEMENT, INLIER_FLOOR_PX, INLIER_MADS, JACOBIAN_STEP, MIN_SENSITIVITY_PX, PARAMETERS, POSE_FIT,
                  SCAN_STEP, UNIT, _check_fit)
from .frames import (FIT_MATCHES, FIT_TOTAL, FRAME_TIMES_AT, MIN_CORRECTION, MIN_MATCHES, PASS_WINDOW, READOUT_ALLOWANCE, READOUT_STARTS,
                     RESIDUALS, SCAN_COARSE_STEP, SCAN_PAIRS, SCAN_POINTS, SOFT_L1_SCALE_PX, UNCORRECTED_WINDOW, _fit_frames)
from .model import CENTROID_ITERATIONS, EXPOSURE_SAMPLES, ROW_KNOTS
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
    frame_times_at: str = "start",
    residual: str = "auto",
    refine: bool = True,
    cross_blur: bool = True,
) -> Calibration:
    """Fit the camera's time offset, readout and gyro scale to what the photos show.

    Args:
        log: :class:`~torchdeblur.imu.ImuLog` covering the frames (plus ``search`` either side).
        camera: the camera to start from (its values are the nominal ones); ``image_size`` = the
            frames'.
        frames: ``(N, C, H, W)`` values in [0, 1] (tensor or array), or a list of ``N`` image
            paths or ``(C, H, W)`` tensors of one size; ``N >= 2``, in the order they were
            taken. Consecutive frames are matched (:mod:`~torchdeblur.calibration.frames`).
        frame_times: ``(N,)`` increasing, camera clock, seconds: each frame's first-row
            exposure start, or the middle of that exposure (``frame_times_at``).
        exposure_time: seconds, the same for every frame.
        poses: ``(M, 3, 3)`` camera orientations ``world_R_cam`` from another source (e.g.
            structure-from-motion), instead of frames.
        pose_times: ``(M,)`` their times, camera clock, seconds.
        fit: names among :data:`PARAMETERS`; ``None`` = :data:`FRAME_FIT` for frames,
            :data:`POSE_FIT` for poses. ``"cam_R_imu"`` is a small rotation correction with
            frames, and the whole IMU-to-camera rotation (Kabsch, then refined) with poses.
        search: half-width, seconds, of the time-offset scan around ``camera.time_offset``.
        frame_times_at: ``"start"``: ``frame_times`` are the first row's exposure start (as
            ``Camera.time_offset`` reads camera times); ``"middle"``: the middle of the first
            row's exposure (a video's stamps often are), so the starts are ``frame_times -
            exposure_time / 2``, which the fitted ``time_offset`` applies to. The middle row is
            exposed ``readout_time / 2`` later still.
        residual: the frame fit's residual. ``"epipolar"``: each match's distance to its pair's
            epipolar plane, free of the parallax a moving camera adds (a rotation-only fit reads
            parallax as gyro scale: 1.16 against 0.99 on the real iPhone video); ``"rotation"``:
            predicted minus measured position, for a camera that only turns; ``"auto"``
            (default): both fitted, the parallax-free one kept where the rotation-only one
            leaves parallax (:data:`~torchdeblur.calibration.frames.PARALLAX_RATIO`); which was
            used is ``Calibration.meta["residual"]``.
        refine: refine the second pass's matches at twice its resolution.
        cross_blur: blur each patch with the other frame's predicted PSF before correlating them
            (blur-invariant matching; ``False``: plain correlation).

    Returns:
        :class:`Calibration`; ``.camera`` is the fitted camera.

    Raises:
        CalibrationError: fewer than two frames or poses; no frame pair with enough matches
            (:data:`MIN_MATCHES`; the message names each pair and its counts); a fitted parameter
            that the observations cannot determine (no rotation in the burst, or too few usable
            pairs; the message names it); ``readout_time`` asked of poses.
        ExposureError: the frames (or poses) lie outside the log on its clock.
        InputValueError, ShapeError, InputTypeError: malformed arguments (named): frames of
            different sizes, ``frame_times`` not increasing (frames out of time order).

    Warns:
        TorchDeblurWarning: the fit did not lower the residual; the input values are kept. A frame
            pair with too few matches (named, with its counts) is left out of the fit, while
            another pair remains. Frames or poses outside the log are left out (named).
    """
    if (frames is None) == (poses is None):
        raise InputValueError("pass either `frames` (with frame_times, exposure_time) or `poses` (with pose_times), not "
                              + ("both" if frames is not None else "neither"))
    if not isinstance(camera, Camera):
        raise InputTypeError(f"`camera` must be a Camera, got {type(camera).__name__}")
    search = check_positive(search, "search")
    if frames is not None:
        fit = _check_fit(fit, FRAME_FIT, "frames")
        check_choice(frame_times_at, FRAME_TIMES_AT, "frame_times_at")
        check_choice(residual, RESIDUALS, "residual")
        return _fit_frames(log, camera, frames, frame_times, exposure_time, fit, search, frame_times_at, residual,
                           bool(refine), bool(cross_blur))
    fit = _check_fit(fit, POSE_FIT, "poses")
    return _fit_poses(log, camera, poses, pose_times, fit, search)


__all__ = ["CENTROID_ITERATIONS", "EXPOSURE_SAMPLES", "FIT_MATCHES", "FIT_TOTAL", "FRAME_FIT", "FRAME_TIMES_AT", "IMPROVEMENT",
           "INLIER_FLOOR_PX", "INLIER_MADS", "JACOBIAN_STEP", "MIN_CORRECTION", "MIN_MATCHES", "MIN_SENSITIVITY_PX",
           "PARAMETERS", "PASS_WINDOW", "POSE_FIT", "POSE_WINDOW", "READOUT_ALLOWANCE", "READOUT_STARTS", "RESIDUALS",
           "ROW_KNOTS", "SCAN_COARSE_STEP", "SCAN_PAIRS", "SCAN_POINTS", "SCAN_STEP", "SOFT_L1_SCALE_PX", "SOFT_L1_SCALE_RAD",
           "UNCORRECTED_WINDOW", "UNIT", "Calibration", "calibrate", "exif_frame_times"]
