"""K environment copies stepped together in Rust, with batched numpy arrays."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode

from . import _native
from ._config import ConfigLike, load_config, scenario_json
from ._parallel import check_seed
from ._render import render_state


class VecEnv:
    """``num_envs`` copies of the scenario stepped in Rust (``uavirs_env::VecEnv``).

    Arrays are batched ``[K, N, ...]`` (K copies, N UAVs): ``step(actions [K, N, 4])`` returns
    ``obs [K, N, state_dim]`` (every agent observes its copy's whole state), ``rewards [K, N]``
    float32, ``terminations`` (always False) and ``truncations [K, N]`` bool, and ``infos``: the
    slot metrics as ``[K]`` arrays (``secrecy_rate``, ``max_sll``, ``energy_j``, ...).

    Auto-reset is Gymnasium's *same-step* mode, the Rust one: a copy that played its slot T
    starts its next episode within the same step, so ``obs`` already shows the new start; its
    last state is in ``infos["final_obs"]`` and the finished episode's figures in
    ``infos["episode"]`` (both present only on steps where some copy ended; ``_final_obs`` and
    ``_episode`` mark which).

    Seeding: copy k draws from (seed, k) only, so its episodes are bit-identical to copy k of
    a Rust ``VecEnv::new(cfg, seed, K)`` for the same actions, whatever ``threads`` is.
    ``reset(seed=s)`` rebuilds the copies as the constructor does; ``reset()`` without a seed is
    Rust's ``VecEnv::reset`` (a fresh episode from each copy's stream, as ``uavirs train`` and
    ``uavirs eval`` do right after building theirs).
    """

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": ["rgb_array"]}

    def __init__(
        self,
        num_envs: int,
        config: ConfigLike = None,
        seed: int = 0,
        threads: int = 1,
        **overrides: Any,
    ) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        if isinstance(threads, bool) or not isinstance(threads, (int, np.integer)) or threads < 1:
            raise ValueError(f"threads must be a positive integer, got {threads!r}")
        #: The complete run config in use.
        self.config: dict[str, Any] = load_config(config, **overrides)
        self._native = _native.VecEnv(
            scenario_json(self.config), check_seed(seed), int(num_envs), int(threads)
        )
        k, n, d = self._native.copies, self._native.agents, self._native.state_dim
        self.num_envs: int = k
        self.num_agents: int = n
        self.state_dim: int = d
        #: Normalised action values per agent: 5 under the default ``speed_heading`` action
        #: mapping, 4 under ``cartesian`` and ``polar``.
        self.action_dim: int = self._native.action_dim
        self.possible_agents: list[str] = [f"uav_{m}" for m in range(n)]
        self.agents: list[str] = self.possible_agents[:]
        self.single_observation_space = spaces.Box(-1.0, 1.0, (d,), np.float32)
        self.single_action_space = spaces.Box(-1.0, 1.0, (self.action_dim,), np.float32)
        self.observation_space = spaces.Box(-1.0, 1.0, (k, n, d), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (k, n, self.action_dim), np.float32)
        self.state_space = spaces.Box(-1.0, 1.0, (k, d), np.float32)
        self._zeros = np.zeros((k, n), dtype=bool)

    @property
    def threads(self) -> int:
        """Threads stepping the copies (results do not depend on it)."""
        return self._native.threads

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start every copy afresh; returns ``(obs [K, N, state_dim], {})``."""
        if seed is not None:
            self._native.reseed(check_seed(seed))
        else:
            self._native.reset()
        return self._native.observe(), {}

    def step(
        self, actions: Any
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """One slot in every copy; ``actions`` is ``[K, N, 4]`` (any float dtype)."""
        obs, rewards, ended, final_obs, slot, episode = self._native.step(actions)
        infos: dict[str, Any] = slot
        truncations = np.repeat(ended[:, None], self.num_agents, axis=1)
        if final_obs is not None:
            infos["final_obs"] = final_obs
            infos["_final_obs"] = ended
            infos["episode"] = episode
            infos["_episode"] = ended
        return obs, rewards, self._zeros.copy(), truncations, infos

    def observe(self) -> np.ndarray:
        """``[K, N, state_dim]``: what every agent observes now."""
        return self._native.observe()

    def state(self) -> np.ndarray:
        """``[K, state_dim]``: each copy's global state (centralised critics)."""
        return self._native.state()

    def render(self, copy: int = 0) -> np.ndarray:
        """A top view of copy ``copy`` as an RGB ``uint8`` array."""
        if not 0 <= copy < self.num_envs:
            raise IndexError(f"copy {copy} out of range (num_envs = {self.num_envs})")
        return render_state(self.state()[copy], self.config["scenario"])

    def close(self) -> None:
        """Nothing to release; kept for the Gymnasium-style API."""

    def __repr__(self) -> str:
        return f"uavirs.VecEnv(num_envs={self.num_envs}, agents={self.num_agents}, threads={self.threads})"
