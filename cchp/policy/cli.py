"""``cchp run``: a trained policy, with its safety filter, on a recording's hand stream."""

from __future__ import annotations

import argparse

from cchp.core.commands import add_checkpoint, add_speed_limits, check_speed_limits
from cchp.core.errors import DataError, UsageError
from cchp.model.settings import settings_of
from cchp.policy.safety import KINOVA_MAX_ANG_RAD_S, KINOVA_MAX_LIN_M_S, SafetyConfig

RUN_EXAMPLE = """\
cchp run --checkpoint models/cchp.pt session.mcap --context ctx_dataset --json
cchp run --checkpoint models/mc.pt session.mcap --max-linear 0.2"""


def register(tree) -> None:
    p = tree.command("run", _run, help="run a trained policy (with its safety filter) on a recording's hand stream",
                     example=RUN_EXAMPLE)
    p.add_argument("recording", help="MCAP recording with /hand/keypoints")
    add_checkpoint(p, "the trained model (cchp train), or a released one by name (default: 'default', the "
                      "released CCHP; also ranp-default, lstm-default, mc-default)")
    p.add_argument("--context", help="context clip data set (the user's clips); needed by cchp/ranp")
    p.add_argument("--user", help="use only this user's clips of the context data set")
    p.add_argument("--z", default="mean", choices=("mean", "sample"), help="z: mean of q(z|C) or one sample")
    limits = settings_of(SafetyConfig)
    add_speed_limits(p, limits["max_linear"].default, limits["max_angular"].default)


def policy_for(model, context: str | None, user: str | None, limits: SafetyConfig, z_mode: str = "mean"):
    """The checked online policy of ``model`` (:func:`cchp.policy.build_policy`) on the context data set
    ``context`` (``--context``; its ``--user``'s clips), and the user id: the one assembly of ``cchp run``
    and ``cchp live``, with the library's refusals worded as the flags that fix them."""
    from cchp.policy.assemble import MissingContext, SeveralUsers, build_policy, load_user_context

    ctx = None
    if model.uses_context and context:
        try:
            ctx = load_user_context(context, user)
        except SeveralUsers as e:
            raise UsageError(f"{e}: name one with --user") from e
    try:
        return build_policy(model, ctx, limits, z_mode=z_mode), (ctx.user if ctx else user)
    except MissingContext as e:
        raise UsageError(f"model {model.name} needs --context (a clip data set of the user, "
                         "cchp context new-user)") from e


def _run(args: argparse.Namespace) -> int:
    from cchp.checkpoint.file import load_model
    from cchp.core.console import progress, to_json
    from collect import read_hand3d

    model = load_model(args.checkpoint or "default")
    check_speed_limits(args, KINOVA_MAX_LIN_M_S, KINOVA_MAX_ANG_RAD_S)
    limits = SafetyConfig(max_linear=args.max_linear, max_angular=args.max_angular)
    policy, _ = policy_for(model, args.context, args.user, limits, z_mode=args.z)
    t_ns, xyz, _ = read_hand3d(args.recording)
    if len(t_ns) == 0:
        raise DataError(f"{args.recording} has no /hand/keypoints messages")
    for t, frame in progress(zip(t_ns, xyz), "run", total=len(t_ns), unit="frame"):
        tw = policy.step(frame, t_s=int(t) * 1e-9)
        if args.json:
            print(to_json({"t_ns": int(t), "twist": tw.tolist(), "status": policy.status}, indent=None))
        else:
            print(f"{int(t)} " + " ".join(f"{v:+.4f}" for v in tw) + f" {policy.status}")
    return 0
