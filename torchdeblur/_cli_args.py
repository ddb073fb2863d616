"""The command line's shared arguments: how ``torchdeblur``'s commands read the IMU log, the camera
set-up and the exposure from their flags (:mod:`torchdeblur.cli`)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Optional

from .errors import InputValueError, TorchDeblurError


def _start_or_exif(text: str):
    """``--exposure-start``: seconds, or ``exif`` (the photo's EXIF capture time on the log's clock)."""
    return "exif" if text == "exif" else float(text)


def _mm_or_exif(text: str):
    """``--focal-length``: millimetres, or ``exif`` (the photo's EXIF FocalLength over the profile's)."""
    return "exif" if text == "exif" else float(text)


def parse_columns(text: Optional[str]) -> Optional[dict]:
    """``--columns time=timestamp,gyro=alpha_x:alpha_y:alpha_z,...`` as :func:`~torchdeblur.imu.read_imu`'s ``columns``.

    Example:
        >>> parse_columns("time=timestamp,gyro=alpha_x:alpha_y:alpha_z")
        {'time': 'timestamp', 'gyro': ['alpha_x', 'alpha_y', 'alpha_z']}
    """
    if text is None:
        return None
    out = {}
    for item in text.split(","):
        key, sep, value = item.partition("=")
        if not sep or not value.strip():
            raise InputValueError(f"--columns entries are GROUP=NAME or GROUP=X:Y:Z separated by commas, got {item!r} in {text!r}")
        key = key.strip()
        out[key] = value.strip() if key == "time" else [v.strip() for v in value.split(":")]
    return out


def _read_log(args):
    """The IMU log of ``--imu``, with ``--columns`` and ``--time-unit`` for a CSV of the user's own."""
    from .imu import read_imu

    return read_imu(args.imu, columns=parse_columns(args.columns), time_unit=args.time_unit)


def _exposure(args, info, log=None) -> tuple:
    """The exposure window from --exposure S E, or --exposure-start S (or exif) plus the EXIF time."""
    if args.exposure is not None:
        return tuple(args.exposure)
    if args.exposure_start is not None:
        duration = args.exposure_time if args.exposure_time is not None else info.exposure_time
        if duration is None:
            raise TorchDeblurError("the photo has no EXIF exposure time: pass --exposure S E or --exposure-time")
        start = args.exposure_start
        if start == "exif":
            from .calibration.exif import exif_frame_times

            start = float(exif_frame_times([args.image], log)[0])
        return (start, start + duration)
    raise TorchDeblurError("the exposure window is needed: pass --exposure S E (seconds on the IMU log's clock)")


def _setup(args, image_size, info, log=None, exposure=None):
    """The photo's :class:`~torchdeblur.exif.CameraSetup`: the profile, then the flags, EXIF only
    where they leave the focal length out (or ``--focal-length exif``)."""
    from .calibration.exif import camera_for_photo

    return camera_for_photo(args.camera, image_size, info, focal_length=args.focal_length,
                            focal_length_px=args.focal_length_px, pixel_size=args.pixel_size, log=log, exposure=exposure)


def _check_output(path: Path, force: bool) -> None:
    if path.exists() and not force:
        raise FileExistsError(f"{path} exists; pass --force to overwrite it")


def _photo_and_motion(args) -> tuple:
    """What ``deblur`` and ``degrade`` read: the output path (refused if it exists without
    ``--force``), the photo ``(C, H, W)``, the IMU log, the photo's camera set-up
    (:class:`~torchdeblur.exif.CameraSetup`), the exposure and the photo's
    :class:`~torchdeblur.io.PhotoInfo`."""
    from .photo.io import read_image

    out = Path(args.output)
    if not getattr(args, "explain", False):
        _check_output(out, args.force)
    image, info = read_image(args.image)
    log = _read_log(args)
    exposure = _exposure(args, info, log)
    setup = _setup(args, tuple(image.shape[-2:]), info, log, exposure)
    return out, image, log, setup, exposure, info


def _log_and_focal(p: argparse.ArgumentParser) -> None:
    """The flags for reading the IMU log and for the focal length, shared by every command that reads both."""
    p.add_argument("--imu", required=True, help="IMU log: generic CSV, Sensor Logger folder, MATLAB Mobile .mat, Android "
                   "text, Gyroflow .gcsv; times are read on its own clock, as written")
    p.add_argument("--columns", metavar="SPEC", help="a CSV's own column names: time=NAME,gyro=X:Y:Z[,accel=X:Y:Z]"
                   "[,gravity=X:Y:Z] (gyro rad/s, accel m/s², gravity g)")
    p.add_argument("--time-unit", choices=("s", "ms", "us", "ns"), help="unit of a CSV's time column (default: s)")
    p.add_argument("--focal-length", type=_mm_or_exif, metavar="MM|exif", help="physical focal length, mm (with the "
                   "profile's pixel pitch or --pixel-size), or `exif` for the photo's EXIF FocalLength; default: the "
                   "profile's, EXIF only where the profile gives none (a disagreement beyond 2%% warns)")
    p.add_argument("--focal-length-px", type=float, metavar="PX", help="focal length in pixels for the photo as it is "
                   "(the fx of an OpenCV K); wins over the profile and EXIF")
    p.add_argument("--pixel-size", type=float, metavar="MM", help="pixel pitch, mm, for a profile without pixel_size_mm")


def _common(p: argparse.ArgumentParser, image: bool = True) -> None:
    _log_and_focal(p)
    p.add_argument("--camera", default="iphone13-wide", help="camera profile name or .yaml path (default: iphone13-wide)")
    p.add_argument("--exposure", nargs=2, type=float, metavar=("S", "E"), help="exposure window, seconds on the log's clock")
    p.add_argument("--exposure-start", type=_start_or_exif, metavar="S", help="exposure start, seconds, or `exif` (EXIF "
                   "DateTimeOriginal + SubSecTimeOriginal + OffsetTimeOriginal on a log with an absolute clock); the duration "
                   "comes from EXIF or --exposure-time")
    p.add_argument("--exposure-time", type=float, metavar="T", help="exposure duration, seconds (overrides EXIF)")
    p.add_argument("--distance", type=float, metavar="M", help="scene distance, metres (default: far, rotation only)")
    p.add_argument("--force", action="store_true", help="overwrite existing output")
