"""Acceptance profiles: which scenarios, seeds and thresholds clear a build for flight.

A profile is YAML (``fixtures/acceptance/<name>.yaml``) validated here (unknown keys are
rejected; an error names the file and the key). Each check flies its scenario once per seed,
with ``overrides`` merged into the scenario (top-level keys replace, ``world`` is merged
key by key) and its ``thresholds`` replacing the scenario's pass criteria.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, field_validator

from hil.errors import ScenarioError
from hil.scenario import (
    REPO_ROOT,
    PassCriteria,
    Scenario,
    check_name,
    load_scenario,
    scenario_from_dict,
    with_rig_vehicle,
)
from vehicle.config import read_yaml, validate_model

PROFILE_DIR = REPO_ROOT / "fixtures" / "acceptance"
DEFAULT_PROFILE = "preflight"


class AcceptanceProfileError(ScenarioError):
    """An acceptance profile is missing or invalid (exit code 2, bad input)."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class Thresholds(_Strict):
    """Pass criteria of one check (see hil.scenario.PassCriteria and hil.checks)."""

    no_collision: bool = True
    goal_within_s: float | None = Field(default=None, gt=0)
    min_clearance_m: float | None = Field(default=None, ge=0)
    max_latency_p95_ms: float | None = Field(default=None, gt=0)
    expect_failsafe: bool = False
    stack_no_crash: bool = Field(default=True, description="no stack exit and no traceback (not with expect_failsafe)")
    max_failed_flights: int = Field(default=0, ge=0, description="flights of this check allowed to fail")

    def pass_criteria(self) -> PassCriteria:
        return PassCriteria(no_collision=self.no_collision, goal_within_s=self.goal_within_s,
                            min_clearance_m=self.min_clearance_m, max_latency_p95_ms=self.max_latency_p95_ms,
                            expect_failsafe=self.expect_failsafe)


class AcceptanceCheck(_Strict):
    name: str
    description: str = ""
    scenario: str
    seeds: list[int] = Field(default_factory=lambda: [0], min_length=1)
    overrides: dict[str, Any] = Field(default_factory=dict)
    thresholds: Thresholds = Field(default_factory=Thresholds)

    @field_validator("name")
    @classmethod
    def _name(cls, v: str) -> str:
        return check_name(v, "check", "/\\ []")  # no brackets: JUnit names are NAME[seed=N]


class AcceptanceProfile(_Strict):
    """``rig`` and ``vehicle`` (a preset name or a file, relative to the profile) pin the drone:
    every check flies that rig and airframe, so the verdict is for one drone."""

    name: str
    description: str = ""
    rig: str | None = Field(default=None, description="rig preset or rig file every check flies")
    vehicle: str | None = Field(default=None, description="vehicle preset or file every check flies")
    checks: list[AcceptanceCheck] = Field(min_length=1)

    @field_validator("checks")
    @classmethod
    def _unique(cls, v: list[AcceptanceCheck]) -> list[AcceptanceCheck]:
        names = [c.name for c in v]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"check names must be unique; repeated: {', '.join(dup)}")
        return v


def resolve_profile_path(name_or_path: str | Path | None) -> Path:
    from hil.scenario import resolve_named_yaml

    return resolve_named_yaml(
        DEFAULT_PROFILE if name_or_path is None else name_or_path, PROFILE_DIR, "acceptance profile", AcceptanceProfileError
    )


def load_profile(name_or_path: str | Path | None = None) -> AcceptanceProfile:
    path = resolve_profile_path(name_or_path)
    data = read_yaml(path, AcceptanceProfileError)
    prof = validate_model(AcceptanceProfile, data, str(path), AcceptanceProfileError)
    files = {k: str((path.parent / v).resolve()) for k, v in (("rig", prof.rig), ("vehicle", prof.vehicle))
             if v is not None and Path(v).suffix in (".yaml", ".yml")}
    prof = prof.model_copy(update=files)
    for key in files:
        if not Path(files[key]).is_file():
            raise AcceptanceProfileError(f"{path}: {key}: {files[key]}: no such file")
    for c in prof.checks:  # every scenario must resolve now, not in the middle of a run
        try:
            check_scenario(c, rig=prof.rig, vehicle=prof.vehicle)
        except ScenarioError as exc:
            raise AcceptanceProfileError(f"{path}: checks.{c.name}: {exc}") from exc
    return prof


def check_scenario(check: AcceptanceCheck, stack_config: str | None = None,
                   extra_stack_args: list[str] | None = None, rig: str | None = None,
                   vehicle: str | None = None) -> Scenario:
    """The scenario a check flies: its base, the overrides, its thresholds, the stack config,
    and the profile's rig and vehicle (they replace the check's)."""
    base = with_rig_vehicle(load_scenario(check.scenario), rig, vehicle, f"acceptance check {check.name}")
    data = base.model_dump(mode="json")
    for k, v in check.overrides.items():
        if k == "world" and isinstance(v, dict):
            data["world"] = {**data["world"], **v}
        elif k == "stack" and isinstance(v, dict):
            data["stack"] = {**data["stack"], **v}
        else:
            data[k] = v
    data["name"] = f"{base.name}-{check.name}" if base.name != check.name else base.name
    data["pass_criteria"] = check.thresholds.pass_criteria().model_dump()
    if stack_config is not None:
        data["stack"] = {**data["stack"], "config": stack_config}
    if extra_stack_args:
        data["stack"] = {**data["stack"], "extra_args": [*data["stack"].get("extra_args", []), *extra_stack_args]}
    return scenario_from_dict(data, f"acceptance check {check.name} ({check.scenario})")
