"""Training loop of the depth network: AdamW, one-cycle LR, the SI loss (eq. 1), time budget.

Writes ``<out_dir>/<name>.pt`` (checkpoint of the last step, see avoidance.depthnet.checkpoint),
``<out_dir>/<name>_best.pt`` (the checkpoint with the best validation delta1 so far: the
network's own metric depth against ground truth, the number Table II reports),
``<out_dir>/<name>_state.pt`` (everything needed to continue: weights, AdamW moments, step,
wall time used, histories, best delta1; written every ``checkpoint_every`` steps and at the
end), ``<out_dir>/<name>_loss.png`` (loss curve) and ``<out_dir>/<name>_log.json`` (config,
loss / validation history, wall time). Uses a GPU when one is present (``device="auto"``).

Resuming (``resume=True``) continues the very same run from ``<name>_state.pt``: the LR
schedule's progress, the batch order (one seeded permutation per epoch, batches of it skipped
up to where the state was written) and the augmentation (seeded per epoch and item) are what
an uninterrupted run would have used, so a run killed and resumed repeats the steps since the
last state and otherwise ends where one that was not killed does (up to float noise: torch's CPU
kernels are not bit-reproducible from run to run). The time budget counts the wall time
of all sessions together.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import torch
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field

from avoidance.depthnet.checkpoint import load_checkpoint, save_checkpoint
from avoidance.depthnet.loss import silog_loss
from avoidance.depthnet.metrics import depth_metrics, mean_metrics
from avoidance.depthnet.model import DepthNet, preset_config
from depthtrain.data import DepthSet, TorchDepthSet
from depthtrain.errors import TrainConfigError


class TrainConfig(BaseModel):
    """Hyper-parameters of one training run."""

    model_config = ConfigDict(extra="forbid")

    name: str = "depthnet_small"
    preset: Literal["small", "base"] = "small"
    decoder: Literal["lwa", "conv"] = "lwa"
    max_steps: int = Field(default=4000, gt=0)
    time_budget_s: float = Field(default=1500.0, gt=0, description="stop after this wall time")
    batch_size: int = Field(default=8, gt=0)
    lr: float = Field(default=2e-3, gt=0)
    weight_decay: float = Field(default=0.02, ge=0)
    seed: int = 0
    threads: int = Field(default=2, gt=0, description="torch CPU threads")
    device: str = "auto"
    log_every: int = Field(default=25, gt=0)
    init_from: str | None = Field(default=None, description="checkpoint to continue from")
    warmup: float = Field(default=0.05, ge=0, lt=1)
    val_every: int = Field(default=200, gt=0, description="validation (loss and delta1) every this many steps")
    checkpoint_every: int = Field(default=200, gt=0, description="resume state written every this many steps")
    resume: bool = Field(default=False, description="continue from <out_dir>/<name>_state.pt when it exists")
    session_steps: int | None = Field(default=None, gt=0, description="stop this session after this many steps")
    val_max_depth_m: float = Field(default=40.0, gt=0, description="validation delta1 on ground truth <= this")


def pick_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def train(
    cfg: TrainConfig,
    data: DepthSet,
    out_dir: str | Path | None = None,
    val: DepthSet | None = None,
    log: Callable[[str], None] = print,
) -> tuple[DepthNet, dict[str, object]]:
    """Train on ``data`` (fresh, from ``init_from``, or resumed); returns the model of the last
    step (eval mode) and the run record.

    ``out_dir`` None: nothing is written (used by tests).
    """
    if len(data) < 1:
        raise TrainConfigError("training data set is empty")
    torch.manual_seed(cfg.seed)
    torch.set_num_threads(cfg.threads)
    device = pick_device(cfg.device)
    model, steps_before = _initial_model(cfg)
    model = model.to(device)
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    out = Path(out_dir) if out_dir is not None else None
    st = _RunState()
    state_path = out / f"{cfg.name}_state.pt" if out is not None else None
    if cfg.resume and state_path is not None and state_path.is_file():
        st = _load_state(state_path, cfg, model, opt, device)
        steps_before = st.steps_before
        log(f"resumed {state_path.name} at step {st.step} ({st.wall_s:.0f}s used, best val delta1 "
            f"{st.best_delta1:.4f})")
    else:
        st.steps_before = steps_before
    ds = TorchDepthSet(data, augment=True, seed=cfg.seed)
    bs = min(cfg.batch_size, len(ds))
    per_epoch = len(ds) // bs
    h, w = data.rgb.shape[1:3]
    t0 = time.perf_counter() - st.wall_s
    running: list[float] = []
    meta = {"train_width": int(w), "train_height": int(h), "train_pairs": len(data),
            "train_style": data.style, "seed": cfg.seed}

    def elapsed() -> float:
        return time.perf_counter() - t0

    stop_at = cfg.max_steps if cfg.session_steps is None else min(cfg.max_steps, st.step + cfg.session_steps)
    while st.step < stop_at and elapsed() <= cfg.time_budget_s:
        epoch, b = divmod(st.step, per_epoch)
        ds.epoch = epoch
        idx = epoch_order(len(ds), cfg.seed, epoch)[b * bs:(b + 1) * bs]
        model.train()
        items = [ds[int(i)] for i in idx]
        rgb = torch.stack([a for a, _ in items]).to(device)
        depth = torch.stack([d for _, d in items]).to(device)
        for g in opt.param_groups:
            g["lr"] = lr_at(max(st.step / cfg.max_steps, elapsed() / cfg.time_budget_s), cfg.lr, cfg.warmup)
        loss = silog_loss(model(rgb), depth)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 5.0)
        opt.step()
        st.step += 1
        running.append(float(loss.item()))
        if st.step % cfg.log_every == 0 or st.step == cfg.max_steps:
            st.losses.append((st.step, float(np.mean(running))))
            running = []
            msg = f"step {st.step}/{cfg.max_steps} loss {st.losses[-1][1]:.4f} t {elapsed():.0f}s"
            log(msg)
        if val is not None and st.step % cfg.val_every == 0:
            _validate(model, val, device, cfg, st, out, meta, log)
        if state_path is not None and st.step % cfg.checkpoint_every == 0:
            st.wall_s = elapsed()
            _save_state(state_path, model, opt, st)
    st.wall_s = elapsed()
    if val is not None and (not st.val_loss or st.val_loss[-1][0] != st.step):
        _validate(model, val, device, cfg, st, out, meta, log)
    model.eval()
    record: dict[str, object] = {
        "config": cfg.model_dump(), "steps": st.step, "steps_before": steps_before, "wall_s": st.wall_s,
        "device": str(device), "train_pairs": len(data), "train_width": int(w), "train_height": int(h),
        "loss": st.losses, "val_loss": st.val_loss, "val_delta1": st.val_delta1,
        "best_val_delta1": st.best_delta1, "best_step": st.best_step, "train_style": data.style,
    }
    if out is not None and state_path is not None:
        out.mkdir(parents=True, exist_ok=True)
        save_checkpoint(out / f"{cfg.name}.pt", model.cpu(),
                        {**meta, "steps": steps_before + st.step, "wall_s": round(st.wall_s, 1)})
        model.to(device)
        _save_state(state_path, model, opt, st)
        (out / f"{cfg.name}_log.json").write_text(json.dumps(record, indent=1))
        plot_losses(st.losses, st.val_loss, out / f"{cfg.name}_loss.png", cfg.name)
    return model, record


def _initial_model(cfg: TrainConfig) -> tuple[DepthNet, int]:
    """A fresh model, or the one of ``init_from`` with the steps it was trained for."""
    if cfg.init_from is None:
        return DepthNet(preset_config(cfg.preset, cfg.decoder)), 0
    model, init_meta = load_checkpoint(cfg.init_from)
    if model.cfg != preset_config(cfg.preset, cfg.decoder):
        raise TrainConfigError(f"{cfg.init_from}: its architecture is not {cfg.preset}/{cfg.decoder}")
    return model, int(init_meta.get("steps", 0))


@dataclass
class _RunState:
    """What a resumed run needs besides the weights and the optimiser."""

    step: int = 0
    steps_before: int = 0
    wall_s: float = 0.0
    losses: list[tuple[int, float]] = field(default_factory=list)
    val_loss: list[tuple[int, float]] = field(default_factory=list)
    val_delta1: list[tuple[int, float]] = field(default_factory=list)
    best_delta1: float = -1.0
    best_step: int = 0


def _save_state(path: Path, model: DepthNet, opt: torch.optim.Optimizer, st: _RunState) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {"model": {k: v.detach().cpu() for k, v in model.state_dict().items()},
               "arch": model.cfg.model_dump(mode="json"), "opt": opt.state_dict(), "run": asdict(st)}
    tmp = path.with_name(path.name + ".tmp")
    torch.save(payload, tmp)
    tmp.replace(path)


def _load_state(path: Path, cfg: TrainConfig, model: DepthNet, opt: torch.optim.Optimizer,
                device: torch.device) -> _RunState:
    payload = torch.load(path, map_location="cpu", weights_only=True)
    if payload.get("arch") != model.cfg.model_dump(mode="json"):
        raise TrainConfigError(f"{path}: its architecture is not {cfg.preset}/{cfg.decoder}")
    model.load_state_dict(payload["model"], strict=True)
    model.to(device)
    opt.load_state_dict(payload["opt"])
    run = dict(payload["run"])
    for key in ("losses", "val_loss", "val_delta1"):
        run[key] = [(int(a), float(b)) for a, b in run[key]]
    return _RunState(**run)


def _validate(model: DepthNet, val: DepthSet, device: torch.device, cfg: TrainConfig, st: _RunState,
              out: Path | None, meta: dict[str, object], log: Callable[[str], None]) -> None:
    """Validation loss and delta1; a new best delta1 is written to ``<name>_best.pt``."""
    vl, d1 = evaluate(model, val, device, max_depth_m=cfg.val_max_depth_m)
    st.val_loss.append((st.step, vl))
    st.val_delta1.append((st.step, d1))
    best = d1 > st.best_delta1
    log(f"step {st.step} val loss {vl:.4f} delta1 {d1:.4f}" + (" (best)" if best else ""))
    if best:
        st.best_delta1, st.best_step = d1, st.step
        if out is not None:
            save_checkpoint(out / f"{cfg.name}_best.pt", model.cpu(),
                            {**meta, "steps": st.steps_before + st.step, "val_delta1": round(d1, 4)})
            model.to(device)
    model.train()


def epoch_order(n: int, seed: int, epoch: int) -> NDArray[np.int64]:
    """The item order of one epoch (seeded by seed and epoch: a resumed run draws the same)."""
    return np.random.default_rng([seed, epoch, 3]).permutation(n)


def lr_at(progress: float, lr_max: float, warmup: float = 0.05) -> float:
    """Linear warm-up then cosine decay to 2% of ``lr_max`` over progress in [0, 1].

    Progress is the larger of the step fraction and the wall-time fraction, so a run cut short
    by ``time_budget_s`` still anneals. That makes a time-limited run depend on machine speed; a
    run limited by ``max_steps`` alone (large ``time_budget_s``) is reproducible per seed.
    """
    p = min(max(progress, 0.0), 1.0)
    if p < warmup:
        return lr_max * (0.1 + 0.9 * p / warmup)
    q = (p - warmup) / (1.0 - warmup)
    return lr_max * (0.02 + 0.98 * 0.5 * (1.0 + math.cos(math.pi * q)))


def evaluate_loss(model: DepthNet, data: DepthSet, device: torch.device, batch: int = 16) -> float:
    """Mean SI loss over a data set (no augmentation)."""
    return evaluate(model, data, device, batch)[0]


def evaluate(model: DepthNet, data: DepthSet, device: torch.device, batch: int = 16,
             max_depth_m: float = 40.0) -> tuple[float, float]:
    """(mean SI loss, per-image mean delta1 of the metric prediction) over a data set."""
    model.eval()
    ds = TorchDepthSet(data, augment=False)
    vals: list[float] = []
    mets = []
    with torch.inference_mode():
        for i in range(0, len(ds), batch):
            items = [ds[j] for j in range(i, min(i + batch, len(ds)))]
            rgb = torch.stack([a for a, _ in items]).to(device)
            depth = torch.stack([b for _, b in items]).to(device)
            pred = model(rgb)
            vals.append(float(silog_loss(pred, depth).item()) * len(items))
            for p, g in zip(pred.cpu().numpy(), depth.cpu().numpy(), strict=True):
                if np.any((g > 0) & (g <= max_depth_m)):
                    mets.append(depth_metrics(p[0], g[0], max_depth_m=max_depth_m))
    d1 = mean_metrics(mets).delta1 if mets else 0.0
    return float(np.sum(vals) / len(ds)), float(d1)


def plot_losses(
    losses: list[tuple[int, float]], val_losses: list[tuple[int, float]], path: Path, title: str
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    if losses:
        ax.plot(*zip(*losses, strict=True), label="train (SI loss, eq. 1)")
    if val_losses:
        ax.plot(*zip(*val_losses, strict=True), "o-", label="validation")
    ax.set_xlabel("step")
    ax.set_ylabel("loss")
    ax.set_yscale("log")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
