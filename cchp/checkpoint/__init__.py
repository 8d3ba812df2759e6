"""Checkpoints: one file per trained model (weights, config, normalisation, data hashes, training state).

Public names (loaded on first use):

- :func:`save`, :func:`read`, :func:`load_model`, :func:`model_from_doc`, :data:`FORMAT`, :data:`VERSION`
  (``cchp.checkpoint.file``: the current layout, version 4);
- :func:`resolve`, :func:`release_names`, :func:`released_file`, :func:`release_index`, :data:`RELEASE_DIR`
  (``cchp.checkpoint.release``: the models shipped with the package, by name);
- :func:`migrate`, :data:`MIGRATIONS`, :func:`v1_to_v2` (``cchp.checkpoint.migrations``: older layouts).
"""

from typing import TYPE_CHECKING

from cchp.core.public import lazy_getattr

if TYPE_CHECKING:  # the face: the names other stages may use (lazy_getattr reads them at run time)
    from cchp.checkpoint.file import (
        FORMAT as FORMAT, VERSION as VERSION, load_model as load_model, model_from_doc as model_from_doc, read as read,
        save as save)
    from cchp.checkpoint.migrations import MIGRATIONS as MIGRATIONS, migrate as migrate, v1_to_v2 as v1_to_v2
    from cchp.checkpoint.release import (
        RELEASE_DIR as RELEASE_DIR, release_index as release_index, release_names as release_names,
        released_file as released_file, resolve as resolve)

if not TYPE_CHECKING:  # a type checker sees only the names above
    __getattr__ = lazy_getattr(__name__)
