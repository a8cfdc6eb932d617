"""Reading the stack's YAML files into validated models, with errors that name the file and key.

The stack's one YAML loader and validation-error formatter (config, calibration). The harness
has its own (``vehicle.config``) with the same message format, which the stack may not import;
a test checks that both format the same error the same way. Messages:

* ``FILE: cannot read: ...``, ``FILE: not valid YAML: ...``,
  ``FILE: expected a mapping of keys at the top level, got list``;
* one line per problem: ``FILE: key.path: what was expected (got VALUE)``; an unknown key
  lists the keys allowed there.
"""

from __future__ import annotations

import typing
from collections.abc import Sequence
from pathlib import Path
from typing import Any, TypeVar

import yaml
from pydantic import BaseModel, ValidationError

from avoidance.errors import ConfigError

M = TypeVar("M", bound=BaseModel)
Loc = Sequence[int | str]


def _models_in(tp: Any) -> list[type[BaseModel]]:
    """The pydantic models an annotation can hold (through Optional, unions, lists, dicts)."""
    if isinstance(tp, type) and issubclass(tp, BaseModel):
        return [tp]
    out: list[type[BaseModel]] = []
    for arg in typing.get_args(tp):
        out += _models_in(arg)
    return out


def _keys_at(model: type[BaseModel], loc: Loc) -> list[str] | None:
    """The keys ``model`` allows at the mapping that holds ``loc[-1]``; None when not one model."""
    cands = [model]
    for part in loc[:-1]:
        nxt = [m for c in cands if isinstance(part, str) and part in c.model_fields
               for m in _models_in(c.model_fields[part].annotation)]
        if not nxt:  # a list index, a dict key or a union tag: stay on the models found so far
            tagged = [c for c in cands if any(part in typing.get_args(f.annotation)
                                              for f in c.model_fields.values())]
            nxt = tagged or cands
        cands = nxt
    return sorted(cands[0].model_fields) if len(cands) == 1 else None


def _short(value: Any, limit: int = 80) -> str:
    r = repr(value)
    return r if len(r) <= limit else r[: limit - 3] + "..."


def format_validation_error(err: ValidationError, source: str, model: type[BaseModel] | None = None,
                            prefix: Loc = ()) -> str:
    """One line per problem: ``source: key.path: what was expected (got ...)``.

    ``prefix`` is prepended to every key (the model was validated from a sub-block of the file);
    with ``model``, an unknown key's line lists the keys allowed beside it.
    """
    lines = []
    for e in err.errors():
        loc = (*prefix, *e["loc"])
        key = ".".join(str(p) for p in loc) or "(top level)"
        msg = e["msg"]
        if e["type"] == "extra_forbidden" and model is not None:
            known = _keys_at(model, e["loc"])
            if known is not None:
                msg = f"unknown key; expected one of: {', '.join(known)}"
        got = e.get("input")
        got_s = "" if isinstance(got, dict) else f" (got {_short(got)})"
        lines.append(f"{source}: {key}: {msg}{got_s}")
    return "\n".join(lines)


def validate_model(model: type[M], data: Any, source: str, error: type[Exception] = ConfigError,
                   prefix: Loc = ()) -> M:
    """``model.model_validate(data)`` with the error turned into ``error`` naming ``source``."""
    try:
        return model.model_validate(data)
    except ValidationError as err:
        raise error(format_validation_error(err, source, model, prefix)) from err


def read_yaml(path: str | Path, error: type[Exception] = ConfigError) -> dict[str, Any]:
    """The YAML mapping at ``path`` (an empty file reads as ``{}``); errors are ``error``, naming
    the file."""
    p = Path(path)
    try:
        data = yaml.safe_load(p.read_text())
    except OSError as err:
        raise error(f"{p}: cannot read: {err}") from err
    except yaml.YAMLError as err:
        raise error(f"{p}: not valid YAML: {err}") from err
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise error(f"{p}: expected a mapping of keys at the top level, got {type(data).__name__}")
    return data


def load_yaml_model(model: type[M], path: str | Path, error: type[Exception] = ConfigError) -> M:
    """Read ``path`` (YAML) into ``model``; errors name the file and the key."""
    return validate_model(model, read_yaml(path, error), str(path), error)
