"""A few training steps on two rendered images lower the SI loss."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from avoidance.depthnet.checkpoint import load_checkpoint
from depthtrain.generate import render_set
from depthtrain.train import TrainConfig, epoch_order, evaluate, evaluate_loss, lr_at, train


def test_few_steps_lower_the_loss() -> None:
    data = render_set(["urban"], [11], 1, 96, 64, seed=0, name="two")
    assert len(data) == 2
    torch.manual_seed(0)
    cfg = TrainConfig(max_steps=40, batch_size=2, lr=2e-3, threads=1, log_every=10, device="cpu")
    from avoidance.depthnet.model import DepthNet, preset_config

    torch.manual_seed(cfg.seed)
    before = evaluate_loss(DepthNet(preset_config("small")), data, torch.device("cpu"))
    model, rec = train(cfg, data, out_dir=None, log=lambda _m: None)
    after = evaluate_loss(model, data, torch.device("cpu"))
    assert rec["steps"] == 40
    assert after < 0.7 * before


def test_lr_schedule_shape() -> None:
    assert lr_at(0.0, 1.0) == 0.1
    assert lr_at(0.05, 1.0) == 1.0
    assert lr_at(1.0, 1.0) == 0.02
    assert lr_at(0.5, 1.0) < lr_at(0.3, 1.0)


def _tiny_cfg(**kw: object) -> TrainConfig:
    base: dict[str, object] = {"max_steps": 6, "batch_size": 1, "lr": 2e-3, "threads": 1, "log_every": 2,
                               "device": "cpu", "time_budget_s": 1e6, "val_every": 2, "checkpoint_every": 1}
    return TrainConfig(**{**base, **kw})  # type: ignore[arg-type]


def test_a_resumed_run_ends_where_an_uninterrupted_one_does(tmp_path: Path) -> None:
    data = render_set(["urban"], [11], 2, 96, 64, seed=0, name="four")
    whole, rec_whole = train(_tiny_cfg(name="whole"), data, tmp_path, val=data, log=lambda _m: None)
    _, rec_a = train(_tiny_cfg(name="cut", session_steps=4), data, tmp_path, val=data, log=lambda _m: None)
    assert rec_a["steps"] == 4
    resumed, rec_b = train(_tiny_cfg(name="cut", resume=True), data, tmp_path, val=data, log=lambda _m: None)
    assert rec_b["steps"] == 6
    for (k, a), b in zip(whole.state_dict().items(), resumed.state_dict().values(), strict=True):
        assert torch.equal(a, b), k
    assert rec_b["val_delta1"] == rec_whole["val_delta1"]


def test_the_best_validation_delta1_checkpoint_is_kept(tmp_path: Path) -> None:
    data = render_set(["forest"], [12], 1, 96, 64, seed=0, name="two")
    _, rec = train(_tiny_cfg(name="b"), data, tmp_path, val=data, log=lambda _m: None)
    hist = rec["val_delta1"]
    assert isinstance(hist, list) and len(hist) == 3
    best_step, best = max(hist, key=lambda sd: (sd[1], -sd[0]))
    assert rec["best_step"] == best_step and rec["best_val_delta1"] == best
    _, meta = load_checkpoint(tmp_path / "b_best.pt")
    assert meta["val_delta1"] == round(best, 4)
    model, _ = load_checkpoint(tmp_path / "b_best.pt")
    assert evaluate(model, data, torch.device("cpu"))[1] == pytest.approx(best, abs=1e-6)


def test_epoch_order_is_a_seeded_permutation() -> None:
    a = epoch_order(10, 0, 3)
    assert sorted(a.tolist()) == list(range(10))
    assert np.array_equal(a, epoch_order(10, 0, 3))
    assert not np.array_equal(a, epoch_order(10, 0, 4))
