"""Benchmark of the stack's stages on synthetic rendered pairs (``ci/bench_stack``).

Median wall time per stereo pair over ``--repeats`` runs, per stage as in the paper's
Table I, at 160x120, 320x240 and 640x480, plus the superpixel backend comparison
(OpenCV SLICO vs scikit-image slic).
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import cv2

from avoidance.calibration import RigCalibration
from avoidance.config import StackConfig, load_config
from avoidance.mono import OracleDepthEstimator
from avoidance.pipeline import AvoidancePipeline
from avoidance.superpixels import Superpixels
from avoidance.synthetic import Panel, Scene, render

SIZES = ((160, 120), (320, 240), (640, 480))
SCENE = Scene(
    panels=[Panel(2.0, -0.6, 0.0, -1, 1), Panel(3.5, 0.0, 0.7, -1, 1), Panel(5.0, -1.5, -0.6, -1, 1)],
    far_wall_m=12.0,
    ground_z_m=-1.4,
)


def bench_size(cfg: StackConfig, w: int, h: int, repeats: int) -> dict[str, float]:
    calib = RigCalibration.symmetric(w, h)
    rgb, dep = render(SCENE, calib)
    pipe = AvoidancePipeline(calib, cfg, OracleDepthEstimator(cfg.mono.oracle, seed=0))
    rows: dict[str, list[float]] = {k: [] for k in ("mono", "stereo", "superpixels", "scaling", "command", "no_cnn")}
    for k in range(repeats + 2):
        r = pipe.step(rgb, dep, k * 100_000_000, (0.0, 0.0, -2.5), 0.0, (30.0, 0.0))
        t = r.perception.times
        if k < 2:
            continue  # warm-up
        for name, v in (
            ("mono", t.mono_ms), ("stereo", t.stereo_ms), ("superpixels", t.superpixels_ms),
            ("scaling", t.scaling_ms), ("command", t.command_ms),
            ("no_cnn", t.total_ms - t.mono_ms),
        ):
            rows[name].append(v)
    return {k: statistics.median(v) for k, v in rows.items()}


def bench_superpixels(cfg: StackConfig, repeats: int) -> dict[str, float]:
    calib = RigCalibration.symmetric(320, 240)
    rgb, _ = render(SCENE, calib)
    out = {}
    for backend in ("opencv_slico", "skimage"):
        sp = Superpixels(cfg.superpixels.model_copy(update={"backend": backend}), 320)
        ts = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            sp.segment(rgb[0])
            ts.append((time.perf_counter() - t0) * 1000.0)
        out[backend] = statistics.median(ts)
    return out


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    ap.add_argument("--repeats", type=int, default=30)
    ap.add_argument("--config", type=Path, default=None)
    ap.add_argument("--out", type=Path, default=None, help="also write the markdown table here")
    args = ap.parse_args(argv)
    cfg = load_config(args.config)
    lines = [
        f"OpenCV threads: {cv2.getNumThreads()}; median of {args.repeats} pairs (ms per stereo pair, both images)",
        "",
        "| size | mono (oracle) | stereo | superpixels | scaling | command | all but CNN |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for w, h in SIZES:
        r = bench_size(cfg, w, h, args.repeats)
        lines.append(
            f"| {w}x{h} | {r['mono']:.1f} | {r['stereo']:.1f} | {r['superpixels']:.1f} | "
            f"{r['scaling']:.1f} | {r['command']:.1f} | {r['no_cnn']:.1f} |"
        )
    sp = bench_superpixels(cfg, args.repeats)
    lines += [
        "",
        "Superpixels, one 320x240 image at the configured work scale "
        f"(1/{cfg.superpixels.downscale}), {cfg.superpixels.iterations} iterations:",
        "",
        "| backend | ms |",
        "| --- | --- |",
        *(f"| {k} | {v:.1f} |" for k, v in sp.items()),
    ]
    text = "\n".join(lines)
    print(text)
    if args.out:
        args.out.write_text(text + "\n")


if __name__ == "__main__":
    main()
