"""The module paths of the flat layout, kept: ``import torchdeblur.blur`` is ``torchdeblur.forward.blur``.

Before the stage folders (DESIGN section 4) every module sat beside ``__init__.py``; users import
them by those paths. :data:`OLD_PATHS` maps each such path to the module that holds its code
now, and :class:`OldPaths` (on ``sys.meta_path``) serves the module itself under the old name,
lazily, so ``torchdeblur.blur.spatially_variant_blur is torchdeblur.forward.blur.spatially_variant_blur``
and a ``monkeypatch`` through either path patches the same module. The former modules whose path
is now a stage folder (``motion``, ``psf``, ``pipeline``, ``data``, ``calibration``) are served by
that folder's ``__init__``.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import sys

OLD_PATHS = {
    "torchdeblur.bench": "torchdeblur.evaluation.bench",
    "torchdeblur.blur": "torchdeblur.forward.blur",
    "torchdeblur.camera": "torchdeblur.motion.camera",
    "torchdeblur.color": "torchdeblur.photo.color",
    "torchdeblur.cost": "torchdeblur.pipeline.cost",
    "torchdeblur.dataset": "torchdeblur.data",  # dataset, distributions and writer: the former module's names
    "torchdeblur.engine": "torchdeblur.forward",  # engine, tiles and regions: the former module's names
    "torchdeblur.evaluate": "torchdeblur.evaluation.evaluate",
    "torchdeblur.exif": "torchdeblur.calibration.exif",
    "torchdeblur.field": "torchdeblur.psf.field",
    "torchdeblur.io": "torchdeblur.photo.io",
    "torchdeblur.metrics": "torchdeblur.evaluation.metrics",
    "torchdeblur.noise": "torchdeblur.photo.noise",
    "torchdeblur.plan": "torchdeblur.pipeline.plan",
    "torchdeblur.projective": "torchdeblur.forward.projective",
    "torchdeblur.regularisation": "torchdeblur.photo.regularisation",
    "torchdeblur.rotation": "torchdeblur.motion.rotation",
    "torchdeblur.windows": "torchdeblur.forward.windows",
}
"""Old module path -> the module that holds its code."""


class OldPaths(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Finds an :data:`OLD_PATHS` name and loads it as the module of its new path."""

    def find_spec(self, fullname, path=None, target=None):
        if fullname not in OLD_PATHS:
            return None
        return importlib.machinery.ModuleSpec(fullname, self)

    def create_module(self, spec):
        module = importlib.import_module(OLD_PATHS[spec.name])  # the module itself, not a copy
        spec.loader_state = module.__spec__  # which the import system is about to overwrite with this one
        return module

    def exec_module(self, module):
        """Nothing to run (the module was executed under its own name); give it back its own ``__spec__``."""
        module.__spec__ = module.__spec__.loader_state


def install() -> None:
    """Put :class:`OldPaths` first on ``sys.meta_path``, once (it answers only the old names, so no other finder
    can take them for files of another checkout)."""
    if not any(isinstance(f, OldPaths) for f in sys.meta_path):
        sys.meta_path.insert(0, OldPaths())
