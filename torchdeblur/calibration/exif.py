"""Where a photo's values come from: the focal length (profile, EXIF, flag) and the frames' times.

An explicit value is never replaced silently (DESIGN section 5, "Where a value comes from"): a
focal length given on the command line wins, then the camera profile's (``focal_length_px``, or
``focal_length_mm`` with ``pixel_size_mm``); the photo's EXIF ``FocalLength`` fills only a profile
that has none, or replaces the profile's where asked (``focal_length="exif"``). Where the profile
and EXIF disagree by more than :data:`~torchdeblur.camera.FOCAL_AGREEMENT`, a warning gives both
values and the blur length each would give. :func:`camera_for_photo` decides, and its
:class:`CameraSetup` says what it decided in words (``torchdeblur deblur --explain``).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import List, Optional, Sequence, Tuple, Union

import numpy as np

from .._check import check_positive, format_time
from ..motion.camera import FOCAL_AGREEMENT, Camera
from ..errors import ExposureError, InputValueError
from ..imu.log import warn_input

__all__ = ["CameraSetup", "camera_for_photo", "blur_extent", "exif_frame_times", "setup_lines"]

EXTENT_SAMPLES = 33
"""Instants of the exposure at which :func:`blur_extent` follows the image's corners and centre."""


def blur_extent(log, camera: Camera, exposure: Tuple[float, float]) -> float:
    """The longest path, pixels, that the image's corners and centre travel over ``exposure``.

    A cheap look at the blur before any PSF is rasterised (the rows' readout delays included),
    for set-up reports; :func:`~torchdeblur.psf.psf_field` gives the field itself.

    Args:
        log: :class:`~torchdeblur.imu.ImuLog` covering the exposure.
        camera: the photo's camera.
        exposure: ``(t_start, t_end)`` camera times, seconds, of the first row.

    Raises:
        ExposureError: the exposure (plus the readout) is outside the log or crosses a gap.
    """
    from ..psf.paths import displacements, homographies

    import torch

    h, w = camera.image_size
    points = torch.tensor([[0.0, 0.0], [w - 1.0, 0.0], [0.0, h - 1.0], [w - 1.0, h - 1.0], [(w - 1) / 2, (h - 1) / 2]],
                          dtype=torch.float64)
    longest = 0.0
    for p in points:
        delay = float(camera.row_delay(float(p[1])))
        times = np.linspace(exposure[0] + delay, exposure[1] + delay, EXTENT_SAMPLES)
        path = displacements(homographies(log, camera, times), p[None])[0]  # (S, 2) from the first instant
        longest = max(longest, float(path.norm(dim=-1).max()))
    return longest


@dataclass(frozen=True)
class CameraSetup:
    """A photo's camera and where its focal length came from.

    Attributes:
        camera: the :class:`~torchdeblur.camera.Camera` for the photo (its size).
        focal_source: the focal length's origin in words (``"the profile's focal_length_px"``,
            ``"EXIF FocalLength 2.95 mm / pixel_size_mm 0.001"``, ``"--focal-length-px"``, ...).
        exif_focal_px: what the photo's EXIF focal length gives in pixels (with the pixel pitch
            known), ``None`` where EXIF or the pitch is missing.
        profile: the profile it was built from (name or path).
    """

    camera: Camera
    focal_source: str
    exif_focal_px: Optional[float]
    profile: str

    def other_focal(self) -> Optional[float]:
        """EXIF's focal length in pixels where it disagrees with the one in use by more than
        :data:`~torchdeblur.camera.FOCAL_AGREEMENT`, else ``None``."""
        if self.exif_focal_px is None or abs(self.exif_focal_px / self.camera.focal_px - 1) <= FOCAL_AGREEMENT:
            return None
        return self.exif_focal_px


def camera_for_photo(
    profile: Union[str, Path],
    image_size: Tuple[int, int],
    info=None,
    *,
    focal_length: Union[None, float, str] = None,
    focal_length_px: Optional[float] = None,
    pixel_size: Optional[float] = None,
    log=None,
    exposure: Optional[Tuple[float, float]] = None,
) -> CameraSetup:
    """The camera of a photo from its profile, its EXIF and what the user gave, in that trust order.

    Args:
        profile: camera profile name or ``.yaml`` path (:meth:`Camera.from_profile`).
        image_size: ``(H, W)`` of the photo.
        info: the photo's :class:`~torchdeblur.io.PhotoInfo` (EXIF), or ``None``.
        focal_length: millimetres (with a pixel pitch), or ``"exif"`` to take the photo's EXIF
            ``FocalLength`` over the profile's; ``None`` = the profile's.
        focal_length_px: pixels, for the photo as it is (wins over everything).
        pixel_size: the sensor's pixel pitch, mm, at the profile's ``sensor_size`` (for a
            profile without ``pixel_size_mm``; replaces the profile's).
        log, exposure: where given, a profile/EXIF disagreement's warning gives the blur length
            each focal length would give (:func:`blur_extent`).

    Returns:
        :class:`CameraSetup`.

    Raises:
        ConfigError: the profile is unknown or malformed.
        InputValueError: the focal length cannot be had (``"exif"`` without an EXIF focal length,
            millimetres without a pixel pitch, a profile without a focal length and a photo
            without EXIF), or a value that is not a positive number (named).

    Warns:
        TorchDeblurWarning: the profile's focal length and EXIF's differ by more than
            :data:`~torchdeblur.camera.FOCAL_AGREEMENT` (the profile's is used).
    """
    if focal_length_px is not None:
        focal_length_px = check_positive(focal_length_px, "focal_length_px")
    if isinstance(focal_length, str):
        if focal_length != "exif":
            raise InputValueError(f"`focal_length` must be millimetres or 'exif', got {focal_length!r}")
    elif focal_length is not None:
        focal_length = check_positive(focal_length, "focal_length")
    overrides = {} if pixel_size is None else {"pixel_size_mm": check_positive(pixel_size, "pixel_size")}
    data = Camera.profile_values(profile)
    exif_mm = getattr(info, "focal_length_mm", None)
    profile_px = data.get("focal_length_px")
    has_focal = profile_px is not None or data.get("focal_length_mm") is not None
    pitch = overrides.get("pixel_size_mm", data.get("pixel_size_mm"))

    if focal_length_px is not None or focal_length is not None or not has_focal:
        mm = focal_length if isinstance(focal_length, float) else exif_mm
        if focal_length_px is not None:  # for the photo as it is: set again once the profile is resized to it
            cam = Camera.from_profile(profile, image_size=image_size, **overrides, focal_length_px=focal_length_px,
                                      focal_length_mm=None)
            cam, source = replace(cam, focal_length_px=focal_length_px), "--focal-length-px"
        elif mm is None:
            why = ("--focal-length exif asks for the photo's EXIF FocalLength, which it does not have" if has_focal else
                   f"the profile {str(profile)!r} gives none and the photo has no EXIF FocalLength")
            raise InputValueError(f"no focal length: {why}; pass --focal-length-px PX (focal_length_px=, the fx of the "
                                  "OpenCV K) or --focal-length MM with a pixel pitch")
        elif pitch is None:
            raise InputValueError(
                f"a focal length of {mm:g} mm needs the pixel pitch, which the profile {str(profile)!r} does not give: "
                "pass --pixel-size MM (pixel_size=), or the focal length in pixels (--focal-length-px)")
        else:
            cam = Camera.from_profile(profile, image_size=image_size,
                                      **{**overrides, "focal_length_px": None, "focal_length_mm": mm, "pixel_size_mm": pitch})
            if isinstance(focal_length, float):
                source = f"--focal-length {mm:g} mm / pixel_size_mm {pitch:g}"
            else:
                source = (f"EXIF FocalLength {mm:g} mm / pixel_size_mm {pitch:g}"
                          + ("" if has_focal else f" (the profile {str(profile)!r} gives none)"))
    else:
        cam = Camera.from_profile(profile, image_size=image_size, **overrides)
        source = "the profile's focal_length_px" if profile_px is not None else (
            f"the profile's focal_length_mm {cam.focal_length_mm:g} / pixel_size_mm {data['pixel_size_mm']:g}")
    exif_px = exif_mm / cam.pixel_size_mm if exif_mm is not None and cam.pixel_size_mm is not None else None
    setup = CameraSetup(camera=cam, focal_source=source, exif_focal_px=exif_px, profile=str(profile))
    other = setup.other_focal()
    if other is not None:
        blur = ""
        if log is not None and exposure is not None:
            try:
                extent = blur_extent(log, cam, exposure)
                blur = f"; the blur would be {extent:.0f} px with the first and about {extent * other / cam.focal_px:.0f} px with EXIF's"
            except ExposureError:
                blur = ""
        warn_input(
            f"the focal length in use, {cam.focal_px:.1f} px ({source}), and the photo's EXIF FocalLength {exif_mm:g} mm "
            f"= {other:.1f} px (pixel_size_mm {cam.pixel_size_mm:g}) differ by {100 * abs(other / cam.focal_px - 1):.0f}%{blur}; "
            "the first is used: pass --focal-length exif for EXIF's", stacklevel=2)
    return setup


def setup_lines(setup: CameraSetup, log, exposure: Tuple[float, float]) -> List[str]:
    """What a run will use, in words, before it starts: focal length and its origin, the log's span
    against the exposure, the blur length and the calibration in use (``--explain``)."""
    cam = setup.camera
    h, w = cam.image_size
    lines = [f"camera: {setup.profile} at {w} x {h}; focal length {cam.focal_px:.1f} px from {setup.focal_source}"]
    if setup.exif_focal_px is not None:
        agree = "disagrees" if setup.other_focal() is not None else "agrees"
        lines.append(f"  EXIF focal length gives {setup.exif_focal_px:.1f} px: {agree} (within {100 * FOCAL_AGREEMENT:g}% agrees)")
    pp = "the image centre" if cam.principal_point is None else "the profile"
    lines.append(f"  principal point ({cam.K[0, 2]:.1f}, {cam.K[1, 2]:.1f}) px from {pp}")
    lines.append(f"calibration in use: time_offset {cam.time_offset * 1e3:.3f} ms, readout {cam.readout_time * 1e3:.3f} ms, "
                 f"gyro_scale {cam.gyro_scale:.4f}")
    t0, t1 = float(log.time[0]), float(log.time[-1])
    clock = log.meta.get("clock", "as given")
    lines.append(f"IMU log: {log.meta.get('source', 'in memory')} ({log.meta.get('format', 'ImuLog')}), {len(log)} samples, "
                 f"[{format_time(t0)}, {format_time(t1)}] s on its clock ({clock})")
    a, b = exposure[0] + cam.time_offset, exposure[1] + cam.time_offset + cam.readout_time
    where = f"exposure: [{format_time(exposure[0])}, {format_time(exposure[1])}] s ({(exposure[1] - exposure[0]) * 1e3:.3g} ms)"
    try:
        log.require_span(a, b)
    except ExposureError as exc:
        lines.append(f"{where}: NOT usable: {exc}")
        return lines
    lines.append(f"{where}, rows read out until {format_time(b)} s on the log's clock: inside the log "
                 f"({a - t0:.3f} s after its start, {t1 - b:.3f} s before its end)")
    lines.append(f"blur: the image's corners and centre travel up to {blur_extent(log, cam, exposure):.1f} px")
    return lines


def exif_frame_times(paths: Sequence, log) -> np.ndarray:
    """Exposure starts ``(N,)`` of photos on the log's clock from their EXIF capture times.

    ``paths``: the photos' files, or their :class:`~torchdeblur.photo.io.PhotoInfo` where the
    caller has read them already (each photo decoded once).

    ``DateTimeOriginal`` + ``SubSecTimeOriginal`` (+ ``OffsetTimeOriginal``), taken as the first
    row's exposure start, against a log whose clock is absolute: Unix time (Sensor Logger, whose
    ``meta["unix_origin"]`` is the Unix time of its zero; needs the EXIF zone offset) or a wall
    clock without a zone (MATLAB Mobile; compared with the EXIF wall clock). EXIF stamps come to
    the centisecond or millisecond and phones differ in which instant they stamp, so fit
    ``time_offset`` (:func:`~torchdeblur.calibrate`) with a ``search`` wide enough for the difference.

    Raises:
        InputValueError: a photo without ``DateTimeOriginal``; a zone-less photo against a Unix-time
            log; a log whose clock is not absolute (its ``meta["clock"]`` is named).
    """
    from ..photo.io import PhotoInfo, read_image

    clock = str(log.meta.get("clock", ""))
    unix_origin = log.meta.get("unix_origin")
    wall = clock.startswith("MATLAB datetime without time zone")
    if unix_origin is None and not wall:
        raise InputValueError(
            f"the IMU log's clock is not absolute (meta['clock'] = {clock!r}): EXIF capture times cannot be placed on it; "
            "pass the frame times (--frame-times)"
        )
    shift = float(log.meta.get("time_shift", 0.0))
    out = []
    for p in paths:
        info = p if isinstance(p, PhotoInfo) else read_image(p)[1]
        if info.capture_wall_time is None:
            raise InputValueError(f"{p} has no EXIF DateTimeOriginal: pass the frame times (--frame-times)")
        if not wall and info.utc_offset is None:
            raise InputValueError(
                f"{p} has no EXIF OffsetTimeOriginal (time zone) and the log is on Unix time: pass the frame times")
        if wall:
            out.append(info.capture_wall_time + shift)
        else:
            out.append(info.capture_wall_time - info.utc_offset - float(unix_origin) + shift)
    return np.array(out)
