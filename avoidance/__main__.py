"""``python -m avoidance`` / ``avoidance-stack``: the onboard avoidance stack.

Exit codes: see ``avoidance.errors.ExitCode`` and docs/stack.md.
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Sequence
from pathlib import Path

from avoidance import __version__
from avoidance.config import OracleConfig, StackConfig
from avoidance.errors import AvoidanceError, ConfigError, ExitCode


def _goal(text: str) -> tuple[float, float]:
    try:
        n, e = (float(x) for x in text.split(","))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"--goal expects N,E in metres, got '{text}'") from exc
    return n, e


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="avoidance-stack", description=__doc__.splitlines()[0] if __doc__ else None)
    p.add_argument("--config", type=Path, default=None, help="stack config YAML (default fixtures/avoidance/default.yaml)")
    p.add_argument("--mavlink", default="udpin:127.0.0.1:14540", help="pymavlink connection URL")
    p.add_argument("--camera", default="tcp://127.0.0.1:5760", help="tcp://HOST:PORT | opencv:A,B | bag:PATH | folder:PATH")
    p.add_argument("--calibration", type=Path, default=None, help="rig calibration YAML (overrides the config)")
    p.add_argument("--goal", type=_goal, required=True, help="goal N,E in local NED metres")
    p.add_argument("--mono", choices=("oracle", "cnn"), default=None, help="mono-depth source (overrides the config)")
    p.add_argument("--seed", type=int, default=0, help="seed of every random thing in the stack")
    p.add_argument("--log-level", default="INFO", choices=("DEBUG", "INFO", "WARNING", "ERROR"))
    p.add_argument("--altitude", type=_altitude, default=None, metavar="M",
                   help="flight (and take-off) altitude above home in metres (overrides avoid.altitude_m)")
    p.add_argument("--baseline", choices=("straight",), default=None,
                   help="baseline instead of avoidance: 'straight' flies the same mission straight at "
                   "V_max toward the goal and ignores depth (the 'no avoidance' baseline)")
    p.add_argument("--oracle-perfect", action="store_true",
                   help="oracle depth without distortion or noise and no refinement (the controller's upper bound)")
    p.add_argument("--weights", type=Path, default=None, metavar="PATH",
                   help="CNN weights file (overrides the config; default: the shipped weights)")
    p.add_argument("--cnn-backend", choices=("torch", "onnx"), default=None,
                   help="what runs the CNN: torch or ONNX Runtime (overrides mono.backend)")
    p.add_argument("--version", action="version", version=__version__, help="print the stack version and exit")
    return p


def _altitude(text: str) -> float:
    try:
        v = float(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"--altitude expects metres, got '{text}'") from exc
    if not (v > 0.0 and v < 1e4):
        raise argparse.ArgumentTypeError(f"--altitude must be a positive number of metres, got {text}")
    return v


def apply_overrides(cfg: StackConfig, args: argparse.Namespace) -> StackConfig:
    """The command line's overrides of the config (--mono, --cnn-backend, --weights, --altitude,
    --oracle-perfect)."""
    if args.mono is not None:
        cfg = cfg.model_copy(update={"mono": cfg.mono.model_copy(update={"estimator": args.mono})})
    if getattr(args, "cnn_backend", None) is not None:
        cfg = cfg.model_copy(update={"mono": cfg.mono.model_copy(update={"backend": args.cnn_backend})})
    if getattr(args, "weights", None) is not None:
        if not Path(args.weights).is_file():
            raise ConfigError(f"--weights {args.weights}: no such file")
        cfg = cfg.model_copy(update={"mono": cfg.mono.model_copy(update={"weights": Path(args.weights)})})
    if args.altitude is not None:
        cfg = cfg.model_copy(update={"avoid": cfg.avoid.model_copy(update={"altitude_m": float(args.altitude)})})
    if args.oracle_perfect:
        if cfg.mono.estimator != "oracle":
            raise ConfigError(f"--oracle-perfect needs the oracle mono source, not '{cfg.mono.estimator}'")
        perfect = OracleConfig(scale=1.0, offset_m=0.0, noise_rel=0.0, outlier_fraction=0.0)
        cfg = cfg.model_copy(
            update={
                "mono": cfg.mono.model_copy(update={"oracle": perfect}),
                "refine": cfg.refine.model_copy(update={"enabled": False, "initial_scale": 1.0, "initial_offset_m": 0.0}),
            }
        )
    return cfg


def run(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=args.log_level, stream=sys.stderr, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    log = logging.getLogger("avoidance")
    source = client = None
    try:
        from avoidance.app import StackApp
        from avoidance.calibration import load_calibration
        from avoidance.camera.base import open_source
        from avoidance.config import load_config
        from avoidance.mavlink_client import OffboardClient
        from avoidance.mono import make_estimator
        from avoidance.undistort import Undistorter

        cfg = apply_overrides(load_config(args.config), args)
        calib_path = args.calibration or cfg.calibration
        if calib_path is None:
            raise ConfigError("no rig calibration: pass --calibration PATH or set 'calibration' in the config")
        calib = load_calibration(calib_path)
        undistort = Undistorter(calib)  # a distorted rig: images undistorted before everything else
        mono = make_estimator(cfg.mono, seed=args.seed)
        client = OffboardClient(args.mavlink, cfg.mavlink)
        source = open_source(args.camera)
        app = StackApp(cfg, undistort.pinhole, undistort.wrap(source), client, mono, args.goal, baseline=args.baseline)
        log.info(
            "avoidance-stack %s: altitude %.2f m, mono %s%s%s%s", __version__, cfg.avoid.altitude_m, cfg.mono.estimator,
            f" ({cfg.mono.backend})" if cfg.mono.estimator == "cnn" else "",
            " (perfect)" if args.oracle_perfect else "", f", baseline {args.baseline}" if args.baseline else "",
        )
        result = app.run()
        log.info("mission complete: %d frame sets, %d answered", result.frames, result.answered)
        return int(ExitCode.OK)
    except AvoidanceError as exc:
        log.error("%s: %s (exit %d)", type(exc).__name__, exc, int(exc.exit_code))
        return int(exc.exit_code)
    except KeyboardInterrupt:
        log.error("interrupted")
        return int(ExitCode.INTERNAL)
    finally:
        if source is not None:
            source.close()
        if client is not None:
            client.close()


def main() -> None:
    sys.exit(run())


if __name__ == "__main__":
    main()
