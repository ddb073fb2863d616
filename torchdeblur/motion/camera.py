"""Camera model: intrinsics, IMU-to-camera rotation, rolling shutter, profiles.

Convention:
    Camera frame as OpenCV: x right, y down, z forward along the optical axis. Pixels: ``u`` is
    the column, ``v`` the row, pixel centres at integers, so the default principal point is
    ``((W - 1) / 2, (H - 1) / 2)``. ``K = [[fx, s, cx], [0, fy, cy], [0, 0, 1]]`` with
    ``fx = focal_length_px`` (as an OpenCV calibration gives it) or ``focal_length_mm /
    pixel_size_mm``: the *physical* focal length (about 5.1 mm on an iPhone 13 main camera), never
    the 35 mm-equivalent one. ``cam_R_imu`` maps IMU vectors into
    the camera frame (``w_cam = cam_R_imu @ w_imu``) and must be a proper rotation;
    ``gyro_scale`` multiplies the rates (``w_cam = gyro_scale * cam_R_imu @ w_imu``).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Optional, Tuple, Union

import numpy as np
import yaml

from .._check import as_float64_array, check_choice, check_pair, check_positive, yaml_mapping
from ..errors import ConfigError, InputTypeError, InputValueError, TorchDeblurWarning

PROFILE_DIR = Path(__file__).resolve().parents[1] / "configs" / "cameras"
FOCAL_AGREEMENT = 0.02
"""Relative difference within which two statements of one focal length agree: ``focal_length_px``
against ``focal_length_mm / pixel_size_mm`` in a camera (beyond it: an error), a profile's against
a photo's EXIF (beyond it: a warning, :func:`~torchdeblur.exif.camera_for_photo`)."""


def check_rotation(matrix, name: str = "cam_R_imu", tol: float = 1e-6) -> np.ndarray:
    """Return ``matrix`` as a float64 ``(3, 3)`` array if it is a proper rotation.

    A mirror (determinant -1, such as a bare axis swap ``[[0,1,0],[1,0,0],[0,0,1]]``) is refused:
    angular velocity is a pseudo-vector and does not transform like a vector under a mirror.

    Raises:
        ShapeError: not ``(3, 3)``.
        InputValueError: not orthonormal, or determinant ``-1``.
    """
    r = as_float64_array(matrix, name, ndim=2)
    if r.shape != (3, 3):
        raise InputValueError(f"`{name}` must have shape (3, 3), got {r.shape}")
    err = float(np.abs(r @ r.T - np.eye(3)).max())
    if err > tol:
        raise InputValueError(f"`{name}` must be orthonormal (R R^T = I), got a deviation of {err:.3g}")
    if np.linalg.det(r) < 0:
        raise InputValueError(
            f"`{name}` must be a proper rotation (determinant +1), got a mirror (determinant -1): "
            "an axis swap also needs one axis negated"
        )
    return r


@dataclass(frozen=True)
class Camera:
    """A pinhole camera with an IMU attached.

    The focal length is given either in pixels (``focal_length_px``, the ``fx`` of an OpenCV
    ``K``) or as ``focal_length_mm`` with ``pixel_size_mm``; all three may be given if they agree
    (within :data:`FOCAL_AGREEMENT`; then ``focal_length_px`` is the one used). A pixel pitch
    beside ``focal_length_px`` lets a photo's EXIF focal length (mm) be compared with it.

    Args:
        focal_length_mm: physical focal length, mm (with ``pixel_size_mm``).
        pixel_size_mm: pixel pitch, mm (square pixels).
        image_size: ``(H, W)`` of the images, pixels (required).
        cam_R_imu: ``(3, 3)`` proper rotation from IMU to camera axes; ``None`` = identity.
        principal_point: ``(cx, cy)`` pixels; ``None`` = ``((W - 1) / 2, (H - 1) / 2)``.
        readout_time: rolling-shutter readout, seconds from the first row's exposure start to
            the last row's; ``0`` = global shutter.
        time_offset: seconds added to camera times (the exposure) to find them on the IMU
            log's clock.
        gyro_scale: factor on the gyro rates wherever motion is integrated (``w_cam =
            gyro_scale * cam_R_imu @ w_imu``); ``1`` = the rates as logged. A gyro that
            reads 20% low needs ``1.25`` (see :func:`torchdeblur.calibrate`).
        skew: ``K[0, 1]``.
        gyro_smoothing: smoothing factor ``s`` of the gyro splines (scipy ``UnivariateSpline``;
            ``0`` interpolates).
        accel_smoothing: the same for the accelerometer.
        focal_length_px: focal length in pixels (``K[0, 0] = K[1, 1]``), instead of or beside the
            millimetres.
        name: profile name, for reports.

    Raises:
        InputValueError: no focal length, ``focal_length_mm`` without ``pixel_size_mm``, a focal
            length that is not a positive finite number, or millimetres and pixels that disagree
            (each message names the argument).
        InputTypeError: no ``image_size``.

    Example:
        >>> cam = Camera(focal_length_mm=5.1, pixel_size_mm=0.0017, image_size=(37, 53))
        >>> cam.K[0].tolist(), cam.K[1].tolist()
        ([3000.0, 0.0, 26.0], [0.0, 3000.0, 18.0])
        >>> Camera(focal_length_px=1441.35, principal_point=(954.84, 726.35), image_size=(1440, 1920)).K[0].tolist()
        [1441.35, 0.0, 954.84]
    """

    focal_length_mm: Optional[float] = None
    pixel_size_mm: Optional[float] = None
    image_size: Optional[Tuple[int, int]] = None
    cam_R_imu: Optional[np.ndarray] = None
    principal_point: Optional[Tuple[float, float]] = None
    readout_time: float = 0.0
    time_offset: float = 0.0
    gyro_scale: float = 1.0
    skew: float = 0.0
    gyro_smoothing: float = 0.0
    accel_smoothing: float = 0.0
    focal_length_px: Optional[float] = None
    name: Optional[str] = field(default=None, compare=False)

    def __post_init__(self):
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731 (frozen dataclass)
        for key in ("focal_length_mm", "pixel_size_mm", "focal_length_px"):
            if getattr(self, key) is not None:
                set_(key, check_positive(getattr(self, key), key))
        if self.focal_length_px is None and self.focal_length_mm is None:
            raise InputValueError("a Camera needs its focal length: `focal_length_px` (the fx of an OpenCV K), or "
                                  "`focal_length_mm` with `pixel_size_mm`")
        if self.focal_length_mm is not None and self.pixel_size_mm is None:
            raise InputValueError(f"`focal_length_mm` ({self.focal_length_mm:g} mm) needs `pixel_size_mm` to give a focal "
                                  "length in pixels; or give `focal_length_px`")
        if self.focal_length_px is not None and self.focal_length_mm is not None:
            from_mm = self.focal_length_mm / self.pixel_size_mm
            if abs(from_mm / self.focal_length_px - 1) > FOCAL_AGREEMENT:
                raise InputValueError(
                    f"`focal_length_px` = {self.focal_length_px:g} px and `focal_length_mm` / `pixel_size_mm` = "
                    f"{self.focal_length_mm:g} mm / {self.pixel_size_mm:g} mm = {from_mm:g} px disagree by "
                    f"{100 * abs(from_mm / self.focal_length_px - 1):.1f}% (more than {100 * FOCAL_AGREEMENT:g}%): give one")
        if self.image_size is None:
            raise InputTypeError("a Camera needs `image_size` (H, W), pixels")
        set_("image_size", check_pair(self.image_size, "image_size"))
        r = np.eye(3) if self.cam_R_imu is None else check_rotation(self.cam_R_imu)
        r.setflags(write=False)
        set_("cam_R_imu", r)
        if self.principal_point is not None:
            pp = as_float64_array(self.principal_point, "principal_point", ndim=1)
            if pp.shape != (2,):
                raise InputValueError(f"`principal_point` must be (cx, cy), got shape {pp.shape}")
            set_("principal_point", (float(pp[0]), float(pp[1])))
        set_("readout_time", check_positive(self.readout_time, "readout_time", strict=False))
        set_("time_offset", float(as_float64_array([self.time_offset], "time_offset", ndim=1)[0]))
        set_("gyro_scale", check_positive(self.gyro_scale, "gyro_scale"))
        set_("skew", float(as_float64_array([self.skew], "skew", ndim=1)[0]))
        set_("gyro_smoothing", check_positive(self.gyro_smoothing, "gyro_smoothing", strict=False))
        set_("accel_smoothing", check_positive(self.accel_smoothing, "accel_smoothing", strict=False))
        fx = self.focal_px
        if fx < 10:
            warnings.warn(
                f"focal length of {fx:.3g} px is implausibly short: check that focal_length_mm and "
                "pixel_size_mm are both in millimetres (or give focal_length_px)",
                TorchDeblurWarning,
                stacklevel=3,
            )

    @property
    def focal_px(self) -> float:
        """Focal length in pixels: ``focal_length_px``, else ``focal_length_mm / pixel_size_mm``."""
        if self.focal_length_px is not None:
            return self.focal_length_px
        return self.focal_length_mm / self.pixel_size_mm

    @property
    def K(self) -> np.ndarray:
        """``(3, 3)`` float64 intrinsic matrix."""
        h, w = self.image_size
        cx, cy = self.principal_point if self.principal_point is not None else ((w - 1) / 2, (h - 1) / 2)
        f = self.focal_px
        return np.array([[f, self.skew, cx], [0.0, f, cy], [0.0, 0.0, 1.0]])

    def row_delay(self, v) -> np.ndarray:
        """Rolling-shutter delay of row ``v`` (pixels, may be fractional), seconds.

        Row 0 starts its exposure at delay 0 and row ``H - 1`` at ``readout_time``.
        """
        h = self.image_size[0]
        return self.readout_time * np.asarray(v, dtype=np.float64) / max(h - 1, 1)

    def resized(self, image_size: Tuple[int, int]) -> "Camera":
        """The same camera for an image resampled to ``image_size`` (pixel pitch scales).

        The field of view is kept: the pixel pitch grows by ``W_old / W_new`` and the principal
        point moves with the pixel grid. Aspect changes are refused (that would be a crop).
        """
        h, w = check_pair(image_size, "image_size")
        h0, w0 = self.image_size
        if abs(h / h0 - w / w0) > max(1.0 / h0, 1.0 / w0) * 1.5:
            raise InputValueError(
                f"`image_size` {(h, w)} has another aspect ratio than the camera's {(h0, w0)}; "
                "a crop needs an explicit principal_point"
            )
        scale = w / w0
        pp = None
        if self.principal_point is not None:
            cx, cy = self.principal_point
            pp = ((cx + 0.5) * scale - 0.5, (cy + 0.5) * scale - 0.5)
        scaled = {key: getattr(self, key) * factor for key, factor in
                  (("pixel_size_mm", 1 / scale), ("focal_length_px", scale)) if getattr(self, key) is not None}
        return replace(self, image_size=(h, w), principal_point=pp, **scaled)

    def to_profile(self, path: Union[str, Path], comment: Optional[str] = None) -> Path:
        """Write this camera as a profile YAML that :meth:`from_profile` reads back (every field).

        Args:
            path: ``.yaml`` file to write (folders made as needed).
            comment: text written as ``#`` lines at the top (e.g. how the values were fitted).

        Returns:
            ``path``.

        Example:
            >>> import tempfile, os
            >>> cam = Camera(5.1, 0.0017, (37, 53), time_offset=0.012, gyro_scale=1.19)
            >>> p = cam.to_profile(os.path.join(tempfile.mkdtemp(), "fitted.yaml"))
            >>> back = Camera.from_profile(p)
            >>> back.time_offset, back.gyro_scale, back.image_size, bool((back.cam_R_imu == cam.cam_R_imu).all())
            (0.012, 1.19, (37, 53), True)
        """
        path = Path(path)
        focal = {key: float(getattr(self, key)) for key in ("focal_length_px", "focal_length_mm", "pixel_size_mm")
                 if getattr(self, key) is not None}
        data = {
            "name": self.name or path.stem,
            **focal,
            "sensor_size": [int(v) for v in self.image_size],
            "cam_R_imu": [[float(v) for v in row] for row in np.asarray(self.cam_R_imu)],
            "principal_point": None if self.principal_point is None else [float(v) for v in self.principal_point],
            "readout_time": float(self.readout_time),
            "time_offset": float(self.time_offset),
            "gyro_scale": float(self.gyro_scale),
            "skew": float(self.skew),
            "gyro_smoothing": float(self.gyro_smoothing),
            "accel_smoothing": float(self.accel_smoothing),
        }
        head = "".join(f"# {line}\n" for line in (comment or "").splitlines())
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(head + yaml.safe_dump(data, sort_keys=False))
        return path

    @classmethod
    def profile_values(cls, profile: Union[str, Path]) -> dict:
        """A profile's entries as written (no camera built): for deciding what it leaves out.

        Raises:
            ConfigError: unknown profile name, unreadable or malformed file, unknown keys.

        Example:
            >>> Camera.profile_values("iphone13-wide")["focal_length_mm"]
            5.1
        """
        path, data = yaml_mapping(profile, PROFILE_DIR, "profile", "camera profile")
        allowed = {f for f in cls.__dataclass_fields__} | {"sensor_size"}
        unknown = set(data) - allowed
        if unknown:
            raise ConfigError(f"camera profile {str(path)!r} has unknown keys {sorted(unknown)}; allowed: {sorted(allowed)}")
        return data

    @classmethod
    def from_profile(cls, profile: Union[str, Path], image_size: Optional[Tuple[int, int]] = None, **overrides) -> "Camera":
        """Load a camera profile (YAML) by name from ``configs/cameras/`` or from a path.

        Args:
            profile: a name such as ``"iphone13-wide"`` or a path to a ``.yaml`` file. The focal
                length is its ``focal_length_px`` (and ``principal_point`` in pixels: the OpenCV
                ``K`` of a calibration at ``sensor_size``), or ``focal_length_mm`` with
                ``pixel_size_mm``.
            image_size: ``(H, W)`` of the images; a resampled photo (same aspect) scales the pixel
                pitch (and a focal length in pixels). ``None`` = the profile's ``sensor_size``. A portrait photo of a landscape
                sensor (H and W exchanged) is refused: rotate the image or pass a profile whose
                ``cam_R_imu`` is for portrait.
            **overrides: any :class:`Camera` field, replacing the profile's value.

        Raises:
            ConfigError: unknown profile name, unreadable or malformed file.

        Example:
            >>> cam = Camera.from_profile("iphone13-wide", image_size=(756, 1008))
            >>> round(cam.focal_px, 1)
            750.0
        """
        path, _ = yaml_mapping(profile, PROFILE_DIR, "profile", "camera profile")
        data = cls.profile_values(path)
        sensor = data.pop("sensor_size", None)
        data.setdefault("name", path.stem)
        data.update(overrides)
        if sensor is None and image_size is None and "image_size" not in data:
            raise ConfigError(f"camera profile {str(path)!r} has no `sensor_size`: pass image_size")
        data.setdefault("image_size", tuple(sensor) if sensor is not None else image_size)
        try:
            cam = cls(**data)
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"camera profile {str(path)!r} is invalid: {exc}") from None
        if image_size is not None and tuple(image_size) != cam.image_size:
            h, w = check_pair(image_size, "image_size")
            if (h > w) != (cam.image_size[0] > cam.image_size[1]) and h != w:
                raise ConfigError(
                    f"`image_size` {(h, w)} is portrait/landscape-swapped against profile {cam.name!r} "
                    f"{cam.image_size}: rotate the image to the sensor's orientation"
                )
            cam = cam.resized((h, w))
        return cam


FRAME_TIMES_AT = ("start", "middle")
"""What a frame's time stamp marks: its first row's exposure ``"start"``, or the ``"middle"`` of
that exposure (a video's stamps often do)."""


def exposure_start(frame_times, exposure_time: float, frame_times_at: str = "start"):
    """The first row's exposure start of frames stamped ``frame_times`` (seconds, a number or an
    array, on the stamps' clock, before the camera's ``time_offset``): the stamps, or half an
    exposure earlier where they mark its middle.

    Raises:
        InputValueError: ``frame_times_at`` is not one of :data:`FRAME_TIMES_AT`.

    Example:
        >>> exposure_start(np.array([1.0, 1.5]), 0.02, "middle").round(3).tolist()
        [0.99, 1.49]
    """
    check_choice(frame_times_at, FRAME_TIMES_AT, "frame_times_at")
    return frame_times - (0.5 * exposure_time if frame_times_at == "middle" else 0.0)
