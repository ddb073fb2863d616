"""Non-blind deconvolution: Wiener, Richardson-Lucy, unsupervised Wiener-Hunt, spatially variant.

Single PSF per image (``(kh, kw)`` or ``(B, kh, kw)``), batched over images and channels:
:func:`wiener`, :func:`richardson_lucy`, :func:`unsupervised_wiener` (torch Gibbs sampler) and
:func:`unsupervised_wiener_skimage` (scikit-image's, the reference), :func:`total_variation`.
A whole
:class:`~torchdeblur.field.PSFField`: :func:`deblur_field` with a method of :data:`METHODS`.
"""

from .boundary import PERIODIC_EXTENSIONS, edgetaper, liu_jia_extension, reflect_extension
from .reference import unsupervised_wiener, unsupervised_wiener_skimage
from .richardson_lucy import RL_BORDERS, BlurOperator, richardson_lucy, richardson_lucy_iterations
from .spatial import (
    METHODS,
    SINGLE_PSF,
    SPATIAL,
    FieldOperator,
    deblur_field,
    richardson_lucy_field,
    seed_stitch,
    total_variation_field,
    unsupervised_wiener_field,
    unsupervised_wiener_skimage_field,
    wiener_field,
)
from .total_variation import total_variation
from .wiener import BORDERS, wiener

__all__ = [
    "BORDERS",
    "RL_BORDERS",
    "METHODS",
    "SINGLE_PSF",
    "SPATIAL",
    "PERIODIC_EXTENSIONS",
    "BlurOperator",
    "FieldOperator",
    "deblur_field",
    "edgetaper",
    "liu_jia_extension",
    "reflect_extension",
    "richardson_lucy",
    "richardson_lucy_field",
    "richardson_lucy_iterations",
    "seed_stitch",
    "total_variation",
    "total_variation_field",
    "unsupervised_wiener",
    "unsupervised_wiener_field",
    "unsupervised_wiener_skimage",
    "unsupervised_wiener_skimage_field",
    "wiener",
    "wiener_field",
]
