"""torchdeblur: remove camera-shake blur using the motion the phone's inertial sensors recorded.

The public API (DESIGN section 5)::

    log = td.read_imu(path)                          # or td.ImuLog(time=t, gyro=w, ...)
    cam = td.Camera.from_profile("iphone13-wide", image_size=(H, W))
    field = td.psf_field(log, cam, exposure=(t0, t1), grid=(3, 4))
    blurred = td.spatially_variant_blur(image, field)
    restored = td.deblur(blurred, field, method="wiener")
"""

from . import _paths, data, deconv, errors
from .photo import color, io
from . import data as dataset  # the former module torchdeblur.dataset: the data folder serves its names
from .calibration import Calibration, calibrate
from .forward.blur import SpatiallyVariantBlur, projective_blur, spatially_variant_blur, spatially_variant_blur_adjoint
from .motion.camera import Camera
from .photo.color import linear_to_srgb, srgb_to_linear
from .data.dataset import DegradationDataset
from .psf.field import PSFField
from .imu import ImuLog, read_imu
from .photo.io import read_image
from .evaluation.consistency import consistency
from .evaluation.metrics import psnr, ssim
from .motion import Motion, estimate_gyro_bias
from .pipeline import Deblur, PipelineConfig, Restoration, deblur, restore
from .pipeline.burst import BurstRestoration, restore_burst
from .pipeline.plan import Plan, make_plan
from .psf import homographies, psf_field, rasterize
from .allocator import reuse_freed_memory

_paths.install()  # the flat layout's module paths (torchdeblur.blur, torchdeblur.camera, ...) keep importing

__all__ = [
    "color",
    "data",
    "dataset",
    "deconv",
    "errors",
    "io",
    "Calibration",
    "BurstRestoration",
    "Camera",
    "Deblur",
    "DegradationDataset",
    "ImuLog",
    "Motion",
    "PSFField",
    "PipelineConfig",
    "Plan",
    "Restoration",
    "SpatiallyVariantBlur",
    "calibrate",
    "consistency",
    "deblur",
    "estimate_gyro_bias",
    "homographies",
    "linear_to_srgb",
    "make_plan",
    "projective_blur",
    "psf_field",
    "psnr",
    "rasterize",
    "read_image",
    "read_imu",
    "restore",
    "restore_burst",
    "reuse_freed_memory",
    "spatially_variant_blur",
    "spatially_variant_blur_adjoint",
    "srgb_to_linear",
    "ssim",
]
__version__ = "0.1.0"
