"""Randomized obstacle fields drawn from a scenario's distribution.

A campaign flies N fields around its base scenario. Field ``i`` of a campaign with seed ``S``
is a pure function of ``(S, i)``: ``rng = np.random.default_rng([S, i])`` draws the flight seed
(which fixes the layout: every obstacle position, radius, height; also the stack's and the
autopilot's seeds) and the jitter factors below, so the same ``S`` gives the same fields on any
number of workers, and field ``i`` does not depend on N.

Jitter (our choice; the paper flies its forests without stating a distribution). Each factor is
drawn uniformly in its range and multiplies the base value of every generator key of its group
that the scenario's world generator has:

=============  ==============  =========================================================
group          default range   generator keys
=============  ==============  =========================================================
density        0.75 .. 1.25    ``density_per_100m2``, ``background_density_per_100m2``
size           0.80 .. 1.20    ``radius_min_m``, ``radius_max_m``, ``size_min_m``,
                               ``size_max_m`` (min and max scaled together)
spacing        0.80 .. 1.20    ``min_spacing_m``
=============  ==============  =========================================================

Generators without those keys (walls, open) vary by layout only. Every field is generated
here once (vehicle.worlds.generate_world, a few ms) so that a field that cannot be made passable
with the scenario's clearance is redrawn (sub-draw ``j`` uses ``default_rng([S, i, j])``)
instead of failing inside a flight; the world digest is kept so a table can show that baselines
flew the very same fields.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from hil.campaign.errors import FieldError
from hil.scenario import Scenario, scenario_from_dict, world_spec

DENSITY_KEYS = ("density_per_100m2", "background_density_per_100m2")
SIZE_KEYS = ("radius_min_m", "radius_max_m", "size_min_m", "size_max_m")
SPACING_KEYS = ("min_spacing_m",)
MAX_REDRAWS = 20


class FieldJitter(BaseModel):
    """Ranges of the multiplicative jitter factors (low, high); (1, 1) switches a group off."""

    model_config = ConfigDict(extra="forbid")

    density: tuple[float, float] = (0.75, 1.25)
    size: tuple[float, float] = (0.8, 1.2)
    spacing: tuple[float, float] = (0.8, 1.2)
    layout: bool = Field(default=True, description="draw a new layout seed per field (False: the scenario's seed)")

    @model_validator(mode="after")
    def _ranges(self) -> FieldJitter:
        for name in ("density", "size", "spacing"):
            lo, hi = getattr(self, name)
            if not 0 < lo <= hi:
                raise ValueError(f"jitter {name}: need 0 < low <= high, got ({lo}, {hi})")
        return self


@dataclass(frozen=True)
class FieldDraw:
    """One drawn field: the scenario to fly (seed and world overrides applied)."""

    index: int
    seed: int
    scenario: Scenario
    factors: dict[str, float]
    world_digest: str
    n_obstacles: int


def _u(rng: np.random.Generator, lo_hi: tuple[float, float]) -> float:
    lo, hi = lo_hi
    return float(lo) if lo == hi else float(rng.uniform(lo, hi))


def jittered_world(world: dict[str, Any], factors: dict[str, float]) -> dict[str, Any]:
    """The scenario ``world`` block with the jitter factors applied to its generator."""
    spec = world_spec(world)
    gen = spec.generator.model_dump()
    groups = {"density": DENSITY_KEYS, "size": SIZE_KEYS, "spacing": SPACING_KEYS}
    for group, keys in groups.items():
        for key in keys:
            if key in gen:
                gen[key] = round(float(gen[key]) * factors[group], 6)
    return {**world, "generator": gen}


def draw_field(base: Scenario, campaign_seed: int, index: int, jitter: FieldJitter | None = None) -> FieldDraw:
    """Field ``index`` of a campaign with seed ``campaign_seed`` (see the module docstring)."""
    from vehicle.errors import WorldError
    from vehicle.worlds import generate_world

    jit = jitter or FieldJitter()
    last_err = ""
    for j in range(MAX_REDRAWS):
        rng = np.random.default_rng([int(campaign_seed), int(index)] + ([j] if j else []))
        seed = int(rng.integers(0, 2**31 - 1)) if jit.layout else base.seed + j
        factors = {"density": _u(rng, jit.density), "size": _u(rng, jit.size), "spacing": _u(rng, jit.spacing)}
        data = base.model_dump(mode="json")
        data["seed"] = seed
        data["world"] = jittered_world(base.world, factors)
        try:
            sc = scenario_from_dict(data, f"{base.name} field {index}")
            world = generate_world(world_spec(sc.world), seed=seed)
        except (WorldError, FieldError) as exc:
            last_err = str(exc)
            continue
        return FieldDraw(index, seed, sc, {k: round(v, 6) for k, v in factors.items()}, world.digest(), len(world.obstacles))
    raise FieldError(f"{base.name}: no valid field {index} in {MAX_REDRAWS} draws (last: {last_err})")
