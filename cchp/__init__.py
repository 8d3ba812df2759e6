"""CCHP: the model side of the toolkit (models, training, checkpoints, Table I, the online policy) and the
Gen3 validator (:mod:`cchp.sim`).

The model side's public face (loaded on first use: ``import cchp`` imports no torch):

- the contract every model honours: :class:`TwistModel`, :class:`BatchTwistModel`, :class:`Stepper`,
  :data:`Context`, and :data:`CONTEXT_CLIPS` (a context's clips, the paper's Table I protocol)
  (``cchp.contract``);
- the models: :func:`CCHP`, :func:`RANP`, :class:`CCHPConfig`, :class:`MotionCloning`, :class:`LSTMTwistModel`,
  and the registry of every model name: :data:`REGISTRY`, :data:`ROWS`, :func:`model_spec` (``cchp.model``);
- training: :class:`TrainConfig`, :func:`train`, :func:`resolve_config` (``cchp.training``);
- checkpoints: :func:`load_model`, :func:`save`, :func:`read` (``cchp.checkpoint``), and the models
  shipped with the package: :func:`release_index`, :func:`resolve_checkpoint` (``cchp.checkpoint.release``);
- Table I: :class:`EvalConfig`, :func:`run_table` (``cchp.evaluate``);
- the online policy: :class:`OnlinePolicy` (``cchp.policy``) and its filter :class:`SafetyConfig`,
  :class:`SafetyFilter` (``cchp.safety``);
- the data: :func:`load_split_data`, :class:`Normaliser` (``cchp.data``), :func:`clip_features`,
  :class:`FeatureStream` (``cchp.features``).

The kernel (errors, console, commands, files, SO(3)) is :mod:`cchp.core`.
"""

from cchp.core.public import lazy_getattr

_PUBLIC = {
    "TwistModel": "cchp.contract", "BatchTwistModel": "cchp.contract", "Stepper": "cchp.contract",
    "Context": "cchp.contract", "CONTEXT_CLIPS": "cchp.contract",
    "CCHP": "cchp.model.twist", "RANP": "cchp.model.twist", "CCHPConfig": "cchp.model.configs",
    "MotionCloning": "cchp.model.motion_cloning", "LSTMTwistModel": "cchp.model.lstm",
    "REGISTRY": "cchp.model.registry", "ROWS": "cchp.model.registry", "model_spec": "cchp.model.registry",
    "TrainConfig": "cchp.training.config", "train": "cchp.training.loop", "resolve_config": "cchp.training.recipe",
    "load_model": "cchp.checkpoint.file", "save": "cchp.checkpoint.file", "read": "cchp.checkpoint.file",
    "release_index": "cchp.checkpoint.release", "resolve_checkpoint": "cchp.checkpoint.release",
    "EvalConfig": "cchp.evaluate", "run_table": "cchp.evaluate",
    "OnlinePolicy": "cchp.policy", "SafetyConfig": "cchp.safety", "SafetyFilter": "cchp.safety",
    "load_split_data": "cchp.data", "Normaliser": "cchp.data",
    "clip_features": "cchp.features", "FeatureStream": "cchp.features",
}
__all__ = sorted(_PUBLIC)
__getattr__ = lazy_getattr(__name__, _PUBLIC)
