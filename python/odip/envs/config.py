"""Cell configuration from ``gymnasium.make`` keywords."""

from __future__ import annotations

import json
from typing import Any

from odip import _core
from odip.errors import InvalidConfigError

__all__ = ["make_config", "CONFIG_KEYS"]

_DEFAULT: dict[str, Any] = json.loads(_core.default_config_json())

#: Keywords that set a field of the Rust ``CellConfig`` of the same name.
CONFIG_KEYS = tuple(k for k in _DEFAULT if k != "max_steps")

_NO_RANDOMIZATION = {"light": False, "table": False, "camera": False, "camera_jitter_m": 0.0}


def _merge(base: dict[str, Any], over: dict[str, Any], path: str) -> dict[str, Any]:
    out = dict(base)
    for k, v in over.items():
        if k not in base:
            raise InvalidConfigError(f"unknown config key {path}{k!r}; known: {', '.join(base)}")
        out[k] = _merge(base[k], v, f"{path}{k}.") if isinstance(base[k], dict) and isinstance(v, dict) else v
    return out


def make_config(max_steps: int | None = None, **kwargs: Any) -> dict[str, Any]:
    """The full config dict: the Rust defaults overridden by ``kwargs``.

    ``randomization`` may be ``True`` (the default, everything on), ``False``
    (nothing randomised) or a dict of the switches. ``categories`` is a list
    of names (``"cube"``, ``"can"``, ``"box"``, ``"bottle"``); ``pile_size``
    and ``base_objects`` are ``(lo, hi)`` pairs, inclusive.
    """
    rand = kwargs.get("randomization")
    if rand is True:
        kwargs["randomization"] = _DEFAULT["randomization"]
    elif rand is False:
        kwargs["randomization"] = _NO_RANDOMIZATION
    for key in ("pile_size", "base_objects"):
        if isinstance(kwargs.get(key), tuple):
            kwargs[key] = list(kwargs[key])
    if isinstance(kwargs.get("categories"), str):
        kwargs["categories"] = [kwargs["categories"]]
    cfg = _merge(_DEFAULT, kwargs, "")
    cfg["max_steps"] = max_steps
    if isinstance(cfg.get("categories"), list):
        cfg["categories"] = [c.strip().lower() if isinstance(c, str) else c for c in cfg["categories"]]
    return cfg


def config_json(cfg: dict[str, Any]) -> str:
    """``cfg`` as the JSON the Rust side parses (and validates)."""
    try:
        return json.dumps(cfg)
    except TypeError as e:
        raise InvalidConfigError(f"config is not JSON-serialisable: {e}") from None
