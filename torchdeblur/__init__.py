"""torchdeblur: remove camera-shake blur using the motion the phone's inertial sensors recorded."""

from . import errors
from .field import PSFField

__all__ = ["errors", "PSFField"]
__version__ = "0.1.0"
