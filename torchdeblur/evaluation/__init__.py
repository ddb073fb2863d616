"""Measuring: image metrics, batched evaluation over datasets, the benchmark against the FFT floor.

Modules: :mod:`~torchdeblur.evaluation.metrics`, :mod:`~torchdeblur.evaluation.evaluate`,
:mod:`~torchdeblur.evaluation.bench`.
"""
