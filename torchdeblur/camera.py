"""Camera model: intrinsics, IMU-to-camera rotation, rolling shutter, profiles.

Convention:
    Camera frame as OpenCV: x right, y down, z forward along the optical axis. Pixels: ``u`` is
    the column, ``v`` the row, pixel centres at integers, so the default principal point is
    ``((W - 1) / 2, (H - 1) / 2)``. ``K = [[fx, s, cx], [0, fy, cy], [0, 0, 1]]`` with
    ``fx = focal_length_mm / pixel_size_mm``: the *physical* focal length (about 5.1 mm on an
    iPhone 13 main camera), never the 35 mm-equivalent one. ``cam_R_imu`` maps IMU vectors into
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

from ._check import as_float64_array, check_pair, check_positive
from .errors import ConfigError, InputValueError, TorchDeblurWarning

PROFILE_DIR = Path(__file__).resolve().parent / "configs" / "cameras"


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

    Args:
        focal_length_mm: physical focal length, mm.
        pixel_size_mm: pixel pitch, mm (square pixels).
        image_size: ``(H, W)`` of the images, pixels.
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
        name: profile name, for reports.

    Example:
        >>> cam = Camera(focal_length_mm=5.1, pixel_size_mm=0.0017, image_size=(37, 53))
        >>> cam.K[0].tolist(), cam.K[1].tolist()
        ([3000.0, 0.0, 26.0], [0.0, 3000.0, 18.0])
    """

    focal_length_mm: float
    pixel_size_mm: float
    image_size: Tuple[int, int]
    cam_R_imu: Optional[np.ndarray] = None
    principal_point: Optional[Tuple[float, float]] = None
    readout_time: float = 0.0
    time_offset: float = 0.0
    gyro_scale: float = 1.0
    skew: float = 0.0
    gyro_smoothing: float = 0.0
    accel_smoothing: float = 0.0
    name: Optional[str] = field(default=None, compare=False)

    def __post_init__(self):
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731 (frozen dataclass)
        set_("focal_length_mm", check_positive(self.focal_length_mm, "focal_length_mm"))
        set_("pixel_size_mm", check_positive(self.pixel_size_mm, "pixel_size_mm"))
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
        fx = self.focal_length_mm / self.pixel_size_mm
        if fx < 10:
            warnings.warn(
                f"focal length of {fx:.3g} px is implausibly short: check that focal_length_mm and "
                "pixel_size_mm are both in millimetres",
                TorchDeblurWarning,
                stacklevel=3,
            )

    @property
    def focal_px(self) -> float:
        """Focal length in pixels, ``focal_length_mm / pixel_size_mm``."""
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
        return replace(self, image_size=(h, w), pixel_size_mm=self.pixel_size_mm / scale, principal_point=pp)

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
        data = {
            "name": self.name or path.stem,
            "focal_length_mm": float(self.focal_length_mm),
            "pixel_size_mm": float(self.pixel_size_mm),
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
    def from_profile(cls, profile: Union[str, Path], image_size: Optional[Tuple[int, int]] = None, **overrides) -> "Camera":
        """Load a camera profile (YAML) by name from ``configs/cameras/`` or from a path.

        Args:
            profile: a name such as ``"iphone13-wide"`` or a path to a ``.yaml`` file.
            image_size: ``(H, W)`` of the images; a resampled photo (same aspect) scales the pixel
                pitch. ``None`` = the profile's ``sensor_size``. A portrait photo of a landscape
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
        path = Path(profile)
        if path.suffix not in (".yaml", ".yml"):
            path = PROFILE_DIR / f"{profile}.yaml"
        if not path.is_file():
            known = sorted(p.stem for p in PROFILE_DIR.glob("*.yaml"))
            raise ConfigError(f"`profile` {str(profile)!r} not found; known profiles: {', '.join(known)} (or a path to a .yaml file)")
        try:
            data = yaml.safe_load(path.read_text())
        except (OSError, yaml.YAMLError) as exc:
            raise ConfigError(f"camera profile {str(path)!r} could not be read: {exc}") from None
        if not isinstance(data, dict):
            raise ConfigError(f"camera profile {str(path)!r} must be a YAML mapping, got {type(data).__name__}")
        allowed = {f for f in cls.__dataclass_fields__} | {"sensor_size"}
        unknown = set(data) - allowed
        if unknown:
            raise ConfigError(f"camera profile {str(path)!r} has unknown keys {sorted(unknown)}; allowed: {sorted(allowed)}")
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
