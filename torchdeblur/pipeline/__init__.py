"""The main job: the plan (what the scene needs, what fits), its cost model, and the restore.

Modules: :mod:`~torchdeblur.pipeline.plan`, :mod:`~torchdeblur.pipeline.cost`,
:mod:`~torchdeblur.pipeline.restoration` (:func:`restore`, :func:`deblur`, :class:`Deblur`).
``torchdeblur.pipeline`` also serves the names of the former module of that name.
"""

from .restoration import PIPELINE_DIR, SAFEGUARD_STEPS, Deblur, PipelineConfig, Restoration, deblur, in_light, restore

__all__ = ["PIPELINE_DIR", "SAFEGUARD_STEPS", "Deblur", "PipelineConfig", "Restoration", "deblur", "in_light", "restore"]
