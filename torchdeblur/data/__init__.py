"""Degraded data: one exact blur of a sharp image (:func:`degrade`) and reproducible datasets of them.

Modules: :mod:`~torchdeblur.data.degradation` (:func:`degrade`, :func:`hand_shake`),
:mod:`~torchdeblur.data.dataset` (:class:`~torchdeblur.data.dataset.DegradationDataset`, writing
it locally or with Ray). ``torchdeblur.data`` also serves the names of the former module of that name.
"""

from .degradation import Degraded, degrade, hand_shake

__all__ = ["Degraded", "degrade", "hand_shake"]
