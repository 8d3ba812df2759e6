"""The one place an online policy is assembled: a model, the user's context and the speed limits, checked.

``cchp run``, ``cchp live`` (cameras and ``--simulate``), ``cchp validate`` (clips and live recordings),
``cchp study`` and the demo all go through :func:`check_policy_inputs` (the study steps the model
itself) or :func:`build_policy`, so every path checks the same things:

- a model that reads a context gets one (:class:`MissingContext` otherwise), of at least one clip;
- the context's clips were sampled at the model's frame rate;
- the model reads the toolkit's feature set: a model of another feature set can only come from a
  checkpoint, and :func:`cchp.checkpoint.load_model` refuses it;
- the limits are within the arm's (:class:`cchp.policy.safety.SafetyConfig` refuses more) and the
  filter runs at the model's rate.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

from cchp.core.errors import DataError
from cchp.policy.online import OnlinePolicy
from cchp.policy.safety import SafetyConfig

__all__ = ["MissingContext", "SeveralUsers", "UserContext", "build_policy", "check_policy_inputs", "load_user_context"]


class MissingContext(DataError):
    """A model that reads a context was given none (the command line names its context option)."""


@dataclass(frozen=True)
class UserContext:
    """One user's context: ``clips`` a list of ``(x (n, 21, 3) m, y (n, 6) m/s rad/s)``, sampled at
    ``rate_hz``; ``user`` the user id (None when not known)."""

    clips: list
    rate_hz: float
    user: str | None = None


class SeveralUsers(DataError):
    """A context data set holds several users' clips and none was named."""


def load_user_context(path: str | Path, user: str | None = None) -> UserContext:
    """The clips of ``user`` (default: the only user) in the context data set at ``path``, each checked
    (:func:`quality.load_context`); :class:`SeveralUsers` when the set holds several and none is named."""
    from annotate import ClipDataset
    from quality import load_context

    ds = ClipDataset(path)
    users = ds.user_ids()
    if user is None and len(users) > 1:
        raise SeveralUsers(f"{path} holds the clips of {len(users)} users ({', '.join(users[:5])})")
    return UserContext(load_context(path, user), ds.rate_hz, user or (users[0] if users else None))


def check_policy_inputs(model, context: UserContext | None) -> None:
    """DataError unless ``model`` can run online on ``context`` (see the module docstring)."""
    if not model.uses_context:
        return
    if context is None:
        raise MissingContext(f"model {model.name} needs a context: a clip data set of the user")
    if not context.clips:
        raise DataError(f"the context of model {model.name} has no clips")
    if abs(context.rate_hz - model.rate_hz) > 1e-6:
        raise DataError(f"the context holds clips at {context.rate_hz:g} Hz but the model reads "
                        f"{model.rate_hz:g} Hz frames: record the context at the model's rate")


def build_policy(model, context: UserContext | None, limits: SafetyConfig | None = None, z_mode: str = "mean",
                 seed: int = 0) -> OnlinePolicy:
    """The checked :class:`OnlinePolicy` of ``model`` on ``context`` (ignored by a context-free model),
    behind the safety filter with ``limits`` (default :class:`SafetyConfig`'s) at the model's rate."""
    check_policy_inputs(model, context)
    safety = replace(limits or SafetyConfig(), rate_hz=model.rate_hz)
    clips = context.clips if (model.uses_context and context is not None) else None
    return OnlinePolicy(model, clips, safety, z_mode=z_mode, seed=seed)
