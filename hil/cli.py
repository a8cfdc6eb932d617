"""``hil``: the harness' command line.

Exit codes: 0 success / all checks passed, 1 the flight or suite failed its criteria,
2 bad input (unknown scenario, invalid file, bad arguments), 3 the harness itself failed,
128 + N stopped by signal N (130 SIGINT, 143 SIGTERM).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from hil import __version__
from hil.errors import FlightsInterrupted, HilError, ScenarioError

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_BAD_INPUT = 2
EXIT_HARNESS = 3


def _default_out(kind: str, name: str, seed: int | None) -> Path:
    suffix = "" if seed is None else f"-seed{seed}"
    return Path("runs") / kind / f"{name}{suffix}"


def _cmd_fly(args: argparse.Namespace) -> int:
    from hil.flight_job import run_flight_job

    return run_flight_job(
        scenario=args.scenario,
        seed=args.seed,
        out=args.out,
        stack_command=args.stack_command,
        mono=args.mono,
        realtime=args.realtime,
        speed=args.speed,
        duration_s=args.duration,
        images=not args.no_images,
        quiet=args.quiet,
        rig=args.rig,
        vehicle=args.vehicle,
        render=args.render,
    )


def _cmd_scenarios(args: argparse.Namespace) -> int:
    from hil.scenario import list_scenarios, load_scenario

    for name in list_scenarios():
        sc = load_scenario(name)
        print(f"{name:24s} {sc.description}")
    return EXIT_OK


def _cmd_check(args: argparse.Namespace) -> int:
    from hil.scenario import load_scenario

    sc = load_scenario(args.scenario)
    print(json.dumps(sc.model_dump(), indent=2))
    return EXIT_OK


def _cmd_replay(args: argparse.Namespace) -> int:
    from hil.record import RecordError
    from hil.record.cameras import camera_topics
    from hil.replay import run_replay

    try:
        topics = camera_topics(left=args.left_topic, right=args.right_topic, topics_file=args.topics)
        return run_replay(
            Path(args.bag), out=args.out, stack_command=args.stack_command, mono=args.mono,
            calibration=args.calibration, topics=topics, min_answered=args.min_answered, report=args.report,
        )
    except RecordError as exc:  # the bag or the topics file is not what we can read
        print(f"hil replay: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT


def _share(text: str) -> float:
    try:
        v = float(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"expected a share between 0 and 1, got '{text}'") from exc
    if not 0.0 <= v <= 1.0:
        raise argparse.ArgumentTypeError(f"expected a share between 0 and 1, got {text}")
    return v


def add_rig_vehicle_args(p: argparse.ArgumentParser) -> None:
    """``--rig`` and ``--vehicle`` (hil fly, campaign, acceptance)."""
    p.add_argument("--rig", default=None, metavar="PRESET|FILE",
                   help="fly this rig instead of the scenario's: a preset (sim, flight, forward) or a rig file "
                        "(rig geometry, the stack's calibration, Kalibr camchain, ROS camera_calibration pair)")
    p.add_argument("--vehicle", default=None, metavar="PRESET|FILE",
                   help="fly this airframe instead of the scenario's: a preset in fixtures/vehicle or a vehicle YAML")


def _cmd_import_calibration(args: argparse.Namespace) -> int:
    from vehicle.calibration_io import load_rig_file
    from vehicle.errors import ConfigError

    try:
        rig = load_rig_file(args.file, width=args.width, height=args.height,
                            mount_position_flu_m=tuple(args.mount) if args.mount else None, pitch_deg=args.pitch)
    except ConfigError as exc:
        raise ScenarioError(str(exc)) from exc
    out = rig.to_yaml(args.out)
    for n, c in rig.cameras.items():
        print(f"{n}: {c.distortion_model} {c.hfov_deg:.1f} x {c.vfov_deg:.1f} deg, "
              f"at {[round(float(x), 4) for x in c.T_body_camera[:3, 3]]} m (body FLU)")
    print(f"{rig.image_width}x{rig.image_height}; wrote {out} (python -m avoidance --calibration {out})")
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="hil", description="Deterministic HIL harness for wide-stereo obstacle avoidance")
    p.add_argument("--version", action="version", version=f"hil {__version__}")
    sub = p.add_subparsers(dest="command", required=True)

    fly = sub.add_parser("fly", help="fly one scenario closed loop (default: the paper's 25x25 m forest)")
    fly.add_argument("scenario", nargs="?", default=None, help="scenario name in fixtures/scenarios or a YAML path")
    fly.add_argument("--seed", type=int, default=None, help="override the scenario's seed")
    fly.add_argument("--out", type=Path, default=None, help="report folder (default runs/fly/<scenario>-seed<N>)")
    fly.add_argument("--stack-command", default=None, help="command line of the stack (default: python -m avoidance)")
    fly.add_argument("--mono", choices=["oracle", "cnn"], default=None, help="mono depth source of the stack")
    fly.add_argument("--realtime", action="store_true", help="pace to the wall clock instead of lockstep")
    fly.add_argument("--speed", type=float, default=1.0, help="speed factor in realtime mode")
    fly.add_argument("--duration", type=float, default=None, help="override the scenario's duration (s)")
    fly.add_argument("--no-images", action="store_true", help="do not record camera images in the bag")
    fly.add_argument("--quiet", action="store_true")
    fly.add_argument("--render", choices=["auto", "serial", "parallel"], default="auto",
                     help="lockstep: render the cameras in the harness process (serial), or in a second "
                          "process while the harness steps the physics on (parallel: the same flight, faster "
                          "where rendering is most of the work); auto (default): parallel on 2 or more cores "
                          "when the cameras are 320x240 or larger")
    add_rig_vehicle_args(fly)
    fly.set_defaults(func=_cmd_fly)

    imp = sub.add_parser("import-calibration",
                         help="a Kalibr camchain, ROS camera_calibration pair or rig file -> the stack's calibration YAML")
    imp.add_argument("file", type=Path, help="the calibration (see vehicle/calibration_io.py for the formats)")
    imp.add_argument("--out", type=Path, required=True, help="the stack's calibration YAML to write")
    imp.add_argument("--width", type=int, default=None, help="rescale to this width (default: the file's)")
    imp.add_argument("--height", type=int, default=None, help="rescale to this height (default: the file's)")
    imp.add_argument("--mount", type=float, nargs=3, default=None, metavar=("X", "Y", "Z"),
                     help="midpoint of the optical centres, body FLU metres (Kalibr/ROS; default 0.12 0 0.02)")
    imp.add_argument("--pitch", type=float, default=None, help="downward tilt of the pair in degrees (Kalibr/ROS)")
    imp.set_defaults(func=_cmd_import_calibration)

    sc = sub.add_parser("scenarios", help="list the shipped scenarios")
    sc.set_defaults(func=_cmd_scenarios)

    chk = sub.add_parser("check-scenario", help="validate a scenario file and print it resolved")
    chk.add_argument("scenario")
    chk.set_defaults(func=_cmd_check)

    rp = sub.add_parser("replay", help="feed a recorded bag's cameras to the stack open loop and compare commands")
    rp.add_argument("bag", help="a flight's report or bag folder (runs/fly/.../bag), or any rosbag2 (sqlite3, MCAP)")
    rp.add_argument("--out", type=Path, default=None)
    rp.add_argument("--stack-command", default=None)
    rp.add_argument("--mono", choices=["oracle", "cnn"], default=None, help="default: oracle when the bag has depth")
    rp.add_argument("--calibration", type=Path, default=None,
                    help="rig calibration (default: rig.yaml beside a flight's bag, else the bag's CameraInfo + /tf_static)")
    rp.add_argument("--left-topic", default=None, help="left camera topic (Image or CompressedImage; NAME/compressed also matches)")
    rp.add_argument("--right-topic", default=None, help="right camera topic")
    rp.add_argument("--topics", type=Path, default=None,
                    help="YAML with left, right (optional left_depth, right_depth, left_info, right_info)")
    rp.add_argument("--min-answered", type=_share, default=0.9, metavar="SHARE",
                    help="fail when the stack answered fewer than this share of the frame sets (default 0.9)")
    rp.add_argument("--report", action="store_true",
                    help="also record the replay (cameras, the stack's view and values) into OUT/bag and write "
                    "OUT/index.html: what the stack saw, with a time scrubber")
    rp.set_defaults(func=_cmd_replay)

    from hil.autopilot import serve

    sv = sub.add_parser("serve", help="simulation + autopilot alone, paced to the wall clock, for MAVLink tools")
    serve.add_arguments(sv)
    sv.set_defaults(func=serve.run)

    for mod_name in ("hil.campaign.cli", "hil.acceptance.cli"):
        try:
            mod = __import__(mod_name, fromlist=["register"])
        except ImportError:
            continue
        mod.register(sub)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except ScenarioError as exc:
        print(f"hil: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except HilError as exc:
        print(f"hil: {exc}", file=sys.stderr)
        return EXIT_HARNESS
    except FlightsInterrupted as exc:  # e.g. "hil: campaign interrupted by SIGTERM; 3 of 8 flights finished"
        print(f"hil: {args.command} {exc}", file=sys.stderr)
        return 128 + exc.signum
    except KeyboardInterrupt:
        print("hil: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
