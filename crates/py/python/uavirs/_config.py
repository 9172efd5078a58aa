"""Run configurations as plain dicts, parsed and validated by the Rust code the CLI uses."""

from __future__ import annotations

import copy
import json
import math
import os
from collections.abc import Mapping
from typing import Any, Union

import numpy as np

from . import _native
from ._native import ConfigError

#: What every ``config`` argument accepts: ``None`` (the defaults), a dict (a run config with
#: ``scenario``/``train`` tables, or a bare scenario), or the path of a TOML file of either kind.
ConfigLike = Union[None, Mapping[str, Any], str, "os.PathLike[str]"]

_DEFAULT_JSON = _native.default_config_json()


def default_config() -> dict[str, Any]:
    """The default run config: ``{"scenario": {...}, "train": {...}}``.

    The same numbers ``uavirs config`` prints (docs/model.md §1–8 defaults). Edit the dict and pass it
    as ``config=`` to :func:`uavirs.parallel_env`, :class:`uavirs.VecEnv` or
    :func:`load_config`.
    """
    return json.loads(_DEFAULT_JSON)


def _jsonable(value: Any, path: str) -> Any:
    """Plain JSON types from dicts, sequences, numpy arrays and scalars; non-finite floats are
    refused here, with their path, since JSON cannot carry them."""
    if isinstance(value, Mapping):
        out = {}
        for k, v in value.items():
            if not isinstance(k, str):
                raise ConfigError(f"config keys must be strings, got {k!r} in {path or 'config'}")
            out[k] = _jsonable(v, f"{path}.{k}" if path else k)
        return out
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, (list, tuple)):
        return [_jsonable(v, f"{path}[{i}]") for i, v in enumerate(value)]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        raise ConfigError(f"{path} must be a finite number, got {value}")
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    return value


def _to_json(config: Mapping[str, Any]) -> str:
    return json.dumps(_jsonable(config, ""))


def _sections() -> tuple[set[str], set[str]]:
    d = json.loads(_DEFAULT_JSON)
    return set(d["scenario"]), set(d["train"])


_SCENARIO_SECTIONS, _TRAIN_FIELDS = _sections()


def _merge(into: dict[str, Any], update: Mapping[str, Any]) -> None:
    for k, v in update.items():
        if isinstance(v, Mapping) and isinstance(into.get(k), dict):
            _merge(into[k], v)
        else:
            into[k] = copy.deepcopy(v)


def _apply_override(cfg: dict[str, Any], key: str, value: Any) -> None:
    parts = key.split("__")
    if parts[0] in ("scenario", "train"):
        path = parts
    elif parts[0] in _SCENARIO_SECTIONS:
        path = ["scenario", *parts]
    else:
        raise ConfigError(
            f"unknown override {key!r}: give a scenario section ({', '.join(sorted(_SCENARIO_SECTIONS))}), "
            "'scenario' or 'train', or a path with double underscores such as uav__count=4"
        )
    target: Any = cfg
    for i, p in enumerate(path[:-1]):
        nxt = target.get(p) if isinstance(target, dict) else None
        if not isinstance(nxt, dict):
            raise ConfigError(f"unknown override {key!r}: {'.'.join(path[: i + 1])} is not a table")
        target = nxt
    last = path[-1]
    if isinstance(value, Mapping) and isinstance(target.get(last), dict):
        _merge(target[last], value)
    else:
        target[last] = value


def load_config(config: ConfigLike = None, **overrides: Any) -> dict[str, Any]:
    """A complete, validated run config as a dict.

    ``config`` is ``None`` (the defaults), a dict (a run config with ``scenario`` and/or
    ``train`` tables, or a bare scenario; missing fields take the defaults) or the path of a
    TOML file (a run config as ``uavirs config`` prints and run directories hold, or a bare
    scenario).

    ``overrides`` change single fields or whole sections afterwards: ``uav__count=4`` (a path
    with double underscores; scenario sections need no ``scenario__`` prefix),
    ``episode={"slots": 50}`` (merged into that section) or ``train__hidden=64``.

    Raises :class:`uavirs.ConfigError` (a ``ValueError``) naming the offending field, with the
    validation messages of the command-line programs, and ``FileNotFoundError`` for a missing
    file.
    """
    if config is None:
        text = _DEFAULT_JSON
    elif isinstance(config, Mapping):
        text = _native.config_from_json(_to_json(config))
    elif isinstance(config, (str, os.PathLike)):
        text = _native.config_from_toml_file(os.fspath(config))
    else:
        raise TypeError(
            f"config must be None, a dict or the path of a TOML file, got {type(config).__name__}"
        )
    cfg: dict[str, Any] = json.loads(text)
    if overrides:
        for key, value in overrides.items():
            _apply_override(cfg, key, value)
        cfg = json.loads(_native.config_from_json(_to_json(cfg)))
    return cfg


def config_to_toml(config: ConfigLike = None, **overrides: Any) -> str:
    """The TOML text of a run config (what ``--config FILE`` of the CLI reads)."""
    return _native.config_to_toml(_to_json(load_config(config, **overrides)))


def scenario_json(config: Mapping[str, Any]) -> str:
    """A loaded config as the JSON the native classes take."""
    return json.dumps(config)
