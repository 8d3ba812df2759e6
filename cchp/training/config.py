"""What defines a training run: :class:`TrainConfig` (optimiser, schedule, stopping) with its
:class:`SamplerConfig` (how batches of contexts and targets are drawn) and the model's settings.

Every field is declared once, with its default and help line
(:func:`cchp.model.settings.setting`); ``cchp train`` generates its flags from
these declarations, and recipes (:mod:`cchp.training.recipe`), ``--config``
files and ``--set`` reach every field. The settings layout, used by recipes,
``--config`` files and a checkpoint's ``meta.train``::

    {"train": {TrainConfig's own fields}, "sampler": {SamplerConfig's fields},
     "model": {"name": registry name, the model config's fields this run sets}}

No torch here (``cchp --help`` reads these declarations).
"""

from __future__ import annotations

from dataclasses import dataclass

from cchp.model.contract import CONTEXT_CLIPS
from cchp.core.errors import CchpError, DataError
from cchp.features.clips import REMAP_KINDS
from cchp.model.registry import ARCHITECTURES, ROWS, model_spec
from cchp.model.settings import coerce, from_plain, plain, setting, settings_of


@dataclass(frozen=True)
class SamplerConfig:
    """How a training batch is drawn (:class:`cchp.training.ContextSampler`; the paper's section V-A).

    A target's context comes from its own user: with probability ``p_match``
    (p_M) it holds a clip with the target's motion, otherwise none. Keypoints
    get Gaussian noise of variance ``noise_var`` (m^2) before the features.
    ``remap_p`` (not in the paper): with that probability a user's twists in
    a batch, targets and context alike, go through a random signed
    permutation of the linear and of the angular axes (a user who maps the
    hand to other axes), so the model must read the map from the context.
    ``match_self`` (not in the paper): where the pool holds no other clip of
    the target's user and motion, a p_M draw puts the target clip itself in
    the context (under its own noise draw) instead of nothing.
    """

    p_match: float = setting(0.5, "p_M: probability the target's motion is in its context", flag="--p-match")
    context_clips: int = setting(CONTEXT_CLIPS, "clips in a target's context (the paper's Table I protocol)",
                                 flag="--context-clips")
    batch_size: int = setting(32, "targets per batch", flag="--batch-size")
    noise_var: float = setting(1e-6, "variance of the keypoint noise added before the features (m^2)")
    remap_p: float = setting(0.5, "probability a user's twist axes are remapped in a batch (cchp, ranp; 0: the "
                                  "paper's training; docs/model.md)")
    match_self: bool = setting(True, "where the user has no other train clip of the target's motion, p_M puts "
                                     "the target clip itself in the context (false: the paper's sampler)")
    remap_kind: str = setting("axes", "the remap drawn: axes (signed permutations within translation and within "
                                      "rotation) or orthogonal (any 6 x 6 orthogonal map, mixing the two; "
                                      "cchp.features.random_remap)")

    def __post_init__(self) -> None:
        for name in ("p_match", "remap_p"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise DataError(f"{name} must be in [0, 1], got {getattr(self, name)}")
        if self.remap_kind not in REMAP_KINDS:
            raise DataError(f"remap_kind must be one of {', '.join(REMAP_KINDS)}, got {self.remap_kind!r}")
        if self.context_clips < 1 or self.batch_size < 1:
            raise DataError("context_clips and batch_size must be >= 1")
        if self.noise_var < 0:
            raise DataError("noise_var must be >= 0")


@dataclass(frozen=True)
class TrainConfig:
    """Everything that defines a training run (saved in the checkpoint's ``meta.train``).

    p_TF schedule: ``p_tf_start`` for ``p_tf_hold_steps`` steps, then linear to
    ``p_tf_end`` over ``p_tf_decay_steps`` steps; a constant p_TF has
    ``p_tf_end == p_tf_start``. The default is a constant 0: the decoder is
    trained free-running, as it is validated and evaluated (under the paper's
    0.9 held for 600 steps, recipe ``paper``, the cell learns to copy the
    fed-back true twist and free-running validation rises while p_TF is high,
    docs/model.md). ``model_overrides``: the
    fields of the model's config (:attr:`cchp.model.ModelSpec.settings`) this
    run sets; the rest keep their defaults.
    """

    model: str = setting("cchp", "the model to train: " + " | ".join(ARCHITECTURES) + ", or a Table I row ("
                         + ", ".join(r for r in ROWS if r not in ARCHITECTURES) + ": cchp with that recipe)",
                         flag="--model")
    lr: float = setting(5e-4, "Adam learning rate", flag="--lr")
    max_steps: int = setting(1500, "maximum optimiser steps", flag="--steps")
    max_minutes: float | None = setting(None, "stop after this many minutes (null: no limit)", flag="--minutes")
    p_tf_start: float = setting(0.0, "teacher forcing probability p_TF at the start", flag="--p-tf")
    p_tf_hold_steps: int = setting(0, "steps p_TF stays at its start value", flag="--p-tf-hold")
    p_tf_end: float = setting(0.0, "p_TF after its linear fall", flag="--p-tf-end")
    p_tf_decay_steps: int = setting(0, "steps of p_TF's linear fall (recipe paper: 600)")
    val_fraction: float = setting(0.1, "train clips held out (per user) for early stopping", flag="--val-fraction")
    val_every: int = setting(50, "steps between validations (and early-stop checks)", flag="--val-every")
    patience: int = setting(8, "validations without improvement before stopping", flag="--patience")
    checkpoint_every: int = setting(50, "steps between checkpoint writes")
    grad_clip: float = setting(10.0, "largest gradient norm (clipped above)")
    seed: int = setting(0, "seed of the initial weights, the batches and the teacher-forcing draws", flag="--seed")
    threads: int | None = setting(None, "torch CPU threads (null: torch's, all cores; the recurrences' time loops "
                                        "always run on one, the batched products on these; 1 on a busy machine)",
                                  flag="--threads")
    sampler: SamplerConfig = setting(help="how batches are drawn (SamplerConfig)", factory=SamplerConfig)
    model_overrides: dict = setting(help="the model config's fields this run sets", factory=dict)

    def __post_init__(self) -> None:
        if self.model not in ARCHITECTURES:
            model_spec(self.model)  # an unknown name: the registry's message
            raise DataError(f"{self.model} is a Table I row: give its architecture and recipe "
                             f"(cchp.training.resolve_config does)")
        spec = model_spec(self.model)
        spec.check_settings(self.model_overrides)
        if spec.settings is not None:
            try:
                spec.settings(**{**self.model_overrides, **spec.fixed})
            except (CchpError, TypeError) as e:
                raise DataError(f"model settings: {e}") from e
        if not (self.lr > 0 and self.max_steps >= 1):
            raise DataError("lr must be > 0, max steps >= 1")
        for name in ("p_tf_start", "p_tf_end"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise DataError(f"{name} must be in [0, 1]")
        if min(self.p_tf_hold_steps, self.p_tf_decay_steps) < 0 or self.val_every < 1 or self.patience < 1:
            raise DataError("schedule steps must be >= 0, val_every and patience >= 1")
        if self.max_minutes is not None and not self.max_minutes > 0:
            raise DataError("max_minutes must be > 0")
        if self.threads is not None and self.threads < 1:
            raise DataError("threads must be >= 1")
        if not 0.0 <= self.val_fraction < 1.0:
            raise DataError(f"val_fraction must be in [0, 1), got {self.val_fraction}")

    def p_tf(self, step: int) -> float:
        """Teacher-forcing probability at optimiser step ``step`` (0-based)."""
        if step < self.p_tf_hold_steps or self.p_tf_decay_steps == 0:
            return self.p_tf_start
        frac = min(1.0, (step - self.p_tf_hold_steps) / self.p_tf_decay_steps)
        return self.p_tf_start + frac * (self.p_tf_end - self.p_tf_start)

    def schedule_end(self) -> int:
        """First step at which p_TF is constant: early stopping counts only from here.

        While p_TF still falls, a model that copies the fed-back truth looks
        worse free-running than it will be (the paper's p_TF = 0.9 row), so
        validations then update the best weights but never stop the run.
        Models without fed-back twists (RANP, LSTM, MC) and constant p_TF: 0.
        """
        if (not model_spec(self.model).teacher_forcing or self.p_tf_end == self.p_tf_start
                or self.p_tf_decay_steps == 0):
            return 0
        return self.p_tf_hold_steps + self.p_tf_decay_steps

    def to_dict(self) -> dict:
        """The settings layout (module docstring), complete: every train and sampler field, the model's name
        and the model fields this run sets."""
        own = {k: plain(getattr(self, k)) for k in train_fields()}
        return {"train": own, "sampler": plain(self.sampler),
                "model": {"name": self.model, **plain(self.model_overrides)}}

    @classmethod
    def from_dict(cls, d: dict) -> "TrainConfig":
        """A config from the settings layout (values coerced to the declared types); missing fields take
        their defaults, unknown sections and fields are an error."""
        unknown = sorted(set(d) - {"train", "sampler", "model"})
        if unknown:
            raise DataError(f"unknown section(s) {', '.join(unknown)} (sections: train, sampler, model)")
        own = train_fields()
        train = dict(d.get("train") or {})
        bad = sorted(set(train) - set(own))
        if bad:
            raise DataError(f"unknown train setting(s) {', '.join(bad)} (known: {', '.join(own)})")
        model = dict(d.get("model") or {})
        sampler = _without_removed(dict(d.get("sampler") or {}), "sampler")
        name = model.pop("name", settings_of(cls)["model"].default)
        spec = model_spec(name)
        spec.check_settings(model)
        decl = settings_of(spec.settings) if spec.settings else {}
        return cls(model=name, **{k: coerce(own[k].type, v, f"train.{k}") for k, v in train.items()},
                   sampler=from_plain(SamplerConfig, sampler, "sampler", missing_ok=True),
                   model_overrides={k: coerce(decl[k].type, v, f"model.{k}") for k, v in model.items()})


def train_fields() -> dict:
    """TrainConfig's own settings (the ``train`` section: all but the model name, sampler and model settings)."""
    return {k: s for k, s in settings_of(TrainConfig).items() if k not in ("model", "sampler", "model_overrides")}


#: settings that left the product (measured worse; notes/model-rounds.md), with the value that meant "off":
#: a settings file (a checkpoint's meta.train) that has them off still reads, one that turned them on is refused
REMOVED = {"sampler": {"hand_jitter": 0.0}}


def _without_removed(section: dict, name: str) -> dict:
    for key, off in REMOVED.get(name, {}).items():
        if key in section:
            if section[key] != off:
                raise DataError(f"{name}.{key}={section[key]} is a setting this toolkit no longer has "
                                 f"(measured worse, notes/model-rounds.md)")
            section = {k: v for k, v in section.items() if k != key}
    return section

