"""torchdeblur: remove camera-shake blur using the motion the phone's inertial sensors recorded.

The public API (DESIGN section 5)::

    log = td.read_imu(path)                          # or td.ImuLog(time=t, gyro=w, ...)
    cam = td.Camera.from_profile("iphone13-wide", image_size=(H, W))
    field = td.psf_field(log, cam, exposure=(t0, t1), grid=(3, 4))
    H = td.homographies(log, cam, times)
"""

from . import errors
from .camera import Camera
from .field import PSFField
from .imu import ImuLog, read_imu
from .motion import Motion, estimate_gyro_bias
from .psf import homographies, psf_field, rasterize

__all__ = [
    "errors",
    "Camera",
    "ImuLog",
    "Motion",
    "PSFField",
    "estimate_gyro_bias",
    "homographies",
    "psf_field",
    "rasterize",
    "read_imu",
]
__version__ = "0.1.0"
