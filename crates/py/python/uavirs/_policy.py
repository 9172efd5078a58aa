"""Trained policies from run directories or checkpoints, loaded as ``uavirs eval`` does."""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from typing import Any, Union

import numpy as np

from . import _native

PathLike = Union[str, "os.PathLike[str]"]


class Policy:
    """The actor networks of a checkpoint (see :func:`load_policy`).

    ``act`` gives, for the same observations, the same actions as ``uavirs eval`` bit for bit
    (batch 1 runs the batch-1 path of a one-copy ``uavirs eval``, a batch of n the batched path
    of ``uavirs eval --envs n``).
    """

    def __init__(self, native: _native.Policy) -> None:
        self._native = native
        #: The run config the policy was trained with (use ``config["scenario"]`` for the env).
        self.config: dict[str, Any] = json.loads(native.config_json())
        #: ``"uav_0"`` ... in agent order.
        self.possible_agents: list[str] = [f"uav_{m}" for m in range(native.agents)]
        self._index = {a: m for m, a in enumerate(self.possible_agents)}

    @property
    def algorithm(self) -> str:
        """``hmca``, ``masac``, ``maddpg``, ``mappo``, ``sal``, ``random`` or ``heuristic``."""
        return self._native.algorithm

    @property
    def version(self) -> int:
        """The number of updates the weights reflect (``policy_version`` of ``uavirs eval``)."""
        return self._native.version

    @property
    def num_agents(self) -> int:
        return self._native.agents

    @property
    def state_dim(self) -> int:
        return self._native.state_dim

    @property
    def directory(self) -> str:
        """The checkpoint directory that was read."""
        return os.fspath(self._native.directory)

    def seed(self, seed: int) -> None:
        """Reseed the exploration noise used by ``deterministic=False``."""
        self._native.seed(int(seed))

    def act(self, observations: Any, deterministic: bool = True, progress: float = 1.0) -> Any:
        """Actions for observations, in the layout they came in.

        * a dict ``{agent: obs}`` (a ``parallel_env`` observation) → ``{agent: [A]}``;
        * ``[state_dim]`` → ``[N, A]``; ``[n, state_dim]`` → ``[n, N, A]``;
        * ``[n, N, state_dim]`` (a ``VecEnv`` observation) → ``[n, N, A]``,

        A being the action values per agent (5 under the default mapping, else 4).

        ``deterministic=False`` samples as in training (``progress`` is the training progress
        n / N_E that HMCA's gravity exploration uses; 1.0 disables it).
        """
        if isinstance(observations, Mapping):
            if not observations:
                return {}
            unknown = [a for a in observations if a not in self._index]
            if unknown:
                raise ValueError(
                    f"unknown agent {unknown[0]!r} (the policy's agents are uav_0 ... uav_{self.num_agents - 1})"
                )
            # Every agent observes the same global state: one forward pass serves them all.
            state = next(iter(observations.values()))
            acts = self._native.act(np.asarray(state, np.float32)[None, :], deterministic, progress)[0]
            return {a: acts[self._index[a]] for a in observations}
        arr = np.asarray(observations, dtype=np.float32)
        if arr.ndim == 1:
            return self._native.act(arr[None, :], deterministic, progress)[0]
        if arr.ndim == 2:
            return self._native.act(arr, deterministic, progress)
        if arr.ndim == 3:
            if arr.shape[1] != self.num_agents:
                raise ValueError(
                    f"observations have shape {arr.shape}, expected (n, {self.num_agents}, {self.state_dim})"
                )
            return self._native.act(arr[:, 0, :], deterministic, progress)
        raise ValueError(
            f"observations have shape {arr.shape}; give [state_dim], [n, state_dim] or [n, N, state_dim]"
        )

    def __call__(self, observations: Any, deterministic: bool = True) -> Any:
        return self.act(observations, deterministic)

    def __repr__(self) -> str:
        return f"uavirs.Policy(algorithm={self.algorithm!r}, version={self.version}, agents={self.num_agents})"


def load_policy(run_or_checkpoint_dir: PathLike) -> Policy:
    """Load the actors of a run directory (``DIR/checkpoint``) or a checkpoint directory.

    Raises ``FileNotFoundError`` when there is no checkpoint there, :class:`uavirs.ConfigError`
    for a bad ``config.toml`` and ``ValueError`` for unusable weights.
    """
    return Policy(_native.Policy(os.fspath(run_or_checkpoint_dir)))
