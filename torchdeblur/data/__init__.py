"""Degraded data: one exact blur of a sharp image (:func:`degrade`) and reproducible datasets of them.

Modules: :mod:`~torchdeblur.data.degradation` (:func:`degrade`, :func:`hand_shake`),
:mod:`~torchdeblur.data.distributions` (what each sample draws: motion, noise),
:mod:`~torchdeblur.data.dataset` (:class:`DegradationDataset` and its output format),
:mod:`~torchdeblur.data.writer` (:func:`generate`: writing it locally or with Ray, resumably).
``torchdeblur.data`` serves the names of the former modules ``torchdeblur.data`` and
``torchdeblur.dataset``.
"""

from .dataset import (FORMAT_VERSION, FORWARD_MODELS, DatasetMismatchError, DegradationDataset, SourceImageError, encode_npz,
                      fit_image, list_sources, write_png)
from .degradation import Degraded, degrade, hand_shake
from .distributions import MARGIN, LogWindows, MotionDraw, NoiseDistribution, Range, ShakeDistribution, SyntheticShake
from .writer import ENGINES, generate, write_sample

__all__ = ["ENGINES", "FORMAT_VERSION", "FORWARD_MODELS", "MARGIN", "DatasetMismatchError", "DegradationDataset", "Degraded",
           "LogWindows", "MotionDraw", "NoiseDistribution", "Range", "ShakeDistribution", "SourceImageError",
           "SyntheticShake", "degrade", "encode_npz", "fit_image", "generate", "hand_shake", "list_sources", "write_png",
           "write_sample"]
