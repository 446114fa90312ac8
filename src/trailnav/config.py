"""Per-module configuration: dataclasses whose defaults are the paper's or redtail's values.

Every module config is a dataclass. This module gives them one way to be saved with a run, loaded back and
overridden from the command line (``key=value`` strings).
"""

from __future__ import annotations

import dataclasses
import json
import math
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
        cfg = _set(cfg, key.split("."), value, key)
    return cfg


def parse_named_numbers(items: list[str], option: str, example: str) -> dict[str, float]:
    """``["a=1", "b=0.5"]`` (a repeatable ``NAME=NUMBER`` option) -> ``{"a": 1.0, "b": 0.5}``, or a one-line
    error naming ``option`` and showing ``example``."""
    out = {}
    for item in items:
        name, sep, value = item.partition("=")
        try:
            if not sep or not name.strip():
                raise ValueError
            out[name.strip()] = float(value)
        except ValueError:
            raise BadInputError(f"{option} {item!r}: expected NAME=NUMBER, e.g. {example}") from None
    return out


def _set(cfg, path: list[str], value, key: str):
    name = path[0]
    if not dataclasses.is_dataclass(cfg) or name not in {f.name for f in dataclasses.fields(cfg)}:
        raise BadInputError(f"{type(cfg).__name__} has no setting {name!r}")
    if len(path) > 1:
        return dataclasses.replace(cfg, **{name: _set(getattr(cfg, name), path[1:], value, key)})
    current = getattr(cfg, name)
    try:
        hint = typing.get_type_hints(type(cfg)).get(name)
    except (NameError, TypeError):  # an annotation that does not resolve at run time: go by the value alone
        hint = None
    if value in ("None", "none") and type(None) in typing.get_args(hint):
        value = None  # Python's spelling of JSON's null, as the defaults print it
    if value is None and current is not None and hint is not None and type(None) not in typing.get_args(hint):
        raise BadInputError(f"{key}=null: this setting needs a value (its default is {current!r})")
    if current is None:  # an optional setting: check against its declared type (``int | None``), if there is one
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        current = args[0]() if len(args) == 1 and args[0] in (bool, int, float, str) else None
        if isinstance(current, float):
            current = math.inf  # an optional limit (max_time_s): inf is a meaningful "none", as null is
    variadic = typing.get_origin(hint) is tuple and typing.get_args(hint)[-1:] == (Ellipsis,)
    if (variadic or hint is tuple) and isinstance(value, (list, tuple)):
        # ``tuple[str, ...]`` or a bare ``tuple``: any number of values, each of the declared type (bare: that of
        # the default's items, where they share one)
        kinds = {typing.get_args(hint)[0]} if variadic else {type(c) for c in current or ()}
        item = next(iter(kinds)) if len(kinds) == 1 else None
        value = tuple(_like(item() if item in (bool, int, float, str) else None, v, key) for v in value)
    elif value is not None:
        value = _like(current, value, key)
    try:
        return dataclasses.replace(cfg, **{name: value})
    except (ValueError, TypeError) as e:  # the config's own checks (__post_init__)
        raise BadInputError(f"{key}={value!r}: {e}") from None


def _like(current, value, name: str):
    """``value`` as the type of the setting's current value, or a one-line error: a string where a number goes,
    1.5 for a count or NaN would otherwise fail deep inside the run, or not at all."""
    def bad(what: str):
        return BadInputError(f"{name}={value!r}: expected {what}")

    if current is None or isinstance(current, (dict, list)):
        return value  # optional / free-form settings: their users check them
    if isinstance(current, bool):
        if not isinstance(value, bool):
            raise bad("true or false")
        return value
    if isinstance(current, int):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or value != int(value) \
                or not math.isfinite(value):
            raise bad("a whole number")
        return int(value)
    if isinstance(current, float):
        if isinstance(value, str) and value.strip().lower().lstrip("+-") in ("inf", "infinity"):
            value = float(value)  # Python's spelling, as the defaults print (JSON has only Infinity)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise bad("a number")
        if math.isnan(value) or (math.isinf(value) and not math.isinf(current)):
            raise bad("a finite number")
        return float(value)
    if isinstance(current, str):
        if not isinstance(value, str):
            raise bad("a string")
        return value
    if isinstance(current, tuple):
        if not isinstance(value, (list, tuple)):
            raise bad(f"a list like {list(current)}")
        if current and len(value) != len(current):
            raise bad(f"{len(current)} values, like {list(current)}")
        return tuple(_like(c, v, name) for c, v in zip(current, value)) if current else tuple(value)
    return value
