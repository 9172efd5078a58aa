"""uavirs from Python: a UAV swarm forms a virtual antenna array aimed at an intelligent
reflecting surface (IRS) to keep a ground user's link secret from eavesdroppers.

The simulator, the physics and the trained policies are the Rust crates of this repository,
so every number equals what the ``uavirs`` command-line program computes.

* :func:`parallel_env` — a PettingZoo ``ParallelEnv`` over one environment copy
  (:func:`env` gives the AEC version);
* :class:`VecEnv` — K copies stepped in Rust with batched ``[K, N, ...]`` arrays;
* :func:`physics` — the ``uavirs physics`` snapshot interface (docs/model.md §10);
* :func:`load_policy` — a trained swarm from a run or checkpoint directory;
* :func:`default_config`, :func:`load_config`, :func:`config_to_toml` — configs as dicts or
  TOML files, validated as the CLI validates them (:class:`ConfigError`);
* :class:`UniformActions` — the random policy of ``uavirs simulate`` and ``bench env``;
* :func:`render_state`, :func:`positions_from_state` — pictures and positions of a state.
"""

from ._config import ConfigLike, config_to_toml, default_config, load_config
from ._native import ConfigError, UniformActions, __version__
from ._parallel import UavIrsParallelEnv, env, parallel_env
from ._physics import physics
from ._policy import Policy, load_policy
from ._render import positions_from_state, render_state, write_png
from ._vec import VecEnv

__all__ = [
    "ConfigError",
    "ConfigLike",
    "Policy",
    "UavIrsParallelEnv",
    "UniformActions",
    "VecEnv",
    "__version__",
    "config_to_toml",
    "default_config",
    "env",
    "load_config",
    "load_policy",
    "parallel_env",
    "physics",
    "positions_from_state",
    "render_state",
    "write_png",
]
