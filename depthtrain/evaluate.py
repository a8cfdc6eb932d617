"""Our Table II: the depth network on seen and unseen simulated test sets, mono and refined.

Rows: the LWA model (shipped weights), the same encoder with the 3x3-conv decoder (Fig. 2b,
trained with the same data, steps and seed), and the trivial baseline (each image's own
median ground-truth depth as a constant image - an oracle for the scale, so it is a
demanding floor for AbsRel).
Columns: seen / unseen-texture / unseen-objects (+FOV) test sets; delta1..3, AbsRel, RMSE on
valid pixels (ground truth > 0 and <= MAX_DEPTH_M); "mono" and "with refinement" (the stack's
refinement, depthtrain.refinement). Inference times of both rig images in one batch, and the
decoder cost table (depthtrain.cost). Written as markdown to docs/depth.md.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import torch
import yaml

from avoidance.calibration import RigCalibration, load_calibration
from avoidance.config import DEFAULT_CONFIG_PATH, StackConfig, load_config
from avoidance.configfile import validate_model
from avoidance.depthnet.checkpoint import default_weights_path, save_checkpoint
from avoidance.depthnet.estimator import CnnDepthEstimator
from avoidance.depthnet.metrics import DepthMetrics, depth_metrics, mean_metrics
from avoidance.depthnet.model import DepthNet, preset_config
from avoidance.errors import ConfigError
from depthtrain.cost import decoder_flops, layer_costs
from depthtrain.data import DepthSet
from depthtrain.errors import DatasetError
from depthtrain.generate import GenConfig, generate_all
from depthtrain.refinement import StackRefiner
from depthtrain.scenes import FAR_M, STYLES, procedural_rig
from vehicle.rig import StereoRig

MAX_DEPTH_M = FAR_M
TEST_SPLITS = ("test_seen", "test_unseen_texture", "test_unseen_objects")
HARNESS_SPLIT = "test_harness"
HARNESS_UNSEEN_SPLIT = "test_harness_unseen"
SPLIT_TITLES = {
    "test_seen": "Seen (forest, urban)",
    "test_unseen_texture": "Unseen textures + light",
    "test_unseen_objects": "Unseen objects + 110° FOV",
    HARNESS_SPLIT: "Harness worlds (vehicle/)",
    HARNESS_UNSEEN_SPLIT: "Harness, unseen presets",
}


def harness_set(run_dir: Path, width: int, height: int, log: Callable[[str], None],
                unseen: bool = False) -> Path:
    """Cached test set rendered by vehicle/ (see depthtrain.harness_data): the four harness test
    presets on the test seeds, or (``unseen``) the presets no weights were trained on."""
    from depthtrain.harness_data import (
        HARNESS_TEST_SEEDS,
        HARNESS_UNSEEN_SEEDS,
        HARNESS_UNSEEN_WORLDS,
        HARNESS_WORLDS,
        cached_harness_set,
    )

    split = HARNESS_UNSEEN_SPLIT if unseen else HARNESS_SPLIT
    worlds, seeds = ((HARNESS_UNSEEN_WORLDS, HARNESS_UNSEEN_SEEDS) if unseen
                     else (HARNESS_WORLDS, HARNESS_TEST_SEEDS))
    return cached_harness_set(run_dir / "data" / f"{split}_{width}x{height}.npz", worlds,
                              list(seeds), 8, f"{width}x{height}", log=log)


def refiner_rig(split: str, width: int, height: int, tmp: Path) -> RigCalibration:
    """The calibration of the rig ``split`` was rendered with, as the stack reads it: vehicle/
    writes the rig's calibration file (into ``tmp``), the stack's loader reads it."""
    if split in (HARNESS_SPLIT, HARNESS_UNSEEN_SPLIT):
        from depthtrain.harness_data import harness_calibration_yaml

        return load_calibration(harness_calibration_yaml(f"{width}x{height}", tmp / f"rig_{width}.yaml"))
    path = tmp / f"rig_{split}_{width}x{height}.yaml"
    return load_calibration(rig_for_split(split, width, height).calibration.to_yaml(path))


def rig_for_split(split: str, width: int, height: int) -> StereoRig:
    """The rig of a procedural test split (depthtrain.scenes.procedural_rig of its style's preset)."""
    style = {"test_unseen_objects": "unseen_objects"}.get(split, "forest")
    return procedural_rig(STYLES[style].rig, width, height)


def _median_baseline(gts: list[np.ndarray]) -> list[np.ndarray]:
    """Each image's own median valid ground-truth depth as a constant image (1 m if none)."""
    preds = []
    for g in gts:
        v = g[(g > 0) & (g <= MAX_DEPTH_M)]
        preds.append(np.full(g.shape, float(np.median(v)) if v.size else 1.0, np.float32))
    return preds


def _add_metrics(acc: list[DepthMetrics], preds: Sequence[np.ndarray], gts: list[np.ndarray]) -> None:
    """Metrics of each prediction whose ground truth has a valid pixel."""
    for pr, g in zip(preds, gts, strict=True):
        if np.any((g > 0) & (g <= MAX_DEPTH_M)):
            acc.append(depth_metrics(pr, g, max_depth_m=MAX_DEPTH_M))


def _pair_indices(data: DepthSet, p: int) -> np.ndarray:
    """The two images of pair ``p``, left (camera 0) first."""
    idx = np.nonzero(data.pair == p)[0]
    if len(idx) != 2:
        raise DatasetError(f"pair {p} of {data.style} has {len(idx)} images, expected 2")
    return idx[np.argsort(data.camera[idx])]


def flying_config(path: Path | None = None, overrides: Sequence[str] = ()) -> StackConfig:
    """The stack config Table II is measured with: the file the stack flies with
    (fixtures/avoidance/default.yaml unless ``path``), read by the stack's own loader, then
    ``overrides`` (``SECTION.KEY=VALUE``, VALUE in YAML; validated like the file) - to measure a
    proposed change of that file before it is made."""
    cfg = load_config(path)
    if not overrides:
        return cfg
    data = cfg.model_dump(mode="json")
    for item in overrides:
        key, sep, value = item.partition("=")
        parts = key.strip().split(".")
        if not sep or len(parts) != 2 or parts[0] not in data or not isinstance(data[parts[0]], dict):
            raise ConfigError(f"override {item!r}: expected SECTION.KEY=VALUE")
        data[parts[0]][parts[1]] = yaml.safe_load(value)
    return validate_model(StackConfig, data, "overrides " + " ".join(overrides), ConfigError)


def evaluate_set(
    data: DepthSet, estimator: CnnDepthEstimator | None, rig: RigCalibration,
    refine: bool, cfg: StackConfig,
) -> dict[str, object]:
    """Per-image mean metrics over a set of pairs; estimator None -> median baseline. ``cfg``:
    the stack config of the refinement (normally :func:`flying_config`)."""
    mono_m: list[DepthMetrics] = []
    ref_m: list[DepthMetrics] = []
    ideal_m: list[DepthMetrics] = []
    oracle_m: list[DepthMetrics] = []
    refiner = StackRefiner(rig, cfg) if refine and estimator is not None else None
    for p in sorted(set(data.pair.tolist())):
        idx = _pair_indices(data, p)
        gts = [data.depth[i] for i in idx]
        if estimator is None:
            preds = _median_baseline(gts)
        else:
            preds = estimator.estimate_batch([data.rgb[i] for i in idx])
        _add_metrics(mono_m, preds, gts)
        if refiner is not None:
            _add_metrics(ref_m, refiner.refine_pair((data.rgb[idx[0]], data.rgb[idx[1]]), (preds[0], preds[1])), gts)
            _add_metrics(ideal_m, refiner.refine_pair_ideal((gts[0], gts[1]), (preds[0], preds[1]), seed=int(p)), gts)
            _add_metrics(oracle_m, oracle_scale_pair(gts, preds), gts)
    out: dict[str, object] = {"mono": mean_metrics(mono_m).as_dict(), "images": len(mono_m)}
    if refiner is not None:
        out["refined"] = mean_metrics(ref_m).as_dict()
        out["ideal_points"] = mean_metrics(ideal_m).as_dict()
        out["oracle_scale"] = mean_metrics(oracle_m).as_dict()
        out["refine_updated_pairs"] = refiner.n_updated
        out["refine_skipped_pairs"] = refiner.n_skipped
    return out


def oracle_scale_pair(gts: Sequence[np.ndarray], preds: Sequence[np.ndarray]) -> list[np.ndarray]:
    """Both images of a pair times ONE scale, the median ratio of ground truth to prediction over
    all their valid pixels (not only the overlap): the best a refinement with one scale per frame
    (``refine.model: scale``) could do with this mono depth; it measures the mono depth's shape."""
    ratios = [np.log(g[v]) - np.log(np.maximum(pr[v], 1e-3))
              for g, pr in zip(gts, preds, strict=True) if (v := (g > 0) & (g <= MAX_DEPTH_M)).any()]
    k = float(np.exp(np.median(np.concatenate(ratios)))) if ratios else 1.0
    return [(k * pr).astype(np.float32) for pr in preds]


def time_pair_ms(est: CnnDepthEstimator, width: int, height: int, reps: int = 30) -> float:
    rng = np.random.default_rng(0)
    imgs = [rng.integers(0, 256, (height, width, 3), dtype=np.uint8) for _ in range(2)]
    for _ in range(5):
        est.estimate_batch(imgs)
    ts = []
    for _ in range(reps):
        t0 = time.perf_counter()
        est.estimate_batch(imgs)
        ts.append(time.perf_counter() - t0)
    ts.sort()
    return 1000.0 * ts[len(ts) // 2]


def run_evaluation(
    run_dir: Path, weights: Path | None, doc: Path | None, log: Callable[[str], None] = print,
    threads: int = 2, harness: bool = True, conv_weights: Path | None = None,
    config: Path | None = None, overrides: Sequence[str] = (), proposal: Sequence[str] = (),
) -> dict[str, object]:
    """Everything in docs/depth.md; ``harness`` False leaves out the vehicle/-rendered set;
    ``config``: the stack config file (default: the one the stack flies with), ``overrides``
    applied to it; ``proposal``: overrides of a proposed config, whose refinement gets rows of
    its own beside the flying config's (the network's rows are the same)."""
    torch.set_num_threads(threads)
    cfg_path = config or DEFAULT_CONFIG_PATH
    stack_cfg = flying_config(cfg_path, overrides)
    proposed_cfg = flying_config(cfg_path, [*overrides, *proposal]) if proposal else None
    weights = weights or default_weights_path()
    conv_w = conv_weights or run_dir / "depthnet_small_conv.pt"
    models: dict[str, CnnDepthEstimator | None] = {"ours": CnnDepthEstimator(weights)}
    timing_only: dict[str, CnnDepthEstimator] = {}
    if conv_w.is_file():
        models["conv3x3"] = CnnDepthEstimator(conv_w)
    else:
        log(f"no 3x3-conv-decoder checkpoint at {conv_w}: its accuracy rows are left out, its time "
            "is measured on untrained weights")
        untrained = run_dir / "conv3x3_untrained_timing.pt"
        torch.manual_seed(0)
        save_checkpoint(untrained, DepthNet(preset_config("small", "conv")),
                        {"train_width": 160, "train_height": 120, "steps": 0})
        timing_only["conv3x3"] = CnnDepthEstimator(untrained)
    models["median"] = None
    conv_est = models.get("conv3x3")
    report: dict[str, object] = {"weights": str(weights), "conv_weights": str(conv_w),
                                 "max_depth_m": MAX_DEPTH_M,
                                 "meta": models["ours"].meta if models["ours"] else {},
                                 "conv_meta": conv_est.meta if conv_est is not None else {},
                                 "config": _repo_relative(cfg_path),
                                 "config_sha256": hashlib.sha256(cfg_path.read_bytes()).hexdigest()[:12],
                                 "overrides": list(overrides), "proposal": list(proposal),
                                 "refine_config": stack_cfg.refine.model_dump(mode="json"),
                                 "stereo_config": stack_cfg.stereo.model_dump(mode="json"),
                                 "superpixels_config": stack_cfg.superpixels.model_dump(mode="json")}
    tables: dict[str, object] = {}
    for w, h in ((160, 120), (320, 240)):
        gen = GenConfig(width=w, height=h)
        paths = generate_all(gen, run_dir / "data", log=log, only=TEST_SPLITS)
        if harness:
            paths[HARNESS_SPLIT] = harness_set(run_dir, w, h, log)
            paths[HARNESS_UNSEEN_SPLIT] = harness_set(run_dir, w, h, log, unseen=True)
        res: dict[str, object] = {}
        for split in paths:
            data = DepthSet.load(paths[split])
            rig = refiner_rig(split, w, h, run_dir / "data")
            res[split] = {}
            for name, est in models.items():
                t0 = time.perf_counter()
                r = evaluate_set(data, est, rig, refine=True, cfg=stack_cfg)
                res[split][name] = r  # type: ignore[index]
                log(f"{w}x{h} {split} {name}: {json.dumps(r)} ({time.perf_counter() - t0:.0f}s)")
            if proposed_cfg is not None:
                r = evaluate_set(data, models["ours"], rig, refine=True, cfg=proposed_cfg)
                res[split]["ours_proposed"] = r  # type: ignore[index]
                log(f"{w}x{h} {split} ours_proposed: {json.dumps(r)}")
        tables[f"{w}x{h}"] = res
    report["tables"] = tables
    timing: dict[str, float] = {}
    for name, est in {**models, **timing_only}.items():
        if est is None:
            continue
        timing[f"{name}_160x120_ms"] = time_pair_ms(est, 160, 120)
        timing[f"{name}_320x240_resized_ms"] = time_pair_ms(est, 320, 240)
        native = CnnDepthEstimator(est.weights_path, native=True)
        timing[f"{name}_320x240_native_ms"] = time_pair_ms(native, 320, 240)
    report["timing_ms"] = timing
    report["load_average_1min"] = round(os.getloadavg()[0], 2)
    report["cpu_count"] = os.cpu_count() or 0
    report["conv_timing_untrained"] = bool(timing_only)
    log(f"timing: {timing}")
    lcs = layer_costs([(48, 30, 40), (64, 30, 40), (64, 60, 80)])
    report["layer_costs"] = [lc.__dict__ for lc in lcs]
    dec = {d: decoder_flops(DepthNet(preset_config("small", d)), 120, 160) for d in ("lwa", "conv")}
    report["model_flops_160x120"] = dec
    report["host"] = f"{platform.processor() or platform.machine()}, torch {torch.__version__}, " \
                     f"{threads} threads"
    if doc is not None:
        doc.write_text(render_markdown(report))
        log(f"wrote {doc}")
    return report


def _refine_words(rc: object) -> str:
    """What the refinement of a refine config does, in a few words."""
    if not isinstance(rc, dict):
        return "SGBM on the overlap strip"
    pts = ("every stereo pixel" if rc.get("points") == "pixels"
           else "SLICO superpixels, reliable points")
    fit = ("one scale s = exp median log(stereo/mono), t held" if rc.get("model") == "scale"
           else "weighted OLS s, t with the R^2 test")
    return (f"SGBM on the overlap strip, {pts}, points beyond {rc.get('max_depth_m')} m cut on the mono "
            f"side, {round(100 * float(rc.get('outlier_rel', 0.5)))} % gate, {fit}")


def _joined(items: object) -> str:
    return " ".join(str(i) for i in items) if isinstance(items, list) else ""


def _repo_relative(p: Path) -> str:
    try:
        return str(p.resolve().relative_to(DEFAULT_CONFIG_PATH.parents[2]))
    except ValueError:
        return str(p)


def _row(name: str, cells: list[dict[str, float]]) -> str:
    parts = [name]
    for m in cells:
        parts += [f"{m['delta1']:.3f}", f"{m['abs_rel']:.3f}", f"{m['rmse_m']:.2f}"]
    return "| " + " | ".join(parts) + " |"


def _same_data_note(rep: dict[str, object]) -> str:
    ours, conv = rep.get("meta", {}), rep.get("conv_meta", {})
    assert isinstance(ours, dict) and isinstance(conv, dict)
    if not conv or ours.get("train_style") == conv.get("train_style"):
        return ""
    return (f" - NOT the same training data as ours ({conv.get('train_style')} vs "
            f"{ours.get('train_style')}): compare the two decoders on the procedural columns only")


def render_markdown(rep: dict[str, object]) -> str:
    tables = rep["tables"]
    assert isinstance(tables, dict)
    names = {"ours": "Ours (LWA decoder)", "conv3x3": "3x3-conv decoder (Fig. 2b)",
             "median": "Median-depth baseline",
             "ours_proposed": f"Ours, refined with `{_joined(rep.get('proposal'))}` instead"}
    lines = [
        "# Monocular depth network: our Table II",
        "",
        "Generated by `ci/eval_depth` (depthtrain/evaluate.py); do not edit by hand.",
        "",
        f"Weights: `{Path(str(rep['weights'])).name}`, trained: {json.dumps(rep['meta'])}.",
        f"Host: {rep['host']}. Valid pixels: ground truth > 0 and <= {rep['max_depth_m']:.0f} m. "
        "Metrics are per-image means (eq. 7). Test sets are simulated (depthtrain/scenes.py): "
        "seen = the training styles on held-out worlds; unseen = new textures/palettes and light, "
        "or new obstacle families (spheres, thin walls, capsules) seen through the 110° flight "
        "rig; harness worlds = the vehicle/ package's world presets (forest_25, boxes, walls, "
        "obstacles3d; world seeds 50000-50007) rendered by its own StereoRig (sim preset) - the "
        "distribution the stack flies in; weights fine-tuned on harness data (`train_style` "
        "harness+procedural) saw these presets on other world seeds (60000+), never these "
        "worlds; harness unseen presets = walls_low_texture and moving (seeds 80000-80007), "
        "never trained on by any weights here. The median baseline is each image's own "
        "ground-truth median (an oracle scale).",
        "",
        "Model (avoidance/depthnet/model.py): ConvNeXt V2 encoder (4x4/4 stem, GRN blocks, "
        "dims 24-48-96-192, depths 2-2-4-2), PPM head on the stride-32 features, three "
        "up-sampling steps with 1x1 skip projections and a decoder layer each (LWA: dw7x7, "
        "dw3x3, pw1x1, sigmoid gate; or the 3x3-conv layer), scaling block (sigmoid-normalised "
        "depth x per-image scale regressed from pooled features). The 3x3-conv row's weights and "
        f"data: {json.dumps(rep.get('conv_meta', {}))}" + _same_data_note(rep) + ".",
        "",
        f"Stack config: `{rep.get('config')}` (sha256 {rep.get('config_sha256')}), read by the stack's "
        "own loader (avoidance.config.load_config) - the file the stack flies with"
        + (f", with the overrides `{' '.join(map(str, ov))}` (NOT what flies today)"
           if (ov := rep.get("overrides")) and isinstance(ov, list) else "")
        + "; its refine "
        f"section: {json.dumps(rep.get('refine_config'))}; stereo: {json.dumps(rep.get('stereo_config'))}.",
        "",
        "\"With refinement\" = the stack's refinement (avoidance.pipeline with the config above: "
        + _refine_words(rep.get("refine_config")) + ") with a fresh state per "
        "pair. At 320x240 the network runs at its training resolution (160x120) and its depth is "
        "up-sampled; stereo runs at 320x240. \"Ideal overlap points\" replaces the stereo by "
        "200 ground-truth points (3 % noise) drawn from the stereo overlap of the pair and fits "
        "d = s·d̂ + t by OLS: the best any refinement from the overlap could do with this mono "
        "depth (it separates stereo errors from errors of the mono depth's shape). \"One scale "
        "per pair\" multiplies both images by the median ratio of ground truth to mono depth over "
        "all their valid pixels: the bound of a one-scale refinement (`refine.model: scale`); "
        "what it leaves is the mono depth's shape, which no global s, t can fix. Rows \"refined "
        "with ... instead\" (ci/eval_depth --propose) refine with the named keys changed: another "
        "configuration, measured beside the one that flies (a proposal, or the one flown before).",
        "",
    ]
    for res_name, res in tables.items():
        splits = list(res)
        head = "| Model | " + " | ".join(
            f"{SPLIT_TITLES[s]} δ1 | AbsRel | RMSE (m)" for s in splits) + " |"
        sep = "|" + "---|" * (1 + 3 * len(splits))
        titles = {"mono": "mono only", "refined": "with the stack's refinement",
                  "ideal_points": "LS scale/offset fit to ideal overlap points (refinement upper bound)",
                  "oracle_scale": "one scale per pair from the whole images' ground truth (bound of a one-scale refinement)"}
        for kind in ("mono", "refined", "ideal_points", "oracle_scale"):
            lines += [f"## {res_name}, {titles[kind]}", "", head, sep]
            for name in res[splits[0]]:
                if (kind != "mono" and name == "median") or (kind != "refined" and name == "ours_proposed"):
                    continue
                cells = [res[s][name][kind] for s in splits]
                lines.append(_row(names.get(name, name), cells))
            if kind == "refined":
                for name in [n for n in ("ours", "ours_proposed") if n in res[splits[0]]]:
                    upd = [f"{res[s][name].get('refine_updated_pairs', 0)}/"
                           f"{res[s][name].get('refine_updated_pairs', 0) + res[s][name].get('refine_skipped_pairs', 0)}"
                           for s in splits]
                    lines += ["", f"Pairs where the refinement updated s, t ({names.get(name, name)}): " + ", ".join(
                        f"{SPLIT_TITLES[s]} {u}" for s, u in zip(splits, upd, strict=True)) + "."]
            lines.append("")
    timing = rep["timing_ms"]
    assert isinstance(timing, dict)
    lines += ["## Inference time (both rig images in one batch, median of 30)", "",
              "| Model | 160x120 | 320x240 (resized to 160x120) | 320x240 native |", "|---|---|---|---|"]
    for name in ("ours", "conv3x3"):
        if f"{name}_160x120_ms" in timing:
            label = names[name] + (" (untrained weights: time only)"
                                   if name == "conv3x3" and rep.get("conv_timing_untrained") else "")
            lines.append(f"| {label} | {timing[f'{name}_160x120_ms']:.1f} ms | "
                         f"{timing[f'{name}_320x240_resized_ms']:.1f} ms | "
                         f"{timing[f'{name}_320x240_native_ms']:.1f} ms |")
    load, cores = rep.get("load_average_1min"), rep.get("cpu_count")
    busy = isinstance(load, float) and isinstance(cores, int) and cores > 0 and load > 0.5 * cores
    lines += ["", f"Load average when timed: {load} on {cores} cores"
              + (" - other jobs were running: these times are inflated, not a benchmark." if busy else "."),
              "", "Targets: <= 25 ms at 160x120 and <= 60 ms at 320x240 on 2 CPU cores.", ""]
    lines += ["## Decoder cost: the paper's f_t against measured FLOPs and time", "",
              "One decoder layer, FLOPs per image (FlopCounterMode counts conv/matmul "
              "multiply-adds as 2 FLOPs; element-wise BN/ReLU/gate are not counted), time for a "
              "batch of 2 (median of 30, 2 threads).", "",
              "| C x H x W | f_t^conv (paper) | f_t^our (paper) | paper ratio | FLOPs conv | "
              "FLOPs LWA | measured ratio | ms conv | ms LWA |", "|---|---|---|---|---|---|---|---|---|"]
    lcs = rep["layer_costs"]
    assert isinstance(lcs, list)
    for lc in lcs:
        lines.append(
            f"| {lc['channels']}x{lc['height']}x{lc['width']} | {lc['paper_conv'] / 1e6:.1f} M | "
            f"{lc['paper_our'] / 1e6:.1f} M | {lc['paper_conv'] / lc['paper_our']:.2f} | "
            f"{lc['flops_conv'] / 1e6:.1f} M | {lc['flops_lwa'] / 1e6:.1f} M | "
            f"{lc['flops_conv'] / lc['flops_lwa']:.2f} | {lc['ms_conv']:.2f} | {lc['ms_lwa']:.2f} |")
    mf = rep["model_flops_160x120"]
    assert isinstance(mf, dict)
    lines += ["", "Whole small model at 160x120, per image: "
              f"LWA {mf['lwa'][0] / 1e6:.0f} MFLOPs (decoder layers {mf['lwa'][1] / 1e6:.1f} M), "
              f"3x3-conv {mf['conv'][0] / 1e6:.0f} MFLOPs (decoder layers {mf['conv'][1] / 1e6:.1f} M).",
              ""]
    return "\n".join(lines)
