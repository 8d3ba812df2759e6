"""``cchp live``: drive a robot (simulated, or an arm behind the UDP link) from a trained policy and two
cameras, recording everything (docs/live.md). Heavy imports happen inside the command."""

from __future__ import annotations

import argparse
from pathlib import Path

from cchp.core.commands import CommandTree, add_checkpoint, add_out, add_speed_limits, check_speed_limits, option_values
from cchp.core.errors import DataError, UsageError
from collect import add_foxglove_options, add_rig_options, foxglove_from_args

EXAMPLE = """\
cchp live --checkpoint models/cchp.pt --context ctx --cam0 0 --cam1 1 --calibration calib.json \
--detector openpose:op/cam0,op/cam1 -o live.mcap
cchp live --checkpoint models/mc.pt --cam0 c0.avi --cam1 c1.avi --calibration calib.json --realtime \
--robot udp://127.0.0.1:9870 -o live.mcap --json
cchp live --simulate --sim-seed 1 -o live/sim.mcap   # no cameras: a simulated user and its own context
cchp live --simulate --speed 4 --max-seconds 60 --no-view -o live/sim2.mcap"""


def register(tree: CommandTree) -> None:
    from cchp.live.session import MAX_STALL_S
    from cchp.policy.safety import SafetyConfig
    from cchp.sim.cli import add_recording_validator

    add_recording_validator("live", validate_recording)  # `cchp validate LIVE.mcap` (the command is cchp.sim's)

    p = tree.command("live", _live, example=EXAMPLE,
                     help="drive a robot from two cameras and a trained policy (safety filter, stop on any fault), "
                          "recording everything")
    add_rig_options(p, cameras_required=False)
    add_foxglove_options(p)
    add_checkpoint(p, "the trained model (cchp train), or a released one by name (default: 'default', the "
                      "released CCHP; also ranp-default, lstm-default, mc-default)")
    p.add_argument("--context", help="context clip data set of the user (cchp context new-user); needed by cchp/ranp "
                                     "(with --simulate, default: the simulated user's own, written to OUT-context/)")
    p.add_argument("--user", help="the context's user, when it holds several (also the recording's user id)")
    p.add_argument("--robot", default="sim", metavar="sim|udp://HOST:PORT",
                   help="'sim': the simulated Gen3 with a live page (default); udp://HOST:PORT: one twist datagram "
                        "per frame to a receiver (docs/robot-link.md)")
    add_speed_limits(p, SafetyConfig.max_linear, SafetyConfig.max_angular)
    add_out(p, "MCAP file to create (never overwritten): everything the loop saw and sent")
    p.add_argument("--max-seconds", type=float, help="stop after this much capture time (default: until the "
                                                     "sources end or Ctrl-C)")
    p.add_argument("--world-yaw", type=float, default=0.0,
                   help="robot base yaw against the calibration's world frame (deg, about z; default 0)")
    p.add_argument("--stall-timeout", type=float, default=0.1,
                   help=f"longest gap between two twists before the robot is stopped, s (default 0.1, at most "
                        f"{MAX_STALL_S}); also the receiver's deadman")
    p.add_argument("--no-view", action="store_true", help="--robot sim: do not serve the live page")
    p.add_argument("--view-port", type=int, default=8092, help="--robot sim: port of the live page on 127.0.0.1 "
                                                               "(default 8092)")
    g = p.add_argument_group("without cameras (--simulate)")
    g.add_argument("--simulate", action="store_true",
                   help="no cameras: a simulated user performs the 32 cues of the new-user protocol before two "
                        "simulated cameras (the sensing model of cchp datasets synth), in real time; ends after the "
                        "last cue (about 243 s) or at --max-seconds (docs/live.md)")
    g.add_argument("--sim-seed", type=int, help="seed of the simulated user (default 0; as cchp context new-user)")
    g.add_argument("--sim-family", help="style family of the simulated user (default: drawn)")
    g.add_argument("--sim-inconsistent", action="store_true", help="simulate an inconsistent user")
    g.add_argument("--sim-occlusions", action="store_true",
                   help="keep the sensing model's occlusion episodes (off by default: each hides the hand past "
                        "the brake time, a hand_lost fault that ends the run)")
    g.add_argument("--speed", type=float,
                   help="the simulated cameras' clock against real time (default 1; e.g. 4 runs 4 times faster)")


def robot_address(spec: str) -> tuple[str, int] | None:
    """``--robot``: None for 'sim', (host, port) for ``udp://HOST:PORT`` whose host resolves; UsageError
    otherwise, before anything is written (a simulated user's context, the recording)."""
    if spec == "sim":
        return None
    import socket

    from cchp.robot.udp import parse_udp_url

    try:
        host, port = parse_udp_url(spec)
    except ValueError as e:
        raise UsageError(f"--robot: {e} (or 'sim')") from e
    try:
        socket.getaddrinfo(host, int(port), type=socket.SOCK_DGRAM)
    except OSError as e:  # socket.gaierror included: a host name that does not resolve
        raise UsageError(f"--robot {spec}: {e.strerror or e}") from e
    return host, port


def _policy(args: argparse.Namespace, model=None):
    """The online policy (model, the user's context, the speed limits) and the recording's user id."""
    from cchp.checkpoint import load_model
    from cchp.policy.cli import policy_for
    from cchp.policy.safety import SafetyConfig

    model = model or load_model(args.checkpoint)
    policy, user = policy_for(model, args.context, args.user, SafetyConfig(max_linear=args.max_linear,
                                                                          max_angular=args.max_angular))
    return policy, user or "unknown"


def _config(args: argparse.Namespace, user: str):
    from cchp.live.session import LiveConfig

    with option_values():  # a refused value is a usage error
        return LiveConfig(user_id=user, handler_id="cchp live", stall_timeout_s=args.stall_timeout,
                          world_yaw_deg=args.world_yaw, max_seconds=args.max_seconds, synthetic=args.simulate)


def _robot(address: tuple[str, int] | None, args: argparse.Namespace, cfg, rate_hz: float):
    from cchp.live.backends import SimRobot, UdpRobot

    if address is not None:
        try:
            return UdpRobot(*address, max_age_s=cfg.stall_timeout_s)
        except OSError as e:  # socket.gaierror included: a host name that does not resolve
            raise UsageError(f"--robot {args.robot}: {e.strerror or e}") from e
    from cchp.sim.control import ControllerConfig
    from cchp.sim.replay import ReplayConfig

    ctl = ControllerConfig(dt=1.0 / rate_hz, max_linear=args.max_linear, max_angular=args.max_angular)
    return SimRobot(ReplayConfig(controller=ctl, world_yaw_deg=args.world_yaw))


_SIM_ONLY = (("--sim-seed", "sim_seed"), ("--sim-family", "sim_family"), ("--sim-inconsistent", "sim_inconsistent"),
             ("--sim-occlusions", "sim_occlusions"), ("--speed", "speed"))
_CAMERA_ONLY = (("--cam0", "cam0"), ("--cam1", "cam1"), ("--calibration", "calibration"), ("--box", "box"),
                ("--realtime", "realtime"))


def _check_source(args: argparse.Namespace) -> None:
    """Cameras (--cam0/--cam1/--calibration) or --simulate, not both, and their own options only: UsageError."""
    if not args.simulate:
        given = [flag for flag, name in _SIM_ONLY if getattr(args, name) not in (None, False)]
        if given:
            raise UsageError(f"{given[0]} goes with --simulate (a simulated user before simulated cameras)")
        missing = [flag for flag, name in _CAMERA_ONLY[:3] if not getattr(args, name)]
        if missing:
            raise UsageError(f"cchp live needs {', '.join(missing)} (the two cameras and their calibration), or "
                             "--simulate to try it without cameras")
        return
    given = [flag for flag, name in _CAMERA_ONLY if getattr(args, name)]
    given += ["--detector"] if args.detector != "none" else []
    if given:
        raise UsageError(f"--simulate uses the simulated rig (its cameras, calibration, box and hand detector): "
                         f"drop {'/'.join(given)}")
    from cchp.live.simulate import MAX_SPEED
    from collect import ALL_FAMILIES

    if args.sim_family and args.sim_family not in ALL_FAMILIES:
        raise UsageError(f"--sim-family {args.sim_family!r}: choose one of {', '.join(ALL_FAMILIES)}")
    args.speed = 1.0 if args.speed is None else args.speed
    args.sim_seed = 0 if args.sim_seed is None else args.sim_seed
    if not 0 < args.speed <= MAX_SPEED:
        raise UsageError(f"--speed must be in (0, {MAX_SPEED:g}], got {args.speed:g}")


def _simulated_context(args: argparse.Namespace, model) -> str | None:
    """--simulate without --context, for a model that needs one: the simulated user's own context, written to
    OUT-context/ as ``cchp context new-user --simulate`` writes it; its path (None: none is needed)."""
    from cchp.core.console import log
    from cchp.live.simulate import DEFAULT_USER, context_dir, simulated_context, user_spec

    if args.context or not model.uses_context:
        return args.context
    out = context_dir(args.out)
    if out.exists():
        raise DataError(f"{out} exists (the simulated user's context goes there); choose another -o, or pass it "
                        f"with --context {out}")
    spec = user_spec(args.sim_seed, args.sim_family, args.sim_inconsistent, args.user or DEFAULT_USER)
    simulated_context(spec, out, seed=args.sim_seed)
    log(f"context of the simulated user {spec.id} (cchp context new-user --simulate): {out}")
    return str(out)


def _simulated_rig(args: argparse.Namespace, user: str):
    from cchp.core.console import log
    from cchp.live.simulate import live_rig, user_spec

    spec = user_spec(args.sim_seed, args.sim_family, args.sim_inconsistent, user)
    log(f"simulated user {spec.id} (seed {args.sim_seed}, {spec.family}) performs the 32 new-user cues "
        f"at {args.speed:g}x real time")
    return live_rig(spec, speed=args.speed, seed=args.sim_seed, occlusions=args.sim_occlusions)


def _check_options(args: argparse.Namespace):
    """Every option checked, and the recording's path free, before anything is written (the simulated user's
    context included): the robot's address (None: 'sim') and the session's :class:`LiveConfig`."""
    from cchp.policy.safety import KINOVA_MAX_ANG_RAD_S, KINOVA_MAX_LIN_M_S

    _check_source(args)
    address = robot_address(args.robot)
    cfg = _config(args, "unknown")
    check_speed_limits(args, KINOVA_MAX_LIN_M_S, KINOVA_MAX_ANG_RAD_S)
    if Path(args.out).exists():
        raise DataError(f"{args.out} exists; every session is kept, choose another name")
    return address, cfg


def _live(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from cchp.checkpoint import load_model
    from cchp.core.console import emit, json_event
    from cchp.live.faults import LiveFault
    from collect import open_rig

    address, cfg = _check_options(args)
    args.checkpoint = args.checkpoint or "default"  # the released CCHP
    model = load_model(args.checkpoint)
    if args.simulate:
        args.context = _simulated_context(args, model)
    policy, user = _policy(args, model)
    if args.simulate and user == "unknown":  # a model without a context
        from cchp.live.simulate import DEFAULT_USER

        user = DEFAULT_USER
    cfg = replace(cfg, user_id=user)
    rig = _simulated_rig(args, user) if args.simulate else open_rig(args)
    summary = _session(args, address, policy, cfg, rig, user)
    if args.json:
        json_event("summary", summary.to_dict())
    else:
        emit(summary.to_dict(), False, _summary_text)
    if summary.fault is not None:
        raise LiveFault(summary.fault)
    return 0


def _session(args: argparse.Namespace, address, policy, cfg, rig, user: str):
    """The robot (and its page) open, Ctrl-C handled, one :func:`cchp.live.run_live`; its summary."""
    import contextlib

    from cchp.core.console import json_event, log
    from cchp.live.session import run_live
    from collect import status_printer, stop_on_signals

    show = status_printer(lambda st: st.line())

    def status(st) -> None:
        show(st)
        if args.json:
            json_event("status", st.event())

    def on_fault(fault) -> None:
        if args.json:
            json_event("fault", fault.to_dict())

    with contextlib.ExitStack() as stack:
        robot = stack.enter_context(_robot(address, args, cfg, policy.model.rate_hz))
        views = []
        if address is None and not args.no_view:
            from cchp.live.sim_page import LiveView

            view = stack.enter_context(LiveView(robot, rig.box_model.size_m, cfg.world_to_base, port=args.view_port))
            log(f"live page: {view.url}")
            views.append(view)
        stop = stack.enter_context(stop_on_signals("the live session (the robot is stopped first)"))
        meta = {"checkpoint": str(args.checkpoint), "context": str(args.context or ""), "user": user}
        if args.simulate:
            meta["simulated"] = (f"user seed {args.sim_seed}, family {rig.user.spec.family}, speed {args.speed:g}, "
                                 f"occlusions {'on' if args.sim_occlusions else 'off'}")
        tap = stack.enter_context(foxglove_from_args(args))  # --foxglove: the recorded topics, live
        return run_live(args.out, rig, policy, robot, cfg, status=status, on_fault=on_fault, stop=stop,
                        views=views, metadata=meta, tap=tap)


def _summary_text(s: dict) -> str:
    lat = s["latency_ms"]
    figure = "no twist sent" if not lat["n"] else (f"frame arrival -> sent p50 {lat['p50']:.1f} ms, "
                                                   f"p99 {lat['p99']:.1f} ms")
    return (f"wrote {s['path']}: {s['pairs']} frame pairs, {s['sent']} twists to {s['robot']} in "
            f"{s['duration_s']:.1f} s ({figure}); hand seen {100 * s['hand_seen_fraction']:.0f}%, box tracked "
            f"{100 * s['box_valid_fraction']:.0f}%; stopped: {s['stop_reason']}")


# cchp validate LIVE.mcap -------------------------------------------------------------------------

def validate_recording(args: argparse.Namespace, cfg, fits_here: bool = False) -> int:
    """``cchp validate`` on a ``cchp live`` recording (:mod:`cchp.live.validate`): the report, sim.mcap."""
    import json

    from cchp.core.console import emit, to_json
    from cchp.core.files import atomic_write_json
    from cchp.live.validate import text, validate_live
    from cchp.sim.bullet import Gen3Sim
    from cchp.sim.mcap_out import write_sim_mcap

    for given, flag in ((args.split, "--split"), (args.limit, "--limit"), (args.online, "--online"),
                        (args.world_yaw, "--world-yaw")):
        if given:
            raise UsageError(f"{flag} applies to a clip data set; a live recording is validated whole (its twists "
                             "in base_link, as sent)")
    if fits_here:
        raise UsageError("--checkpoint mc fits motion cloning on a split's clips; for a live recording give a "
                         "checkpoint file or a released model's name (default: the session's)")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    factory = None if args.no_policy else (lambda meta, safety: _rerun_policy(args, meta, safety))
    with Gen3Sim(cfg.replay.box, gui=args.gui, urdf_path=args.urdf) as sim:
        doc, rep, replay_cfg, steps = validate_live(args.dataset, cfg.replay, factory, sim)
    outputs = {"report": str(out / "report.json")}
    if not args.no_mcap:
        meta = {"recording": str(args.dataset), "model": str(doc["model"])}
        outputs["mcap"] = str(write_sim_mcap(out / "sim.mcap", ["live"], [rep], [steps.base], replay_cfg, meta))
    doc["outputs"] = outputs
    atomic_write_json(out / "report.json", json.loads(to_json(doc)))
    emit(doc, args.json, text)
    return 0


def _rerun_policy(args: argparse.Namespace, meta: dict, safety):
    """The policy to re-run on a live recording's hand: (OnlinePolicy, checkpoint), or (None, why not)."""
    from cchp.checkpoint import load_model
    from cchp.policy.assemble import SeveralUsers, build_policy, load_user_context

    checkpoint = args.checkpoint or meta.get("checkpoint")
    if not checkpoint:
        return None, "the recording names no checkpoint: pass --checkpoint"
    try:
        model = load_model(checkpoint)
    except DataError as e:
        raise DataError(f"cannot re-run the session's policy: {e} (pass --checkpoint, or --no-policy)") from e
    ctx = None
    if model.uses_context:
        context = args.context or meta.get("context")
        if not context:
            return None, f"model {model.name} needs a context: pass --context"
        user = args.user or meta.get("user")
        try:
            ctx = load_user_context(context, None if user in (None, "", "unknown") else user)
        except SeveralUsers as e:
            raise DataError(f"{e}: pass --user") from e
    return build_policy(model, ctx, safety), str(checkpoint)
