"""PettingZoo's own conformance tests (warnings are errors, see pyproject.toml) and a longer
determinism check of our own."""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium.utils.env_checker import data_equivalence
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test, seed_test
from pettingzoo.test.state_test import state_test
from pettingzoo.utils.conversions import parallel_to_aec

import uavirs


def test_parallel_api():
    parallel_api_test(uavirs.parallel_env(), num_cycles=1000)


def test_parallel_api_small_scenario_and_max_cycles():
    env = uavirs.parallel_env(uav__count=3, episode={"slots": 12})
    parallel_api_test(env, num_cycles=1000)
    # max_cycles below T cuts episodes short; the next reset starts a fresh one.
    env.max_cycles = 5
    env.reset(seed=1)
    for t in range(1, 6):
        _, _, _, trunc, infos = env.step({a: env.action_space(a).sample() for a in env.agents})
        assert all(trunc.values()) == (t == 5)
        assert infos["uav_0"]["slot"] == t
    assert env.agents == []
    env.reset()
    assert env.agents == env.possible_agents


def test_aec_api():
    api_test(parallel_to_aec(uavirs.parallel_env()), num_cycles=1000)
    api_test(uavirs.env(episode__slots=10), num_cycles=100)


def test_parallel_seed():
    parallel_seed_test(uavirs.parallel_env)


def test_aec_seed():
    seed_test(uavirs.env, num_cycles=50)


def test_state():
    state_test(uavirs.env(), uavirs.parallel_env(), num_cycles=50)


def _roll(env: uavirs.UavIrsParallelEnv, seed: int, steps: int) -> list:
    """`steps` slots of seeded random actions, across episode boundaries."""
    out = []
    obs, infos = env.reset(seed=seed)
    out.append((obs, infos))
    for i, a in enumerate(env.possible_agents):
        env.action_space(a).seed(seed + i)
    for _ in range(steps):
        if not env.agents:
            obs, infos = env.reset()
            out.append((obs, infos))
        actions = {a: env.action_space(a).sample() for a in env.agents}
        out.append(env.step(actions))
        out.append(env.state())
    return out


def test_same_seed_same_200_steps():
    # T = 100: 200 steps cover two episodes and the reset between them.
    a = _roll(uavirs.parallel_env(), 42, 200)
    b = _roll(uavirs.parallel_env(), 42, 200)
    assert len(a) == len(b)
    for x, y in zip(a, b):
        assert data_equivalence(x, y)
    # data_equivalence allows float tolerance: demand identical bits too.
    for x, y in zip(a, b):
        if isinstance(x, np.ndarray):
            assert np.array_equal(x, y)
        elif isinstance(x, tuple):
            obs_x, obs_y = x[0], y[0]
            for agent in obs_x:
                assert np.array_equal(obs_x[agent], obs_y[agent])
            if len(x) == 5:
                assert x[1] == y[1] and x[4] == y[4]
    c = _roll(uavirs.parallel_env(), 43, 5)
    assert not np.array_equal(a[0][0]["uav_0"], c[0][0]["uav_0"])


def test_observations_actions_and_infos():
    env = uavirs.parallel_env()
    obs, infos = env.reset(seed=5)
    n = env.config["scenario"]["uav"]["count"]
    d = 3 * n + 2 + 2 * len(env.config["scenario"]["ground"]["eavesdroppers"])
    assert env.possible_agents == [f"uav_{m}" for m in range(n)]
    assert infos == {a: {} for a in env.agents}
    for a in env.agents:
        assert obs[a].dtype == np.float32 and obs[a].shape == (d,)
        assert env.observation_space(a).contains(obs[a])
        assert np.array_equal(obs[a], env.state())
    obs, rew, term, trunc, infos = env.step({a: np.zeros(5, np.float32) for a in env.agents})
    assert set(rew) == set(env.possible_agents)
    assert all(isinstance(r, float) for r in rew.values())
    assert not any(term.values()) and not any(trunc.values())
    info = infos["uav_0"]
    for key in ("rate_user", "rate_eavesdropper_max", "secrecy_rate", "max_sll", "max_sll_db",
                "energy_j", "boundary_violations", "collisions", "mean_reward", "slot"):
        assert key in info
    assert info["slot"] == 1
    assert info["mean_reward"] == pytest.approx(np.mean(list(rew.values())), abs=1e-5)
    # Positions come back in metres inside their regions.
    pos = env.positions()
    assert pos["uavs"].shape == (n, 3)
    assert np.all((pos["uavs"][:, 2] >= 75 - 1e-3) & (pos["uavs"][:, 2] <= 95 + 1e-3))


def test_truncation_at_t_carries_the_episode():
    env = uavirs.parallel_env(episode__slots=7)
    env.reset(seed=3)
    for t in range(1, 8):
        _, _, term, trunc, infos = env.step({a: env.action_space(a).sample() for a in env.agents})
        assert not any(term.values())
        assert all(trunc.values()) == (t == 7)
    ep = infos["uav_0"]["episode"]
    assert ep["slots"] == 7 and ep["episode"] == 0
    assert env.agents == []
    with pytest.raises(RuntimeError, match="reset"):
        env.step({})


def test_render_draws_the_scene():
    env = uavirs.parallel_env(render_mode="rgb_array")
    env.reset(seed=0)
    img = env.render()
    assert img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3
    assert img.shape[1] == 480 and 100 < img.shape[0] < 480
    colours = {tuple(c) for c in img.reshape(-1, 3)[:: 7]}
    assert len(colours) > 5
    # Full weight, heading east at v_max / 2 (speed-heading mapping: the fifth value is speed).
    env.step({a: np.array([1, 1, 0, 0, 0], np.float32) for a in env.agents})
    assert not np.array_equal(env.render(), img)
    env.close()


def test_velocity_observation_and_polar_mapping():
    """Scenario options that change the state or the meaning of actions pass the same tests."""
    env = uavirs.parallel_env(observation__velocity=True, uav__action_mapping="polar",
                              episode__slots=10)
    n = env.config["scenario"]["uav"]["count"]
    assert env.observation_space("uav_0").shape == (3 * n + 2 + 2 + 3 * n,)
    parallel_api_test(env, num_cycles=100)
    env.reset(seed=0)
    env.step({a: env.action_space(a).sample() for a in env.agents})
    assert env.positions()["uavs"].shape == (n, 3)
    assert env.render().ndim == 3


def test_speed_heading_mapping_has_five_action_values():
    """The speed-heading mapping adds a fifth action value, the speed; the API tests pass."""
    env = uavirs.parallel_env(uav__action_mapping="speed_heading", episode__slots=10)
    assert env.action_space("uav_0").shape == (5,)
    parallel_api_test(env, num_cycles=100)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.step({a: np.zeros(4, np.float32) for a in env.agents})
    vec = uavirs.VecEnv(2, uav__action_mapping="speed_heading")
    assert vec.single_action_space.shape == (5,)
