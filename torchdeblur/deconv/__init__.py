"""Non-blind deconvolution: Wiener, Richardson-Lucy, total variation, hyper-Laplacian, unsupervised Wiener-Hunt.

Every deconvolver, for one PSF per image (``(kh, kw)`` or ``(B, kh, kw)``) and for a whole
:class:`~torchdeblur.field.PSFField` alike, has one signature::

    f(image, psf_or_field, weight=..., *, num_iter=..., border=..., callback=None, **its own options)

- ``weight``: the method's one regularisation weight (Wiener's balance, the total-variation
  weight, Richardson-Lucy's total-variation term, the hyper-Laplacian's data weight; ``None``
  for the unsupervised samplers, which estimate it);
- ``num_iter``: its iteration count (conjugate-gradient steps, Richardson-Lucy iterations,
  re-weightings, continuation levels, sampler iterations);
- ``border``: a name of :data:`BORDERS`, the one border vocabulary (each method names the
  subset it supports: :data:`WIENER_BORDERS`, :data:`RL_BORDERS`, :data:`HL_BORDERS`,
  :data:`GIBBS_BORDERS`);
- ``callback(iteration, x)``: after every iteration with the current ``(B, C, H, W)``
  estimate (once, with iteration 0, by the closed-form and per-region ones).

Single PSF: :func:`wiener`, :func:`richardson_lucy`, :func:`total_variation`,
:func:`hyper_laplacian`, :func:`unsupervised_wiener` (torch Gibbs sampler) and
:func:`unsupervised_wiener_skimage` (scikit-image's, the reference). A field: the ``*_field``
functions, or :func:`deblur_field` with a method of :data:`METHODS` (default
:data:`DEFAULT_METHOD`, shared by :func:`torchdeblur.deblur`, :class:`torchdeblur.Deblur` and the
default pipeline).
"""

from ..forward.engine import FieldOperator
from .boundary import BORDERS, PERIODIC_EXTENSIONS, edgetaper, liu_jia_extension, reflect_extension
from .hyper_laplacian import HL_BORDERS, hyper_laplacian, hyper_laplacian_field
from .reference import GIBBS_BORDERS, unsupervised_wiener, unsupervised_wiener_skimage
from .richardson_lucy import RL_BORDERS, BlurOperator, richardson_lucy, richardson_lucy_iterations
from .spatial import (
    DEFAULT_METHOD,
    METHODS,
    SINGLE_PSF,
    SPATIAL,
    deblur_field,
    richardson_lucy_field,
    seed_stitch,
    total_variation_field,
    unsupervised_wiener_field,
    unsupervised_wiener_skimage_field,
    wiener_field,
)
from .total_variation import total_variation
from .wiener import WIENER_BORDERS, wiener

__all__ = [
    "BORDERS",
    "DEFAULT_METHOD",
    "GIBBS_BORDERS",
    "HL_BORDERS",
    "RL_BORDERS",
    "WIENER_BORDERS",
    "METHODS",
    "SINGLE_PSF",
    "SPATIAL",
    "PERIODIC_EXTENSIONS",
    "BlurOperator",
    "FieldOperator",
    "deblur_field",
    "edgetaper",
    "hyper_laplacian",
    "hyper_laplacian_field",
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
