"""The batched VecEnv: shapes, dtypes, auto-reset, seeding and thread independence."""

from __future__ import annotations

import numpy as np
import pytest

import uavirs


def _episode_bits(venv: uavirs.VecEnv, steps: int, seed: int) -> list[bytes]:
    acts = uavirs.UniformActions(seed)
    k, n = venv.num_envs, venv.num_agents
    bits = []
    for _ in range(steps):
        obs, rew, _, trunc, infos = venv.step(acts.sample((k, n, venv.action_dim)))
        bits += [obs.tobytes(), rew.tobytes(), trunc.tobytes(), infos["secrecy_rate"].tobytes()]
    return bits


def test_shapes_dtypes_and_spaces(tiny_config):
    venv = uavirs.VecEnv(3, tiny_config, seed=1)
    k, n, d = 3, 4, 3 * 4 + 2 + 2
    assert (venv.num_envs, venv.num_agents, venv.state_dim) == (k, n, d)
    obs, infos = venv.reset()
    assert obs.shape == (k, n, d) and obs.dtype == np.float32 and infos == {}
    assert venv.observation_space.contains(obs)
    assert np.array_equal(obs[:, 0], venv.state()) and np.array_equal(obs[:, 0], obs[:, 3])
    obs, rew, term, trunc, infos = venv.step(np.zeros((k, n, venv.action_dim), np.float64))
    assert rew.shape == (k, n) and rew.dtype == np.float32
    assert term.shape == trunc.shape == (k, n) and term.dtype == trunc.dtype == np.bool_
    assert not term.any() and not trunc.any()
    assert infos["secrecy_rate"].shape == (k,) and infos["secrecy_rate"].dtype == np.float64
    assert infos["collisions"].dtype == np.uint32
    assert "final_obs" not in infos
    assert venv.metadata["autoreset_mode"].value == "SameStep"


def test_same_step_autoreset(tiny_config):
    t = tiny_config["scenario"]["episode"]["slots"]
    venv = uavirs.VecEnv(2, tiny_config, seed=4)
    venv.reset(seed=4)
    acts = uavirs.UniformActions(9)
    for slot in range(1, 2 * t + 1):
        before = venv.observe()
        obs, _, _, trunc, infos = venv.step(acts.sample((2, 4, venv.action_dim)))
        end = slot % t == 0
        assert trunc.all() == end and trunc.any() == end
        if end:
            assert infos["_final_obs"].all() and infos["_episode"].all()
            assert not np.array_equal(infos["final_obs"], obs)  # obs shows the new start
            ep = infos["episode"]
            assert (ep["slots"] == t).all() and (ep["episode"] == slot // t - 1).all()
            assert np.allclose(ep["mean_reward"] * t, ep["total_reward"])
        else:
            assert "final_obs" not in infos
        assert not np.array_equal(before, obs)


def test_copies_depend_on_seed_and_index_only(tiny_config):
    # Threads change nothing; a copy of a larger VecEnv is the same copy as in a smaller one.
    a = uavirs.VecEnv(4, tiny_config, seed=11, threads=1)
    b = uavirs.VecEnv(4, tiny_config, seed=11, threads=3)
    assert b.threads == 3
    assert _episode_bits(a, 60, 2) == _episode_bits(b, 60, 2)
    one = uavirs.VecEnv(1, tiny_config, seed=11)
    four = uavirs.VecEnv(4, tiny_config, seed=11)
    assert np.array_equal(one.state()[0], four.state()[0])
    assert not np.array_equal(four.state()[0], four.state()[1])


def test_reset_semantics(tiny_config):
    venv = uavirs.VecEnv(2, tiny_config, seed=5)
    built = venv.state()
    again, _ = venv.reset(seed=5)  # rebuilds: the constructor's start
    assert np.array_equal(again[:, 0], built)
    fresh, _ = venv.reset()  # Rust VecEnv::reset: the next start of each stream
    assert not np.array_equal(fresh[:, 0], built)
    other = uavirs.VecEnv(2, tiny_config, seed=5)
    other.reset()
    assert np.array_equal(other.state(), fresh[:, 0])


def test_parallel_env_follows_the_one_copy_vecenv(tiny_config):
    # The PettingZoo env replays copy 0's episodes, one per reset().
    t = tiny_config["scenario"]["episode"]["slots"]
    venv = uavirs.VecEnv(1, tiny_config, seed=8)
    penv = uavirs.parallel_env(tiny_config)
    penv.reset(seed=8)
    acts = uavirs.UniformActions(8)
    for _ in range(2 * t + 3):
        if not penv.agents:
            penv.reset()
        a = acts.sample((1, 4, venv.action_dim))
        vo, vr, _, vt, vi = venv.step(a)
        po, pr, _, pt, pi = penv.step({f"uav_{m}": a[0, m] for m in range(4)})
        final = vi["final_obs"][0] if vt.any() else vo[0]
        assert np.array_equal(po["uav_0"], final[0])
        assert [pr[f"uav_{m}"] for m in range(4)] == vr[0].tolist()
        assert pi["uav_0"]["secrecy_rate"] == vi["secrecy_rate"][0]


def test_render_a_copy(tiny_config):
    venv = uavirs.VecEnv(2, tiny_config)
    img = venv.render(1)
    assert img.dtype == np.uint8 and img.shape[2] == 3
    with pytest.raises(IndexError):
        venv.render(2)
