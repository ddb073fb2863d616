"""From camera motion to PSFs: the paths of the cell centres, their rasterization, the PSF field.

Modules: :mod:`~torchdeblur.psf.paths` (homographies applied to the cell centres,
:func:`psf_field`), :mod:`~torchdeblur.psf.field` (:class:`PSFField`). ``torchdeblur.psf`` also
serves the names of the former module of that name.
"""

from .field import PSFField, cell_centres
from .paths import (MAX_KERNEL_ELEMENTS, PROBE_ACCEPT, PROBE_CELLS, REFINEMENTS, SAMPLES_PER_IMU_INTERVAL, displacements,
                    homographies, project, psf_field, rasterize)

__all__ = ["MAX_KERNEL_ELEMENTS", "PROBE_ACCEPT", "PROBE_CELLS", "REFINEMENTS", "SAMPLES_PER_IMU_INTERVAL", "PSFField",
           "cell_centres", "displacements", "homographies", "project", "psf_field", "rasterize"]
