"""Typed node parameters: declaration, coercion of values from YAML or `--set`, and errors."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import yaml


class ParamError(ValueError):
    pass


@dataclass(frozen=True)
class Param:
    """A node parameter: its type (float, int, str, bool, list or dict), default, help and choices."""

    type: type
    default: Any
    help: str = ""
    choices: tuple | None = None

    def coerce(self, value: Any, where: str) -> Any:
        t = self.type
        v = value
        if isinstance(v, str) and t is not str:
            v = parse_value(v)
        if v is None and self.default is None:
            return None
        if t is float and isinstance(v, int) and not isinstance(v, bool):
            v = float(v)
        if t is bool and not isinstance(v, bool):
            raise ParamError(f"{where}: expected true or false, got {value!r}")
        if t is int and (isinstance(v, bool) or not isinstance(v, int)):
            raise ParamError(f"{where}: expected an integer, got {value!r}")
        if t is float and (isinstance(v, bool) or not isinstance(v, float)):
            raise ParamError(f"{where}: expected a number, got {value!r}")
        if t is str and not isinstance(v, str):
            v = str(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else v
            if not isinstance(v, str):
                raise ParamError(f"{where}: expected a string, got {value!r}")
        if t in (list, dict) and not isinstance(v, t):
            raise ParamError(f"{where}: expected a {t.__name__}, got {value!r}")
        if self.choices is not None and v not in self.choices:
            raise ParamError(f"{where}: {v!r} is not one of {list(self.choices)}")
        return v


def parse_value(text: str) -> Any:
    """A `--set` value: YAML scalar syntax (safe_load), so 1, 1.5, true, [1, 2] and 'text' work."""
    try:
        return yaml.safe_load(text) if text.strip() else ""
    except yaml.YAMLError:
        return text


def resolve_params(declared: dict[str, Param], given: dict, where: str) -> dict:
    """Defaults overlaid with given values; unknown names are errors naming the node."""
    unknown = sorted(set(given) - set(declared))
    if unknown:
        raise ParamError(f"{where}: unknown parameter(s) {unknown}; known: {sorted(declared)}")
    out = {}
    for name, p in declared.items():
        out[name] = p.coerce(given[name], f"{where}: parameter {name}") if name in given else p.default
    return out
