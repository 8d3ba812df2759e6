"""Training: the run's config (declared once), recipes, the sampler and the training loop.

Public names (loaded on first use, so that ``cchp --help`` does not import torch):

- :class:`TrainConfig`, :class:`SamplerConfig`, :func:`train_fields` (``cchp.training.config``);
- :func:`train`, :class:`TrainResult`, :func:`val_mse`, :class:`LossModule` (``cchp.training.loop``);
- :class:`ContextSampler` (``cchp.training.sampler``);
- :class:`Recipe`, :func:`load_recipe`, :func:`recipe_names`, :func:`resolve_config`, :func:`resolve_key`,
  :func:`parse_assignments`, :func:`read_config_file`, :func:`infer_row`, :func:`settings_listing`,
  :func:`merge`, :data:`SECTIONS` (``cchp.training.recipe``).
"""

from typing import TYPE_CHECKING

from cchp.core.public import lazy_getattr

if TYPE_CHECKING:  # the face: the names other stages may use (lazy_getattr reads them at run time)
    from cchp.training.config import (
        SamplerConfig as SamplerConfig, TrainConfig as TrainConfig, train_fields as train_fields)
    from cchp.training.loop import (
        LossModule as LossModule, TrainResult as TrainResult, train as train, val_mse as val_mse)
    from cchp.training.recipe import (
        Recipe as Recipe, SECTIONS as SECTIONS, infer_row as infer_row, load_recipe as load_recipe, merge as merge,
        parse_assignments as parse_assignments, read_config_file as read_config_file, recipe_names as recipe_names,
        resolve_config as resolve_config, resolve_key as resolve_key, settings_listing as settings_listing)
    from cchp.training.sampler import ContextSampler as ContextSampler

if not TYPE_CHECKING:  # a type checker sees only the names above
    __getattr__ = lazy_getattr(__name__)
