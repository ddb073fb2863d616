"""The forward model: the spatially-variant blur and its adjoint, the engine that tiles and
chunks it within a memory budget, the exact projective blur, the partition-of-unity windows.

Modules: :mod:`~torchdeblur.forward.engine` (:class:`FieldOperator`, one tile driver for every
field blur and its adjoint), :mod:`~torchdeblur.forward.tiles` (window tiles or blocks, their
work), :mod:`~torchdeblur.forward.regions` (per-region solvers and filters),
:mod:`~torchdeblur.forward.blur`, :mod:`~torchdeblur.forward.projective`,
:mod:`~torchdeblur.forward.windows`. The names of the former ``torchdeblur.engine`` (engine,
tiles and regions) are served here and under that path.
"""

from .engine import CHUNK_BYTES, FFT_FROM_KERNEL_SIZE, METHODS, SPECTRA_BYTES, BlurOperator, FieldOperator
from .regions import (BLOCK_OPERATIONS, REGION_WORK, REGION_WORK_LIMIT, deconvolve_regions, filter_margin, filter_regions,
                      filter_saving, filter_work, region_grid, region_length, region_margin, region_work, support_radius)
from .tiles import CALL_PIXELS, TILINGS, choose_tiling, kernel_support, spectra_size, transform_work

__all__ = ["BLOCK_OPERATIONS", "CALL_PIXELS", "CHUNK_BYTES", "FFT_FROM_KERNEL_SIZE", "METHODS", "REGION_WORK",
           "REGION_WORK_LIMIT", "SPECTRA_BYTES", "TILINGS", "BlurOperator", "FieldOperator", "choose_tiling",
           "deconvolve_regions", "filter_margin", "filter_regions", "filter_saving", "filter_work", "kernel_support",
           "region_grid", "region_length", "region_margin", "region_work", "spectra_size", "support_radius",
           "transform_work"]
