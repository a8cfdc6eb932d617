"""Loading of typed, validated YAML config/presets (pydantic models with ``extra="forbid"``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any, TypeVar

import yaml
from pydantic import BaseModel, ConfigDict, ValidationError

from vehicle.errors import ConfigError

#: ``fixtures/vehicle`` of this repository: quadrotor and rig presets.
FIXTURES_DIR = Path(__file__).resolve().parent.parent / "fixtures" / "vehicle"

M = TypeVar("M", bound=BaseModel)


class StrictModel(BaseModel):
    """Base of every config model: unknown keys are rejected, instances are immutable."""

    model_config = ConfigDict(extra="forbid", frozen=True)


def format_validation_error(err: ValidationError, source: str) -> str:
    """One line per problem: ``source: key.path: what was expected (got ...)``."""
    lines = []
    for e in err.errors():
        loc = ".".join(str(p) for p in e["loc"]) or "<root>"
        got = e.get("input")
        got_s = "" if isinstance(got, dict) else f" (got {got!r})"
        lines.append(f"{source}: {loc}: {e['msg']}{got_s}")
    return "\n".join(lines)


def validate_model(model: type[M], data: Any, source: str) -> M:
    """``model.model_validate(data)`` with the error turned into a :class:`ConfigError` naming ``source``."""
    try:
        return model.model_validate(data)
    except ValidationError as err:
        raise ConfigError(format_validation_error(err, source)) from err


def load_yaml_model(model: type[M], path: str | Path) -> M:
    """Read ``path`` (YAML) into ``model``; errors name the file and the key."""
    p = Path(path)
    try:
        data = yaml.safe_load(p.read_text())
    except OSError as err:
        raise ConfigError(f"{p}: cannot read: {err}") from err
    except yaml.YAMLError as err:
        raise ConfigError(f"{p}: not valid YAML: {err}") from err
    if data is None:
        data = {}
    return validate_model(model, data, str(p))


def resolve_preset(name_or_path: str | Path, subdir: str = "") -> Path:
    """A preset given by name (``fixtures/vehicle/<subdir>/<name>.yaml``) or by a path to a YAML file."""
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml"):
        if not p.is_file():
            raise ConfigError(f"preset file {p} does not exist")
        return p
    cand = FIXTURES_DIR / subdir / f"{name_or_path}.yaml"
    if not cand.is_file():
        known = sorted(f.stem for f in (FIXTURES_DIR / subdir).glob("*.yaml"))
        raise ConfigError(f"unknown preset {name_or_path!r} in {FIXTURES_DIR / subdir}; known: {known}")
    return cand
