"""docs/model.md §10 from Python: one snapshot in, every model quantity out."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from typing import Any, Union

import numpy as np

from . import _native


def _plain(value: Any, path: str) -> Any:
    if isinstance(value, Mapping):
        return {str(k): _plain(v, f"{path}.{k}" if path else str(k)) for k, v in value.items()}
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, (list, tuple)):
        return [_plain(v, f"{path}[{i}]") for i, v in enumerate(value)]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        raise ValueError(f"invalid input: {path} is {value}; JSON snapshots hold finite numbers only")
    return value


def physics(snapshot: Union[Mapping[str, Any], str]) -> dict[str, Any]:
    """Evaluate one snapshot exactly as ``uavirs physics`` does (``mean`` fading, thorough SLL
    budget; docs/model.md §10).

    ``snapshot`` is a dict (numpy arrays and scalars are fine) or JSON text with ``uavs``
    ``[[x, y, z], ...]``, ``user`` ``[x, y, z]`` and optionally ``weights``, ``eavesdroppers``,
    ``irs``, ``irs_policy`` (``"geometric"``, ``"csi"``, ``"secrecy"``, ``{"csi_bits": b}``,
    ``{"phases": [...]}``), ``params`` and ``moves``. Returns ``af_peak``,
    ``directivity_integral``, ``irs_phases``, ``gain_user``, ``gains_eavesdroppers``,
    ``rate_user``, ``rates_eavesdroppers``, ``secrecy_rate``, ``max_sll``, ``max_sll_db``,
    ``mainlobe_halfwidth``, ``power`` and ``energy``.

    Raises ``ValueError`` with the command's message on bad input (the CLI prints it after
    ``uavirs physics: `` and exits with status 2). Releases the GIL while it computes.
    """
    if isinstance(snapshot, str):
        text = snapshot
    elif isinstance(snapshot, Mapping):
        text = json.dumps(_plain(snapshot, ""))
    else:
        raise TypeError(f"snapshot must be a dict or JSON text, got {type(snapshot).__name__}")
    return json.loads(_native.physics_json(text))
