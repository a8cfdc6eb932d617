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


def check_name(name: str, what: str, forbidden: str = "/\\ ") -> str:
    """A name that becomes part of a folder or a test id: non-empty, with none of ``forbidden``
    (by default spaces and slashes)."""
    if not name or any(c in name for c in forbidden):
        shown = " ".join(repr(c) for c in forbidden)
        raise ValueError(f"a {what} name is non-empty and has none of {shown}, got {name!r}")
    return name


RIG_PRESETS = ("sim", "flight", "forward")


class RigChoice(_Strict):
    """The rig: a preset (``fixtures/vehicle/rigs/``) at one of three resolutions, or a file.

    ``file`` is a rig geometry, the stack's calibration, a Kalibr camchain or a ROS
    camera_calibration pair (vehicle.calibration_io); a relative path is relative to the
    scenario file. Without ``width``/``height`` a calibration file flies at its own resolution;
    with them it is rescaled. ``mount_position_flu_m``/``pitch_deg`` place a Kalibr or ROS pair
    (which has no body pose) on the body.
    """

    preset: Literal["sim", "flight", "forward"] = "sim"
    file: str | None = None
    width: int = Field(default=160, ge=16, le=4096)
    height: int = Field(default=120, ge=16, le=4096)
    mount_position_flu_m: tuple[float, float, float] | None = None
    pitch_deg: float | None = Field(default=None, ge=-90, le=90)

    @model_validator(mode="after")
    def _resolution(self) -> RigChoice:
        if self.file is not None:
            if self.preset != "sim":  # the default: a dumped file rig carries it
                raise ValueError("give either preset or file, not both")
            return self
        if self.mount_position_flu_m is not None or self.pitch_deg is not None:
            raise ValueError("mount_position_flu_m and pitch_deg place a rig from a file; a preset has its own")
        if (self.width, self.height) not in {(160, 120), (320, 240), (640, 480)}:
            raise ValueError(f"resolution {self.width}x{self.height} is not one of 160x120, 320x240, 640x480")
        return self

    def sim_config(self) -> dict[str, Any]:
        """The vehicle's ``SimConfig.rig`` block of this choice."""
        if self.file is None:
            return {"preset": self.preset, "resolution": f"{self.width}x{self.height}"}
        out: dict[str, Any] = {"file": self.file, "width": self.width, "height": self.height}
        if self.mount_position_flu_m is not None:
            out["mount_position_flu_m"] = self.mount_position_flu_m
        if self.pitch_deg is not None:
            out["pitch_deg"] = self.pitch_deg
        return out


class VehicleChoice(_Strict):
    """The airframe: a preset in ``fixtures/vehicle/`` or a vehicle file (vehicle.quad.QuadParams
    YAML; a relative path is relative to the scenario file)."""

    preset: str | None = None
    file: str | None = None

    @model_validator(mode="after")
    def _one(self) -> VehicleChoice:
        if (self.preset is None) == (self.file is None):
            raise ValueError("give exactly one of preset or file")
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
    vehicle: VehicleChoice | None = None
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
        return check_name(v, "scenario")

    @model_validator(mode="after")
    def _one_vehicle(self) -> Scenario:
        if self.vehicle is not None and "vehicle_preset" in self.model_fields_set \
                and self.vehicle_preset != Scenario.model_fields["vehicle_preset"].default:
            raise ValueError("vehicle and vehicle_preset both given; use vehicle: {preset: NAME} or {file: PATH}")
        return self

    @property
    def quad(self) -> str:
        """The airframe the simulation loads: a preset name or a YAML path."""
        if self.vehicle is None:
            return self.vehicle_preset
        return self.vehicle.file or self.vehicle.preset or self.vehicle_preset

    @property
    def frame_period_ns(self) -> int:
        return round(1e9 / self.frame_rate_hz)

    @property
    def latency_ns(self) -> int:
        return self.frame_period_ns if self.latency_ms is None else round(self.latency_ms * 1e6)


def scenario_from_dict(data: Any, source: Path | str = "<dict>") -> Scenario:
    """A validated scenario; with ``source`` a path, ``rig.file`` and ``vehicle.file`` are
    relative to its folder. A rig or vehicle file is read now (its errors name that file)."""
    if not isinstance(data, dict):
        raise ScenarioError(f"{source}: expected a mapping of keys at the top level, got {type(data).__name__}")
    base = Path(source).parent if isinstance(source, Path) else Path.cwd()
    data = _absolute_files(data, base)
    data = _rig_file_size(data, source)
    sc = validate_model(Scenario, data, str(source), ScenarioError)
    _validate_world(sc, source)
    _validate_vehicle(sc, source)
    return sc


def _absolute_files(data: dict[str, Any], base: Path) -> dict[str, Any]:
    out = dict(data)
    for key in ("rig", "vehicle"):
        blk = out.get(key)
        if isinstance(blk, dict) and isinstance(blk.get("file"), str):
            f = Path(blk["file"]).expanduser()
            out[key] = {**blk, "file": str(f if f.is_absolute() else (base / f).resolve())}
    return out


def _rig_file_size(data: dict[str, Any], source: Path | str) -> dict[str, Any]:
    """A rig file without width/height flies at the file's resolution: fill them in from it
    (so the scenario dumped and loaded again is the same rig)."""
    blk = data.get("rig")
    if not isinstance(blk, dict) or not isinstance(blk.get("file"), str) or ("width" in blk and "height" in blk) \
            or blk.get("preset", "sim") != "sim":  # (preset and file: the model says so)
        return data
    from vehicle.calibration_io import load_rig_file
    from vehicle.errors import ConfigError

    try:
        cal = load_rig_file(blk["file"], width=blk.get("width"), height=blk.get("height"))
    except ConfigError as exc:
        raise ScenarioError(f"{source}: rig.file: {exc}") from exc
    except (TypeError, ValueError) as exc:
        raise ScenarioError(f"{source}: rig: {exc}") from exc
    return {**data, "rig": {**blk, "width": cal.image_width, "height": cal.image_height}}


def _validate_vehicle(sc: Scenario, source: Path | str) -> None:
    """Read the rig file (with its placement) and the vehicle file now, not at take-off."""
    from vehicle.errors import ConfigError
    from vehicle.quad import load_quad_params
    from vehicle.rig import RigConfig

    if sc.rig.file is not None:
        try:
            RigConfig.model_validate(sc.rig.sim_config()).build_calibration()
        except ConfigError as exc:
            raise ScenarioError(f"{source}: rig.file: {exc}") from exc
    if sc.vehicle is not None:
        try:
            load_quad_params(sc.quad)
        except ConfigError as exc:
            raise ScenarioError(f"{source}: vehicle.{'file' if sc.vehicle.file else 'preset'}: {exc}") from exc


def with_rig_vehicle(sc: Scenario, rig: str | None = None, vehicle: str | None = None,
                     source: str = "command line") -> Scenario:
    """``sc`` with another rig (a preset name or a rig file) and/or vehicle (a preset name or a
    vehicle file); paths are relative to the working directory. ``hil fly/campaign/acceptance
    --rig/--vehicle`` and an acceptance profile's ``rig``/``vehicle`` use it."""
    if rig is None and vehicle is None:
        return sc
    data = sc.model_dump(mode="json", exclude_unset=False)
    if rig is not None:
        data["rig"] = rig_block(rig, sc.rig)
    if vehicle is not None:
        data.pop("vehicle_preset", None)
        data["vehicle"] = {"file": vehicle} if Path(vehicle).suffix in (".yaml", ".yml") else {"preset": vehicle}
    return scenario_from_dict(data, source)


def rig_block(rig: str, current: RigChoice | None = None) -> dict[str, Any]:
    """The ``rig`` block of ``--rig NAME_OR_FILE``: a preset keeps the current resolution, a file
    flies at its own."""
    if rig in RIG_PRESETS:
        w, h = (current.width, current.height) if current is not None and current.file is None else (160, 120)
        return {"preset": rig, "width": w, "height": h}
    if Path(rig).suffix not in (".yaml", ".yml"):
        raise ScenarioError(f"--rig {rig}: expected a rig preset ({', '.join(RIG_PRESETS)}) or a YAML file")
    return {"file": str(Path(rig).expanduser().resolve())}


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
