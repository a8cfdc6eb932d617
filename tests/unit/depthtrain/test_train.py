"""A few training steps on two rendered images lower the SI loss."""

from __future__ import annotations

import torch

from depthtrain.generate import render_set
from depthtrain.train import TrainConfig, evaluate_loss, lr_at, train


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
