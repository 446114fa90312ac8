"""Per-module configuration: dataclasses whose defaults are the paper's or redtail's values.

Every module config is a dataclass. This module gives them one way to be saved with a run, loaded back and
overridden from the command line (``key=value`` strings).
"""

from __future__ import annotations

import dataclasses
import json
import typing
from pathlib import Path
from typing import Any, TypeVar

from .errors import BadInputError

C = TypeVar("C")


def to_dict(cfg: Any) -> dict:
    """A JSON-ready dict of a (possibly nested) config dataclass."""
    return json.loads(json.dumps(dataclasses.asdict(cfg), default=_json_default))


def _json_default(o):
    if isinstance(o, Path):
        return str(o)
    if hasattr(o, "tolist"):
        return o.tolist()
    raise TypeError(f"cannot serialise {type(o).__name__}")


def save(cfg: Any, path: str | Path) -> None:
    Path(path).write_text(json.dumps(to_dict(cfg), indent=2, sort_keys=True) + "\n")


def from_dict(cls: type[C], data: dict) -> C:
    """Build ``cls`` from a dict, recursing into nested dataclasses; unknown keys are an error."""
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(data) - names
    if unknown:
        raise BadInputError(f"{cls.__name__}: unknown config keys {sorted(unknown)}")
    kwargs = {}
    for k, v in data.items():
        t = hints.get(k)
        if dataclasses.is_dataclass(t) and isinstance(v, dict):
            v = from_dict(t, v)
        elif isinstance(v, list) and typing.get_origin(t) is tuple:
            v = tuple(v)
        kwargs[k] = v
    return cls(**kwargs)


def load(cls: type[C], path: str | Path) -> C:
    p = Path(path)
    try:
        data = json.loads(p.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise BadInputError(f"{p}: cannot read config ({e})") from None
    return from_dict(cls, data)


def override(cfg: C, assignments: list[str] | dict) -> C:
    """Return a copy of ``cfg`` with ``key=value`` (dotted keys for nested configs) applied.

    Values are parsed as JSON where possible (``beta1_deg=15``, ``smoothing=true``), else kept as strings.
    """
    if isinstance(assignments, dict):
        items = list(assignments.items())
    else:
        items = []
        for a in assignments:
            if "=" not in a:
                raise BadInputError(f"config override {a!r} is not key=value")
            k, v = a.split("=", 1)
            try:
                v = json.loads(v)
            except json.JSONDecodeError:
                pass
            items.append((k.strip(), v))
    for key, value in items:
        cfg = _set(cfg, key.split("."), value)
    return cfg


def _set(cfg, path: list[str], value):
    name = path[0]
    if not dataclasses.is_dataclass(cfg) or name not in {f.name for f in dataclasses.fields(cfg)}:
        raise BadInputError(f"{type(cfg).__name__} has no setting {name!r}")
    if len(path) > 1:
        return dataclasses.replace(cfg, **{name: _set(getattr(cfg, name), path[1:], value)})
    current = getattr(cfg, name)
    if isinstance(current, tuple) and isinstance(value, list):
        value = tuple(value)
    elif isinstance(current, float) and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    return dataclasses.replace(cfg, **{name: value})
