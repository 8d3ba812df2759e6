"""Checkpoints: one file per trained model (weights, config, normalisation, data hashes, training state).

Public names (loaded on first use):

- :func:`save`, :func:`read`, :func:`load_model`, :func:`model_from_doc`, :data:`FORMAT`, :data:`VERSION`
  (``cchp.checkpoint.file``: the current layout, version 2);
- :func:`resolve`, :func:`release_names`, :func:`released_file`, :func:`release_index`, :data:`RELEASE_DIR`
  (``cchp.checkpoint.release``: the models shipped with the package, by name);
- :func:`migrate`, :data:`MIGRATIONS`, :func:`v1_to_v2` (``cchp.checkpoint.migrations``: older layouts).
"""

from cchp.core.public import lazy_getattr

_PUBLIC = {
    "save": "cchp.checkpoint.file", "read": "cchp.checkpoint.file", "load_model": "cchp.checkpoint.file",
    "model_from_doc": "cchp.checkpoint.file", "FORMAT": "cchp.checkpoint.file", "VERSION": "cchp.checkpoint.file",
    "migrate": "cchp.checkpoint.migrations", "MIGRATIONS": "cchp.checkpoint.migrations",
    "v1_to_v2": "cchp.checkpoint.migrations",
    "resolve": "cchp.checkpoint.release", "release_names": "cchp.checkpoint.release",
    "released_file": "cchp.checkpoint.release", "RELEASE_DIR": "cchp.checkpoint.release",
    "release_index": "cchp.checkpoint.release",
}
__all__ = sorted(_PUBLIC)
__getattr__ = lazy_getattr(__name__, _PUBLIC)
