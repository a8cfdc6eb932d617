"""Training loop of the depth network: AdamW, one-cycle LR, the SI loss (eq. 1), time budget.

Writes ``<out_dir>/<name>.pt`` (checkpoint, see avoidance.depthnet.checkpoint),
``<out_dir>/<name>_loss.png`` (loss curve) and ``<out_dir>/<name>_log.json`` (config, loss
history, wall time). Uses a GPU when one is present (``device="auto"``).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Literal

import numpy as np
import torch
from pydantic import BaseModel, ConfigDict, Field
from torch.utils.data import DataLoader

from avoidance.depthnet.checkpoint import load_checkpoint, save_checkpoint
from avoidance.depthnet.loss import silog_loss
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
    """Train a fresh model on ``data``; returns it (eval mode) and the run record.

    ``out_dir`` None: nothing is written (used by tests).
    """
    if len(data) < 1:
        raise TrainConfigError("training data set is empty")
    torch.manual_seed(cfg.seed)
    torch.set_num_threads(cfg.threads)
    device = pick_device(cfg.device)
    model = DepthNet(preset_config(cfg.preset, cfg.decoder))
    steps_before = 0
    if cfg.init_from is not None:
        model, init_meta = load_checkpoint(cfg.init_from)
        if model.cfg != preset_config(cfg.preset, cfg.decoder):
            raise TrainConfigError(f"{cfg.init_from}: its architecture is not {cfg.preset}/{cfg.decoder}")
        steps_before = int(init_meta.get("steps", 0))
    model = model.to(device)
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    ds = TorchDepthSet(data, augment=True, seed=cfg.seed)
    gen = torch.Generator().manual_seed(cfg.seed)
    loader = DataLoader(ds, batch_size=min(cfg.batch_size, len(ds)), shuffle=True,
                        drop_last=True, generator=gen, num_workers=0)
    h, w = data.rgb.shape[1:3]
    losses: list[tuple[int, float]] = []
    val_losses: list[tuple[int, float]] = []
    t0 = time.perf_counter()
    step = 0
    running: list[float] = []
    stop = False
    while not stop:
        model.train()
        for rgb, depth in loader:
            progress = max(step / cfg.max_steps, (time.perf_counter() - t0) / cfg.time_budget_s)
            for g in opt.param_groups:
                g["lr"] = lr_at(progress, cfg.lr, cfg.warmup)
            rgb, depth = rgb.to(device), depth.to(device)
            loss = silog_loss(model(rgb), depth)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), 5.0)
            opt.step()
            step += 1
            running.append(float(loss.item()))
            if step % cfg.log_every == 0 or step == cfg.max_steps:
                losses.append((step, float(np.mean(running))))
                running = []
                msg = f"step {step}/{cfg.max_steps} loss {losses[-1][1]:.4f} " \
                      f"t {time.perf_counter() - t0:.0f}s"
                if val is not None and step % (cfg.log_every * 8) == 0:
                    val_losses.append((step, evaluate_loss(model, val, device)))
                    msg += f" val {val_losses[-1][1]:.4f}"
                    model.train()
                log(msg)
            if step >= cfg.max_steps or time.perf_counter() - t0 > cfg.time_budget_s:
                stop = True
                break
        ds.epoch += 1
    wall_s = time.perf_counter() - t0
    if val is not None:
        val_losses.append((step, evaluate_loss(model, val, device)))
    model.eval()
    record: dict[str, object] = {
        "config": cfg.model_dump(), "steps": step, "steps_before": steps_before, "wall_s": wall_s, "device": str(device),
        "train_pairs": len(data), "train_width": int(w), "train_height": int(h),
        "loss": losses, "val_loss": val_losses, "train_style": data.style,
    }
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        meta = {"train_width": int(w), "train_height": int(h), "steps": steps_before + step,
                "wall_s": round(wall_s, 1), "train_pairs": len(data), "train_style": data.style,
                "seed": cfg.seed}
        save_checkpoint(out / f"{cfg.name}.pt", model.cpu(), meta)
        model.to(device)
        (out / f"{cfg.name}_log.json").write_text(json.dumps(record, indent=1))
        plot_losses(losses, val_losses, out / f"{cfg.name}_loss.png", cfg.name)
    return model, record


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
    model.eval()
    ds = TorchDepthSet(data, augment=False)
    vals: list[float] = []
    with torch.inference_mode():
        for i in range(0, len(ds), batch):
            items = [ds[j] for j in range(i, min(i + batch, len(ds)))]
            rgb = torch.stack([a for a, _ in items]).to(device)
            depth = torch.stack([b for _, b in items]).to(device)
            vals.append(float(silog_loss(model(rgb), depth).item()) * len(items))
    return float(np.sum(vals) / len(ds))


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
