"""Data generation: (RGB, metric z-depth) pairs through both rig cameras along flight paths.

Data sets (deterministic per seed; world seeds of different splits never overlap):

* ``train``: seen styles (forest, urban), ``train_worlds`` worlds x ``poses_per_world`` poses;
* ``val``:   seen styles, a few held-out worlds (validation loss during training);
* ``test_seen``: seen styles, held-out worlds;
* ``test_unseen_texture`` / ``test_unseen_objects``: the unseen styles (scenes.py);
* ``train_varied``: the training-only ``varied`` style (each world its own palette, textures,
  ground, light, radii; scenes.py), ``varied_worlds`` worlds; generated only when asked for
  (``only``), so the other splits' files and seeds are what they were.

Each capture gives two images (left id 0, right id 1) sharing a ``pair`` index.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from depthtrain.data import DepthSet, DepthSetBuilder, concat
from depthtrain.render import frame_images, sky_limit_m
from depthtrain.scenes import (
    SEEN_STYLES,
    SKY_BUFFER,
    TRAIN_ONLY_STYLES,
    build_scene,
    flight_poses,
    procedural_rig,
)

OPT_IN_SPLITS = ("train_varied",)


class GenConfig(BaseModel):
    """Sizes of the generated data sets."""

    model_config = ConfigDict(extra="forbid")

    seed: int = 0
    width: int = Field(default=160, gt=31)
    height: int = Field(default=120, gt=31)
    train_worlds: int = Field(default=60, gt=0)
    val_worlds: int = Field(default=2, gt=0)
    test_worlds: int = Field(default=8, gt=0)
    poses_per_world: int = Field(default=16, gt=0)
    test_poses_per_world: int = Field(default=8, gt=0)
    varied_worlds: int = Field(default=120, gt=0)


def render_set(
    styles: Sequence[str], world_seeds: Sequence[int], poses_per_world: int, width: int,
    height: int, seed: int, name: str, tex_dir: Path | None = None,
) -> DepthSet:
    """Worlds ``world_seeds`` cycling through ``styles``, ``poses_per_world`` captures each."""
    out = DepthSetBuilder()
    for k, ws in enumerate(world_seeds):
        style = styles[k % len(styles)]
        scene = build_scene(style, int(ws), tex_dir)
        rig = procedural_rig(scene.style_spec.rig, width, height)
        sky = sky_limit_m(rig, SKY_BUFFER)
        try:
            rng = np.random.default_rng([seed, int(ws), 7])
            for pose in flight_poses(scene, poses_per_world, rng):
                out.add_capture(frame_images(scene.render(rig, pose), sky), int(ws))
        finally:
            scene.close()
    return out.build(name)


def generate_all(
    cfg: GenConfig, out_dir: str | Path, log: Callable[[str], None] = print, force: bool = False,
    only: Sequence[str] | None = None,
) -> dict[str, Path]:
    """Write every split (or those in ``only``) to ``out_dir/<split>_<W>x<H>.npz``; a file that
    exists is kept unless ``force``. Returns the paths of the splits asked for."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    tex = out / "textures"
    base = cfg.seed * 100_000
    splits: dict[str, tuple[Sequence[str], list[int], int]] = {
        "train": (SEEN_STYLES, list(range(base, base + cfg.train_worlds)), cfg.poses_per_world),
        "val": (SEEN_STYLES, list(range(base + 10_000, base + 10_000 + cfg.val_worlds)),
                cfg.test_poses_per_world),
        "test_seen": (SEEN_STYLES, list(range(base + 20_000, base + 20_000 + cfg.test_worlds)),
                      cfg.test_poses_per_world),
        "test_unseen_texture": (("unseen_texture",),
                                list(range(base + 30_000, base + 30_000 + cfg.test_worlds)),
                                cfg.test_poses_per_world),
        "test_unseen_objects": (("unseen_objects",),
                                list(range(base + 40_000, base + 40_000 + cfg.test_worlds)),
                                cfg.test_poses_per_world),
        "train_varied": (TRAIN_ONLY_STYLES, list(range(base + 50_000, base + 50_000 + cfg.varied_worlds)),
                         cfg.poses_per_world),
    }
    paths: dict[str, Path] = {}
    for name, (styles, seeds, n_poses) in splits.items():
        if (only is None and name in OPT_IN_SPLITS) or (only is not None and name not in only):
            continue
        path = out / f"{name}_{cfg.width}x{cfg.height}.npz"
        if name in OPT_IN_SPLITS:
            path = out / f"{name}_{cfg.varied_worlds}_{cfg.width}x{cfg.height}.npz"
        paths[name] = path
        if path.exists() and not force:
            continue
        t0 = time.perf_counter()
        ds = render_set(styles, seeds, n_poses, cfg.width, cfg.height, cfg.seed, name, tex)
        ds.save(path)
        log(f"{name}: {len(ds)} images in {time.perf_counter() - t0:.1f}s -> {path}")
    return paths


__all__ = ["GenConfig", "concat", "generate_all", "render_set"]
