"""Scenarios: YAML files in fixtures/scenarios/, loaded into validated models.

An error names the file, the key and what was expected. The ``world`` block is handed to the
vehicle package's world generator and validated by its own model.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from hil.errors import ScenarioError
from vehicle.config import format_validation_error, read_yaml, validate_model

REPO_ROOT = Path(__file__).resolve().parent.parent
SCENARIO_DIR = REPO_ROOT / "fixtures" / "scenarios"
DEFAULT_SCENARIO = "forest_25x25"


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class RigChoice(_Strict):
    preset: Literal["sim", "flight"] = "sim"
    width: int = 160
    height: int = 120

    @model_validator(mode="after")
    def _resolution(self) -> RigChoice:
        if (self.width, self.height) not in {(160, 120), (320, 240), (640, 480)}:
            raise ValueError(f"resolution {self.width}x{self.height} is not one of 160x120, 320x240, 640x480")
        return self


class StackChoice(_Strict):
    """How to launch the stack. ``command`` replaces the default ``python -m avoidance``;
    the harness appends --mavlink, --camera, --calibration and --goal to it."""

    command: list[str] | None = None
    mono: Literal["oracle", "cnn"] = "cnn"
    config: str | None = None
    extra_args: list[str] = Field(default_factory=list)
    kind: Literal["avoidance", "straight", "none"] = "avoidance"


FaultKind = Literal["off", "stuck", "garbage", "delayed", "intermittent", "desync", "kill_stack", "hang_stack"]


class Fault(_Strict):
    at_s: float = Field(ge=0)
    duration_s: float | None = Field(default=None, gt=0)
    target: Literal["left", "right", "both", "stack"] = "both"
    kind: FaultKind
    delay_ms: float = Field(default=0.0, ge=0)
    drop_rate: float = Field(default=0.5, ge=0, le=1)
    skew_ms: float = Field(default=0.0)
    garbage: Literal["noise", "black"] = "noise"


class PassCriteria(_Strict):
    no_collision: bool = True
    goal_within_s: float | None = None
    min_clearance_m: float | None = None
    max_latency_p95_ms: float | None = None
    expect_failsafe: bool = False


class Scenario(_Strict):
    """One flight as data: world, vehicle and rig, stack, faults, timing and pass criteria.

    A validated description (``fixtures/scenarios/*.yaml``, unknown keys rejected); the
    ``world`` block is validated by vehicle.worlds when the scenario is loaded. It flies
    nothing and judges nothing: the runner flies it and hil.checks judges the record.
    """

    name: str
    description: str = ""
    seed: int = 0
    world: dict[str, Any]
    vehicle_preset: str = "quad_x_1200g"
    rig: RigChoice = Field(default_factory=RigChoice)
    duration_s: float = Field(default=60.0, gt=0)
    frame_rate_hz: float = Field(default=10.0, gt=0, le=60)
    latency_ms: float | None = Field(default=None, ge=0)
    mode: Literal["lockstep", "realtime"] = "lockstep"
    flight_altitude_m: float = Field(default=1.5, gt=0)
    cruise_speed_mps: float | None = Field(default=None, gt=0)
    goal_radius_m: float = Field(default=1.0, gt=0)
    stop_on_collision: bool = True
    stack: StackChoice = Field(default_factory=StackChoice)
    pass_criteria: PassCriteria = Field(default_factory=PassCriteria)
    faults: list[Fault] = Field(default_factory=list)
    record_images: bool = True
    record_depth: bool | None = None  # None: record depth when the stack uses the oracle (replay needs it)
    autopilot_params: dict[str, float] = Field(default_factory=dict)

    @field_validator("name")
    @classmethod
    def _name(cls, v: str) -> str:
        if not v or any(c in v for c in "/\\ "):
            raise ValueError("a scenario name is non-empty with no spaces or slashes")
        return v

    @property
    def frame_period_ns(self) -> int:
        return round(1e9 / self.frame_rate_hz)

    @property
    def latency_ns(self) -> int:
        return self.frame_period_ns if self.latency_ms is None else round(self.latency_ms * 1e6)


def scenario_from_dict(data: Any, source: Path | str = "<dict>") -> Scenario:
    if not isinstance(data, dict):
        raise ScenarioError(f"{source}: expected a mapping of keys at the top level, got {type(data).__name__}")
    sc = validate_model(Scenario, data, str(source), ScenarioError)
    _validate_world(sc, source)
    return sc


def world_spec(world: dict[str, Any]) -> Any:
    """The vehicle's WorldSpec of a scenario's ``world`` block: either a full spec, or
    ``preset: NAME`` with top-level keys overriding the preset's."""
    from vehicle.worlds import WORLD_PRESETS, WorldSpec

    data = dict(world)
    preset = data.pop("preset", None)
    if preset is not None:
        if preset not in WORLD_PRESETS:
            raise ValueError(f"unknown world preset {preset!r}; known: {', '.join(sorted(WORLD_PRESETS))}")
        data = {**WORLD_PRESETS[preset], **data}
    return WorldSpec.model_validate(data)


def _validate_world(sc: Scenario, source: Path | str) -> None:
    try:
        world_spec(sc.world)
    except ValidationError as exc:
        from vehicle.worlds import WorldSpec

        raise ScenarioError(format_validation_error(exc, str(source), WorldSpec, ("world",))) from exc
    except ValueError as exc:
        raise ScenarioError(f"{source}: world.preset: {exc}") from exc


def resolve_named_yaml(name_or_path: str | Path, directory: Path, what: str, error: type[Exception]) -> Path:
    """A YAML path as given, or ``directory/<name>.yaml``; the error lists the known names."""
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml") or p.exists():
        if not p.exists():
            raise error(f"{p}: no such {what} file")
        return p
    candidate = directory / f"{name_or_path}.yaml"
    if candidate.exists():
        return candidate
    known = ", ".join(sorted(x.stem for x in directory.glob("*.yaml")))
    raise error(f"unknown {what} {name_or_path!r}; known: {known}")


def resolve_scenario_path(name_or_path: str | Path) -> Path:
    return resolve_named_yaml(name_or_path, SCENARIO_DIR, "scenario", ScenarioError)


def load_scenario(name_or_path: str | Path) -> Scenario:
    path = resolve_scenario_path(name_or_path)
    return scenario_from_dict(read_yaml(path, ScenarioError), path)


def list_scenarios() -> list[str]:
    return sorted(x.stem for x in SCENARIO_DIR.glob("*.yaml"))
