"""A few training steps on two rendered images lower the SI loss."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from avoidance.depthnet.checkpoint import load_checkpoint
from depthtrain.data import DepthSet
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
    base: dict[str, object] = {"max_steps": 4, "batch_size": 1, "lr": 2e-3, "threads": 1, "log_every": 2,
                               "device": "cpu", "time_budget_s": 1e6, "val_every": 2, "checkpoint_every": 1}
    return TrainConfig(**{**base, **kw})  # type: ignore[arg-type]


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, object]:
    """One run of 4 steps straight through, and one cut after 2 steps and resumed (same data)."""
    out = tmp_path_factory.mktemp("runs")
    data = render_set(["urban"], [11], 2, 96, 64, seed=0, name="four")
    quiet = lambda _m: None  # noqa: E731
    whole, rec_whole = train(_tiny_cfg(name="whole"), data, out, val=data, log=quiet)
    _, rec_cut = train(_tiny_cfg(name="cut", session_steps=2), data, out, val=data, log=quiet)
    (out / "cut.pt").rename(out / "cut_at_2.pt")  # the resumed session writes cut.pt again
    resumed, rec_res = train(_tiny_cfg(name="cut", resume=True), data, out, val=data, log=quiet)
    return {"out": out, "data": data, "whole": whole, "rec_whole": rec_whole, "rec_cut": rec_cut,
            "resumed": resumed, "rec_res": rec_res}


def test_a_resumed_run_ends_where_an_uninterrupted_one_does(runs: dict[str, object]) -> None:
    rec_cut, rec_res, rec_whole = runs["rec_cut"], runs["rec_res"], runs["rec_whole"]
    assert isinstance(rec_cut, dict) and isinstance(rec_res, dict) and isinstance(rec_whole, dict)
    assert rec_cut["steps"] == 2 and rec_res["steps"] == 4
    whole, resumed = runs["whole"], runs["resumed"]
    assert isinstance(whole, torch.nn.Module) and isinstance(resumed, torch.nn.Module)
    # torch's CPU kernels are not bit-reproducible from run to run here (two uninterrupted runs
    # differ in the last bits, and AdamW turns that into lr-sized steps where a gradient is ~0),
    # so "the same run" means: the resumed weights are far nearer the uninterrupted run's than
    # the weights it resumed from (2 steps) are; a restart without the optimiser state or the
    # schedule lands about half as far (measured: 0.0005 resumed, 0.48 with a fresh optimiser)
    cut, _ = load_checkpoint(Path(str(runs["out"])) / "cut_at_2.pt")

    def flat(m: torch.nn.Module) -> torch.Tensor:
        return torch.cat([v.flatten().float() for v in m.state_dict().values()])

    w, r, c = flat(whole), flat(resumed), flat(cut)
    assert float((w - r).norm()) < 0.05 * float((w - c).norm())
    hr, hw = rec_res["val_delta1"], rec_whole["val_delta1"]
    assert isinstance(hr, list) and isinstance(hw, list) and [s for s, _ in hr] == [s for s, _ in hw] == [2, 4]
    assert [d for _, d in hr] == pytest.approx([d for _, d in hw], abs=1e-4)


def test_the_best_validation_delta1_checkpoint_is_kept(runs: dict[str, object]) -> None:
    rec, out, data = runs["rec_whole"], runs["out"], runs["data"]
    assert isinstance(rec, dict) and isinstance(out, Path) and isinstance(data, DepthSet)
    hist = rec["val_delta1"]
    assert isinstance(hist, list) and [s for s, _ in hist] == [2, 4]
    best_step, best = max(hist, key=lambda sd: (sd[1], -sd[0]))
    assert rec["best_step"] == best_step and rec["best_val_delta1"] == best
    model, meta = load_checkpoint(out / "whole_best.pt")
    assert meta["val_delta1"] == round(best, 4)
    assert evaluate(model, data, torch.device("cpu"))[1] == pytest.approx(best, abs=1e-6)


def test_epoch_order_is_a_seeded_permutation() -> None:
    a = epoch_order(10, 0, 3)
    assert sorted(a.tolist()) == list(range(10))
    assert np.array_equal(a, epoch_order(10, 0, 3))
    assert not np.array_equal(a, epoch_order(10, 0, 4))
