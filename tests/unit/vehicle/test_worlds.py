from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from vehicle.errors import ConfigError, WorldError
from vehicle.geometry import signed_distance
from vehicle.worlds import WORLD_PRESETS, Motion, Obstacle, WorldSpec, generate_world, world_preset


@pytest.mark.parametrize("name", sorted(WORLD_PRESETS))
def test_every_preset_generates_passable_worlds(name: str) -> None:
    w = generate_world(name, seed=1)
    assert w.digest() == generate_world(name, seed=1).digest()
    if name != "open":
        assert w.obstacles
    assert w.is_passable(w.spec.passable_clearance_m or 0.5)
    d = w.to_dict()
    assert d["start_enu_m"] == list(w.start_enu_m) and len(d["obstacles"]) == len(w.obstacles)


def test_paper_forests() -> None:
    small, big = world_preset("forest_25"), world_preset("forest_100")
    assert small.size_m == (25.0, 25.0) and big.size_m == (100.0, 100.0)


def test_spec_from_dict_and_yaml(tmp_path: Path) -> None:
    s = WorldSpec.from_dict({"generator": "walls", "texture": "low"})
    assert s.generator.kind == "walls"
    f = tmp_path / "w.yaml"
    f.write_text("name: f\ngenerator:\n  kind: forest\n  density_per_100m2: 5\n")
    assert WorldSpec.from_yaml(f).generator.density_per_100m2 == 5  # type: ignore[union-attr]
    f.write_text("generator:\n  kind: forest\n  trees: 5\n")
    with pytest.raises(ConfigError, match=r"w\.yaml: generator\.forest\.trees"):
        WorldSpec.from_yaml(f)
    with pytest.raises(ConfigError, match="generator"):
        WorldSpec.from_dict({"generator": "volcano"})


def test_impossible_density_is_an_error() -> None:
    with pytest.raises(WorldError, match="density"):
        generate_world(WorldSpec(generator={"kind": "forest", "density_per_100m2": 80, "min_spacing_m": 1.0},
                                 passable_clearance_m=None, max_attempts=2))


def test_walls_have_gaps_and_low_texture_flag() -> None:
    w = generate_world("walls_low_texture", seed=2)
    assert w.texture == "low" and all(o.role == "wall" for o in w.obstacles)
    assert w.is_passable(0.6) and not w.is_passable(1.0)  # the gap is 1.6 m wide


def test_obstacles3d_has_beams_at_flight_height() -> None:
    w = generate_world("obstacles3d", seed=0)
    beams = [o for o in w.obstacles if o.role == "beam"]
    assert beams and all(abs(b.position_enu_m[2] - w.flight_altitude_m) <= 0.31 for b in beams)
    assert any(o.role == "overhang" for o in w.obstacles)


def test_motion_back_and_forth() -> None:
    m = Motion(((0.0, -5.0, 0.9), (0.0, 5.0, 0.9)), speed_mps=1.0)
    assert np.allclose(m.position_at(0), [0, -5, 0.9])
    assert np.allclose(m.position_at(5_000_000_000), [0, 0, 0.9])
    assert np.allclose(m.position_at(15_000_000_000), [0, 0, 0.9])  # on the way back
    assert np.allclose(m.position_at(20_000_000_000), [0, -5, 0.9])


def test_signed_distance_shapes() -> None:
    cyl = Obstacle("cylinder", (0.0, 0.0, 1.0), (1.0, 1.0, 2.0), "tree")
    box = Obstacle("box", (10.0, 0.0, 1.0), (2.0, 4.0, 2.0), "box", yaw_rad=np.pi / 2)
    d = signed_distance([cyl, box], [[2.0, 0.0, 1.0], [0.0, 0.0, 1.0], [0.0, 0.0, 4.0], [7.0, 0.0, 1.0]])
    assert np.allclose(d, [1.5, -0.5, 2.0, 1.0])


def test_free_path_keeps_clearance() -> None:
    w = generate_world("forest_25", seed=4)
    path = w.free_path(0.6)
    assert path is not None
    pts = np.column_stack([path, np.full(len(path), w.flight_altitude_m)])
    assert signed_distance(w.obstacles, pts).min() >= 0.6 - 1e-9
