"""Checkpoint format of the depth network (written by depthtrain, read on the drone).

A ``torch.save`` of a plain dict, loadable with ``weights_only=True``:

    {"format": "depthnet-v1", "config": DepthNetConfig.model_dump(), "state_dict": {...},
     "meta": {"train_width": int, "train_height": int, ...free-form numbers/strings...}}

The state dict may be float16 (the shipped weights are, to keep them small); it is cast back to
float32 on load.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from avoidance.depthnet.errors import WeightsError
from avoidance.depthnet.inputs import DEFAULT_WEIGHTS_NAME, default_weights_path
from avoidance.depthnet.model import DepthNet, DepthNetConfig

__all__ = ["DEFAULT_WEIGHTS_NAME", "FORMAT", "default_weights_path", "load_checkpoint", "save_checkpoint"]

FORMAT = "depthnet-v1"


def save_checkpoint(
    path: str | Path, model: DepthNet, meta: dict[str, Any], half: bool = False
) -> None:
    """Write ``model`` (config + weights) and ``meta`` to ``path`` atomically."""
    sd = {k: (v.half() if half and v.is_floating_point() else v).detach().cpu().clone()
          for k, v in model.state_dict().items()}
    payload = {"format": FORMAT, "config": model.cfg.model_dump(mode="json"), "state_dict": sd,
               "meta": dict(meta)}
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    torch.save(payload, tmp)
    tmp.replace(path)


def load_checkpoint(path: str | Path, device: str = "cpu") -> tuple[DepthNet, dict[str, Any]]:
    """Read a checkpoint; returns the model (eval mode, float32, on ``device``) and its meta."""
    path = Path(path)
    if not path.is_file():
        raise WeightsError(f"depthnet weights not found: {path}")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises several unrelated types for corrupt files
        raise WeightsError(f"cannot read depthnet weights {path}: {exc}") from exc
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise WeightsError(f"{path} is not a {FORMAT} checkpoint (missing or wrong 'format' key)")
    try:
        cfg = DepthNetConfig.model_validate(payload["config"])
    except Exception as exc:
        raise WeightsError(f"{path}: invalid 'config': {exc}") from exc
    model = DepthNet(cfg)
    sd = {k: v.float() if v.is_floating_point() else v for k, v in payload["state_dict"].items()}
    try:
        model.load_state_dict(sd, strict=True)
    except RuntimeError as exc:
        raise WeightsError(f"{path}: weights do not match the config: {exc}") from exc
    meta = payload.get("meta", {})
    return model.to(device).eval(), dict(meta)
