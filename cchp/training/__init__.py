"""Training: the run's config (declared once), recipes, the sampler and the training loop.

Public names (loaded on first use, so that ``cchp --help`` does not import torch):

- :class:`TrainConfig`, :class:`SamplerConfig`, :func:`train_fields` (``cchp.training.config``);
- :func:`train`, :class:`TrainResult`, :func:`val_mse`, :class:`LossModule` (``cchp.training.loop``);
- :class:`ContextSampler` (``cchp.training.sampler``);
- :class:`Recipe`, :func:`load_recipe`, :func:`recipe_names`, :func:`resolve_config`, :func:`resolve_key`,
  :func:`parse_assignments`, :func:`read_config_file`, :func:`infer_row`, :func:`settings_listing`,
  :func:`merge`, :data:`SECTIONS` (``cchp.training.recipe``).
"""

from cchp.core.public import lazy_getattr

_PUBLIC = {
    "TrainConfig": "cchp.training.config", "SamplerConfig": "cchp.training.config",
    "train_fields": "cchp.training.config",
    "train": "cchp.training.loop", "TrainResult": "cchp.training.loop", "val_mse": "cchp.training.loop",
    "LossModule": "cchp.training.loop",
    "ContextSampler": "cchp.training.sampler",
    "Recipe": "cchp.training.recipe", "load_recipe": "cchp.training.recipe", "recipe_names": "cchp.training.recipe",
    "resolve_config": "cchp.training.recipe", "resolve_key": "cchp.training.recipe",
    "parse_assignments": "cchp.training.recipe", "read_config_file": "cchp.training.recipe",
    "infer_row": "cchp.training.recipe", "settings_listing": "cchp.training.recipe",
    "merge": "cchp.training.recipe", "SECTIONS": "cchp.training.recipe",
}
__all__ = sorted(_PUBLIC)
__getattr__ = lazy_getattr(__name__, _PUBLIC)
