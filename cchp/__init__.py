"""The toolkit's namespace: the kernel (:mod:`cchp.core`), the command line (:mod:`cchp.cli`), and the model
side in ordered packages (docs/architecture.md): features < model < checkpoint < data < training <
evaluation < policy < robot < sim < live, with the demo and the command line on top.

The model side's public face (loaded on first use: ``import cchp`` imports no torch):

- the contract every model honours: :class:`TwistModel`, :class:`BatchTwistModel`, :class:`Stepper`,
  :data:`Context`, and :data:`CONTEXT_CLIPS` (a context's clips, the paper's Table I protocol)
  (``cchp.model.contract``);
- the models: :func:`CCHP`, :func:`RANP`, :class:`CCHPConfig`, :class:`MotionCloning`, :class:`LSTMTwistModel`,
  and the registry of every model name: :data:`REGISTRY`, :data:`ROWS`, :func:`model_spec` (``cchp.model``);
- training: :class:`TrainConfig`, :func:`train`, :func:`resolve_config` (``cchp.training``);
- checkpoints: :func:`load_model`, :func:`save`, :func:`read` (``cchp.checkpoint``), and the models
  shipped with the package: :func:`release_index` (``cchp.checkpoint.release``);
- Table I: :class:`EvalConfig`, :func:`run_table` (``cchp.evaluation``);
- the online policy: :class:`OnlinePolicy`, assembled by :func:`build_policy` from a model and a
  :class:`UserContext` (``cchp.policy``), and its filter :class:`SafetyConfig`,
  :class:`SafetyFilter` (``cchp.policy.safety``);
- the data: :func:`load_split_data`, :class:`Normaliser` (``cchp.data``, ``cchp.features``), :func:`clip_features`,
  :class:`FeatureStream` (``cchp.features``).

The kernel (errors, console, commands, files, SO(3)) is :mod:`cchp.core`.
"""

from typing import TYPE_CHECKING

from cchp.core.public import lazy_getattr

if TYPE_CHECKING:  # the face: the names other stages may use (lazy_getattr reads them at run time)
    from cchp.checkpoint.file import load_model as load_model, read as read, save as save
    from cchp.checkpoint.release import release_index as release_index
    from cchp.data.split import load_split_data as load_split_data
    from cchp.evaluation.table import EvalConfig as EvalConfig, run_table as run_table
    from cchp.features.clips import Normaliser as Normaliser
    from cchp.features.hand import FeatureStream as FeatureStream, clip_features as clip_features
    from cchp.model.configs import CCHPConfig as CCHPConfig
    from cchp.model.contract import (
        BatchTwistModel as BatchTwistModel, CONTEXT_CLIPS as CONTEXT_CLIPS, Context as Context, Stepper as Stepper,
        TwistModel as TwistModel)
    from cchp.model.lstm import LSTMTwistModel as LSTMTwistModel
    from cchp.model.motion_cloning import MotionCloning as MotionCloning
    from cchp.model.registry import REGISTRY as REGISTRY, ROWS as ROWS, model_spec as model_spec
    from cchp.model.twist import CCHP as CCHP, RANP as RANP
    from cchp.policy.assemble import UserContext as UserContext, build_policy as build_policy
    from cchp.policy.online import OnlinePolicy as OnlinePolicy
    from cchp.policy.safety import SafetyConfig as SafetyConfig, SafetyFilter as SafetyFilter
    from cchp.training.config import TrainConfig as TrainConfig
    from cchp.training.loop import train as train
    from cchp.training.recipe import resolve_config as resolve_config

if not TYPE_CHECKING:  # a type checker sees only the names above
    __getattr__ = lazy_getattr(__name__)
