"""The PettingZoo ``ParallelEnv`` over one Rust environment copy."""

from __future__ import annotations

import os
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv
from pettingzoo.utils.conversions import parallel_to_aec

from . import _native
from ._config import ConfigLike, load_config, scenario_json
from ._render import positions_from_state, render_state

_U64 = 1 << 64


def check_seed(seed: Any) -> int:
    """Seeds are integers in [0, 2^64) (the Rust seed is a u64)."""
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)):
        raise TypeError(f"seed must be an integer, got {type(seed).__name__}")
    s = int(seed)
    if not 0 <= s < _U64:
        raise ValueError(f"seed must lie in [0, 2**64), got {s}")
    return s


class UavIrsParallelEnv(ParallelEnv[str, np.ndarray, np.ndarray]):
    """The UAV swarm + IRS secure-communication scenario as a PettingZoo ``ParallelEnv``.

    Agents are the UAVs ``"uav_0"`` ... ``"uav_{N-1}"``. Every agent observes the whole
    normalised state of docs/model.md §7 (float32 in [-1, 1]: UAV x, y, z, then the user's and
    each eavesdropper's x, y, then, with ``observation.velocity``, each UAV's velocity); its own
    position is ``obs[3 m : 3 m + 3]``. An action is ``action_space(agent).shape[0]`` values in
    [-1, 1]: the excitation weight I (mapped onto [0, 1]), two horizontal coordinates, the climb
    rate l (onto [-l_max, l_max]) and, under the default ``uav.action_mapping =
    "speed_heading"``, a fifth value, the speed (onto [0, v_max]), the horizontal pair then
    being the heading's direction. The pair is ``(u_x, u_y)``, velocity ``v_max * u`` clipped
    to v_max, under ``"cartesian"``, and ``(v, phi)`` onto [0, v_max] and [0, 2 pi) under
    ``"polar"`` (four values each). Values outside [-1, 1] are clipped, NaN is refused.

    Episodes never terminate; they are truncated after ``min(max_cycles, T)`` slots
    (``max_cycles`` defaults to T = ``episode.slots``). Each step's ``infos[agent]`` holds the
    slot's docs/model.md §7 metrics (``rate_user``, ``rate_eavesdropper_max``, ``secrecy_rate``,
    ``max_sll``, ``max_sll_db``, ``energy_j``, ``boundary_violations``, ``collisions``,
    ``mean_reward``) and the 1-based ``slot``; the last slot adds ``episode`` (the episode's
    figures, as ``metrics.jsonl`` records them).

    Seeding: ``reset(seed=s)`` restarts the copy exactly as copy 0 of a Rust
    ``VecEnv::new(cfg, s, 1)`` (what ``uavirs simulate --seed s`` runs), so the episodes that
    follow are the Rust copy's, one per ``reset()``. The first ``reset()`` without a seed draws
    one from the operating system.
    """

    metadata = {
        "name": "uavirs_v0",
        "render_modes": ["rgb_array"],
        "is_parallelizable": True,
        "render_fps": 1,
    }

    def __init__(
        self, config: ConfigLike = None, *, render_mode: str | None = None, **overrides: Any
    ) -> None:
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        #: The complete run config in use (a dict; ``config["scenario"]`` is the scenario).
        self.config: dict[str, Any] = load_config(config, **overrides)
        self._native = _native.Env(scenario_json(self.config), 0)
        n, d = self._native.agents, self._native.state_dim
        self.possible_agents: list[str] = [f"uav_{m}" for m in range(n)]
        self.agents: list[str] = []
        self._index = {a: m for m, a in enumerate(self.possible_agents)}
        self.observation_spaces = {
            a: spaces.Box(-1.0, 1.0, (d,), np.float32) for a in self.possible_agents
        }
        self.action_spaces = {
            a: spaces.Box(-1.0, 1.0, (self._native.action_dim,), np.float32)
            for a in self.possible_agents
        }
        #: The global state's space (``state()``); equal to every agent's observation space.
        self.state_space = spaces.Box(-1.0, 1.0, (d,), np.float32)
        #: T, the slots of an episode.
        self.slots: int = self._native.slots
        #: Truncate episodes after this many slots (at most T, where the Rust copy resets).
        self.max_cycles: int = self.slots
        self._seeded = False
        self._t = 0
        self._state: np.ndarray = self._native.observe()
        self._weights: np.ndarray | None = None
        self.metadata = {**self.metadata, "render_fps": 1.0 / self.config["scenario"]["episode"]["dt"]}

    # -- PettingZoo API ---------------------------------------------------------------------

    def observation_space(self, agent: str) -> spaces.Box:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Box:
        return self.action_spaces[agent]

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:
        """Start an episode; ``options`` is accepted and ignored."""
        if seed is not None:
            self._native.reseed(check_seed(seed))
        elif not self._seeded:
            self._native.reseed(int.from_bytes(os.urandom(8), "little"))
        elif self._native.slot != 0:
            # Mid-episode (or cut short by max_cycles): draw a fresh start. At slot 0 the copy
            # already stands at the start of its next episode (Rust resets after slot T).
            self._native.reset()
        self._seeded = True
        self._t = 0
        self._weights = None
        self.agents = self.possible_agents[:]
        self._state = self._native.observe()
        rows = np.repeat(self._state[None, :], len(self.agents), axis=0)
        return (
            {a: rows[m] for m, a in enumerate(self.agents)},
            {a: {} for a in self.agents},
        )

    def step(self, actions: dict[str, Any]) -> tuple[
        dict[str, np.ndarray],
        dict[str, float],
        dict[str, bool],
        dict[str, bool],
        dict[str, dict[str, Any]],
    ]:
        """One slot for every agent: ``actions`` maps each live agent to its ``[A]`` action
        (A = 5 under the default mapping, 4 under ``cartesian`` and ``polar``)."""
        if not self.agents:
            raise RuntimeError("the episode is over (every agent was truncated): call reset()")
        obs, rewards, info, episode = self._native.step(actions)
        self._t += 1
        self._state = obs[0]
        self._weights = None
        agents = self.agents
        done = episode is not None or self._t >= self.max_cycles
        if episode is not None:
            info["episode"] = episode
        out = (
            {a: obs[m] for m, a in enumerate(agents)},
            dict(zip(agents, rewards)),
            dict.fromkeys(agents, False),
            dict.fromkeys(agents, done),
            {a: info.copy() for a in agents},
        )
        self._last_actions = actions
        if done:
            self.agents = []
        return out

    def state(self) -> np.ndarray:
        """The global normalised state ``[state_dim]`` (float32), for centralised critics."""
        return self._state.copy()

    def render(self) -> np.ndarray:
        """A top view of the current state as an RGB ``uint8`` array (see
        :func:`uavirs.render_state`)."""
        return render_state(self._state, self.config["scenario"], self._last_weights())

    def close(self) -> None:
        """Nothing to release (no window, no thread); kept for the API."""

    # -- extras -----------------------------------------------------------------------------

    def positions(self) -> dict[str, np.ndarray]:
        """Physical positions (m) of the current state: ``uavs`` ``[N, 3]``, ``user`` ``[3]``,
        ``eavesdroppers`` ``[E, 3]`` (from the normalised state, float32 precision)."""
        return positions_from_state(self._state, self.config["scenario"])

    def _last_weights(self) -> np.ndarray | None:
        if self._weights is None and self._t > 0:
            acts = getattr(self, "_last_actions", None)
            try:
                if isinstance(acts, dict):
                    arr = np.stack([np.asarray(acts[a], np.float64) for a in self.possible_agents])
                else:
                    arr = np.asarray(acts, np.float64)
                self._weights = 0.5 * (np.clip(arr[:, 0], -1.0, 1.0) + 1.0)
            except (KeyError, ValueError, IndexError, TypeError):
                self._weights = None
        return self._weights

    def __str__(self) -> str:
        return "uavirs_v0"


def parallel_env(
    config: ConfigLike = None, *, render_mode: str | None = None, **overrides: Any
) -> UavIrsParallelEnv:
    """The scenario as a PettingZoo ``ParallelEnv`` (see :class:`UavIrsParallelEnv`).

    ``config``: ``None`` (defaults), a dict or a TOML path (see :func:`uavirs.load_config`);
    ``overrides`` such as ``uav__count=4`` or ``episode={"slots": 50}`` change fields.
    """
    return UavIrsParallelEnv(config, render_mode=render_mode, **overrides)


def env(config: ConfigLike = None, *, render_mode: str | None = None, **overrides: Any):
    """The same scenario as a PettingZoo AEC environment (``parallel_to_aec``)."""
    return parallel_to_aec(parallel_env(config, render_mode=render_mode, **overrides))
