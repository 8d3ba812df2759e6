"""The model registry: one table of every model name the toolkit knows, and what each name means.

Names (Table I's rows, in its order): the four architectures ``mc`` (motion
cloning), ``lstm``, ``ranp`` and ``cchp``, and Table I's ablations of CCHP,
``cchp_pm0.1``, ``cchp_pm1.0``, ``cchp_tf0.1``, ``cchp_tf0.5`` and
``cchp_tf0.9``: each the architecture ``cchp`` trained with the recipe of
that name (``cchp/training/recipes/``). For each name, :class:`ModelSpec`
holds its Table I label, its architecture and recipe, its config class,
whether it reads a context, whether it feeds its own twists back (teacher
forcing), and how a model of it is built, fitted, saved and loaded.
Training (:mod:`cchp.training`), checkpoints (:mod:`cchp.checkpoint`),
evaluation (:mod:`cchp.evaluation`), the CLI and the simulator's checkpoint
loading read this table; nothing else tests a model's name.

No torch at import (``cchp --help`` reads it); the builders import the
networks when called.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

from cchp.core.errors import DataError
from cchp.model.configs import CCHPConfig, LSTMConfig
from cchp.model.motion_cloning import MotionCloning, MotionCloningParams
from cchp.model.settings import settings_of

#: the paper's model, the row the figures of ``cchp eval`` show first
MAIN_MODEL = "cchp"


@dataclass(frozen=True)
class ModelSpec:
    """What one registry name is.

    ``name``: the registry name; ``label``: Table I's row label; ``arch``: the
    architecture (the name itself, or ``"cchp"`` for an ablation row);
    ``recipe``: the training recipe it is trained with (``"default"``, or the
    ablation's); ``config``: the class of the model's config (a checkpoint's
    ``config``); ``settings``: the class whose fields ``--set model.NAME=...``
    reaches (None: the model has none); ``fixed``: settings the architecture
    fixes; ``uses_context``: reads a context of the user's clips;
    ``teacher_forcing``: feeds its own previous twist back (the p_TF schedule
    applies).
    """

    name: str
    label: str
    arch: str
    recipe: str
    config: type
    settings: type | None
    uses_context: bool
    teacher_forcing: bool
    fixed: Mapping[str, object] = field(default_factory=dict)
    _build: Callable | None = None
    _fit: Callable | None = None
    _load: Callable | None = None

    @property
    def trains(self) -> bool:
        """Trained by gradient steps (False: fitted in closed form, motion cloning)."""
        return self._build is not None

    def check_settings(self, overrides: Mapping[str, object]) -> None:
        """UsageError unless every key of ``overrides`` is a setting of this model the architecture leaves free."""
        if self.settings is None:
            if overrides:
                raise DataError(f"{self.arch} has no model settings (got model.{sorted(overrides)[0]})")
            return
        known = settings_of(self.settings)
        for key, value in overrides.items():
            if key not in known:
                raise DataError(f"model.{key} is not a setting of {self.arch} ({self.settings.__name__}: "
                                 f"{', '.join(known)})")
            if key in self.fixed and value != self.fixed[key]:
                raise DataError(f"model.{key} is fixed by the model: {self.arch} has {key}={self.fixed[key]}")

    def build(self, overrides: Mapping[str, object], norm, rate_hz: float, context_steps: float | None = None):
        """A fresh trainable model: its config from ``overrides`` (setting name -> value), normaliser
        ``norm`` (:class:`cchp.data.Normaliser`), frames at ``rate_hz``; ``context_steps``: the training
        contexts' typical length in steps (CCHP / RANP's ridge prior is worth that many unless set)."""
        if self._build is None:
            raise DataError(f"{self.arch} is fitted in closed form, not built for training")
        self.check_settings(overrides)
        return self._build(self, dict(overrides), norm, rate_hz, context_steps)

    def fit(self, clips, rate_hz: float):
        """The model fitted in closed form on train clips (objects with x (n, 21, 3) m, y (n, 6) m/s rad/s)."""
        if self._fit is None:
            raise DataError(f"{self.arch} is trained by gradient steps, not fitted")
        return self._fit(clips, rate_hz)

    def load(self, config: dict, weights: dict | None, norm, rate_hz: float, meta: dict):
        """The model a checkpoint describes: its ``config`` dict, weights (a state dict; None for MC),
        normaliser, frame rate (Hz) and meta."""
        assert self._load is not None  # every registry entry loads
        return self._load(self, config, weights, norm, rate_hz, meta)

    def training_sampler(self, config):
        """The sampler settings this model trains with: ``config`` (a :class:`cchp.training.SamplerConfig`),
        without the twist remapping for a model that reads no context (an LSTM would only see noise)."""
        from dataclasses import replace

        return config if self.uses_context else replace(config, remap_p=0.0)

    @staticmethod
    def dump(model) -> tuple[dict, dict | None]:
        """A model's ``config`` dict and its weights (a detached state dict; None for MC), for a checkpoint."""
        if isinstance(model, MotionCloning):
            return model.params.to_dict(), None
        return model.config.to_dict(), {k: v.detach().clone() for k, v in model.net.state_dict().items()}


def _build_cchp(spec: ModelSpec, over: dict, norm, rate_hz: float, context_steps: float | None):
    from cchp.model.twist import NetTwistModel

    if over.get("ridge_dim", CCHPConfig.ridge_dim) and "ridge_ref_steps" not in over:
        over["ridge_ref_steps"] = context_steps
    return NetTwistModel.fresh(spec.arch, CCHPConfig(**{**over, **spec.fixed}), norm, rate_hz)


def _load_cchp(spec: ModelSpec, config: dict, weights: dict, norm, rate_hz: float, meta: dict):
    from cchp.model.net import CCHPNet
    from cchp.model.twist import NetTwistModel

    net = CCHPNet(CCHPConfig.from_dict(config))
    net.load_state_dict(weights)
    return NetTwistModel(spec.arch, net, norm, rate_hz, meta)


def _build_lstm(spec: ModelSpec, over: dict, norm, rate_hz: float, context_steps: float | None):
    from cchp.model.lstm import LSTMTwistModel

    return LSTMTwistModel.fresh(LSTMConfig(**over), norm, rate_hz)


def _load_lstm(spec: ModelSpec, config: dict, weights: dict, norm, rate_hz: float, meta: dict):
    from cchp.model.lstm import LSTMNet, LSTMTwistModel

    net = LSTMNet(LSTMConfig.from_dict(config))
    net.load_state_dict(weights)
    return LSTMTwistModel(net, norm, rate_hz, meta)


def _fit_mc(clips, rate_hz: float) -> MotionCloning:
    return MotionCloning.fit(clips, rate_hz=rate_hz)


def _load_mc(spec: ModelSpec, config: dict, weights, norm, rate_hz: float, meta: dict) -> MotionCloning:
    model = MotionCloning(MotionCloningParams.from_dict(config))
    model.meta = dict(meta)
    return model


def _cchp_like(name: str, label: str, arch: str, recipe: str, autoregressive: bool) -> ModelSpec:
    return ModelSpec(name, label, arch, recipe, CCHPConfig, CCHPConfig, True, autoregressive,
                     {"autoregressive": autoregressive}, _build_cchp, None, _load_cchp)


_ABLATIONS = {"pm0.1": "p_M=0.1", "pm1.0": "p_M=1.0", "tf0.1": "p_TF=0.1", "tf0.5": "p_TF=0.5", "tf0.9": "p_TF=0.9"}

#: every registry name -> its :class:`ModelSpec`, in Table I's row order
REGISTRY: Mapping[str, ModelSpec] = {
    "mc": ModelSpec("mc", "Motion cloning", "mc", "default", MotionCloningParams, None, False, False,
                    _fit=_fit_mc, _load=_load_mc),
    "lstm": ModelSpec("lstm", "LSTM", "lstm", "default", LSTMConfig, LSTMConfig, False, False,
                      _build=_build_lstm, _load=_load_lstm),
    "ranp": _cchp_like("ranp", "RANP", "ranp", "default", False),
    "cchp": _cchp_like("cchp", "CCHP", "cchp", "default", True),
    **{f"cchp_{r}": _cchp_like(f"cchp_{r}", f"CCHP {label}", "cchp", r, True) for r, label in _ABLATIONS.items()},
}
#: Table I's rows, in order
ROWS: tuple[str, ...] = tuple(REGISTRY)
#: the architectures (the names a checkpoint's ``model`` may hold)
ARCHITECTURES: tuple[str, ...] = tuple(n for n, s in REGISTRY.items() if s.arch == n)


def model_spec(name: str) -> ModelSpec:
    """The :class:`ModelSpec` of a registry name (UsageError listing the names otherwise)."""
    try:
        return REGISTRY[name]
    except KeyError:
        raise DataError(f"a model is one of {', '.join(ARCHITECTURES)} or a Table I row "
                         f"({', '.join(n for n in ROWS if n not in ARCHITECTURES)}), got {name!r}") from None


def row_label(name: str) -> str:
    """Table I's label of a row name (the name itself when it is not a registry name)."""
    spec = REGISTRY.get(name)
    return spec.label if spec else name


def row_for(arch: str, recipe: str) -> str:
    """The registry name of ``arch`` trained with ``recipe`` (a Table I row), else ``arch`` itself."""
    return next((n for n, s in REGISTRY.items() if s.arch == arch and s.recipe == recipe), arch)
