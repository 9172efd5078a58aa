"""Bit-identity with the Rust command-line program: the same seeds and actions give the same
numbers, compared exactly (JSON carries f64 losslessly both ways)."""

from __future__ import annotations

import json

import numpy as np
import pytest

import uavirs

from conftest import json_lines

SLOT_FIELDS = ("rate_user", "rate_eavesdropper_max", "secrecy_rate", "max_sll", "max_sll_db",
               "energy_j", "boundary_violations", "collisions", "mean_reward")
MEAN_FIELDS = ("mean_reward", "total_reward", "secrecy_rate", "max_sll", "max_sll_db",
               "energy_j", "violations")


@pytest.mark.parametrize("seed", [0, 17])
def test_vecenv_episode_equals_uavirs_simulate(cli, tiny_config, tiny_toml, seed):
    """`uavirs simulate --seed S` runs copy 0 of a one-copy Rust VecEnv under the uniform
    random policy seeded with S: the Python VecEnv and parallel_env must give every slot's
    metrics bit for bit."""
    lines = json_lines(cli("simulate", "--json", "--seed", seed, "--config", tiny_toml).stdout)
    slots = [l["metrics"] for l in lines if "metrics" in l]
    (episode,) = [l["episode"] for l in lines if "episode" in l]
    t = tiny_config["scenario"]["episode"]["slots"]
    assert len(slots) == t

    venv = uavirs.VecEnv(1, tiny_config, seed=seed)
    acts = uavirs.UniformActions(seed)
    penv = uavirs.parallel_env(tiny_config)
    penv.reset(seed=seed)
    for rust in slots:
        a = acts.sample((1, 4, venv.action_dim))
        _, _, _, _, vinfo = venv.step(a)
        _, _, _, _, pinfo = penv.step(a[0])
        for f in SLOT_FIELDS:
            assert vinfo[f][0] == rust[f], f
            assert pinfo["uav_0"][f] == rust[f], f
    assert vinfo["_episode"][0]
    for f, v in episode.items():
        assert vinfo["episode"][f][0] == v, f
        assert pinfo["uav_0"]["episode"][f] == v, f


def _mean(xs: list[float]) -> float:
    # Rust's `iter().sum::<f64>() / n`: left to right from -0.0.
    acc = -0.0
    for x in xs:
        acc += x
    return acc / max(len(xs), 1)


def _eval_in_python(policy: uavirs.Policy, copies: int, episodes: int, seed: int) -> dict:
    """`uavirs eval` (trainer::evaluate) written with the Python API."""
    cfg = uavirs.load_config(policy.config, sll__reward_budget="fast")
    venv = uavirs.VecEnv(copies, cfg, seed=seed)
    obs, _ = venv.reset()
    finished = []
    while len(finished) < episodes:
        obs, _, _, _, infos = venv.step(policy.act(obs))
        if "episode" in infos:
            ep = infos["episode"]
            for k in np.flatnonzero(infos["_episode"]):
                finished.append({f: ep[f][k].item() for f in ep})
    finished = finished[:episodes]
    out = {"episodes": len(finished)}
    for f in MEAN_FIELDS:
        out[f] = _mean([float(e[f]) for e in finished])
    return out


@pytest.mark.parametrize("algo", ["hmca", "mappo"])
@pytest.mark.parametrize("copies", [1, 3])
def test_load_policy_matches_uavirs_eval(cli, checkpoints, algo, copies):
    """The loaded policy in a Python VecEnv loop reproduces `uavirs eval` to the last bit
    (batch 1 and batch 3 take different inference paths in Rust; both are covered)."""
    run = checkpoints[algo]
    policy = uavirs.load_policy(run)
    assert policy.algorithm == algo
    episodes, seed = 2 * copies, 7
    rust = json.loads(
        cli("eval", "--checkpoint", run, "--episodes", episodes, "--seed", seed, "--envs",
            copies, "--sll-budget", "fast", "--json").stdout
    )
    assert rust["algo"] == policy.algorithm
    assert rust["policy_version"] == policy.version
    assert policy.version > 0, "the tiny run should have updated the networks"
    ours = _eval_in_python(policy, copies, episodes, seed)
    assert ours["episodes"] == rust["episodes"]
    for f in MEAN_FIELDS:
        assert ours[f] == rust[f], f


def test_policy_layouts_agree(checkpoints, tiny_config):
    policy = uavirs.load_policy(checkpoints["hmca"] / "checkpoint")
    assert str(policy.directory).endswith("checkpoint")
    venv = uavirs.VecEnv(3, tiny_config, seed=2)
    obs = venv.observe()
    batched = policy.act(obs)
    assert batched.shape == (3, 4, venv.action_dim) and batched.dtype == np.float32
    assert np.array_equal(batched, policy.act(venv.state()))
    assert np.all(np.abs(batched) <= 1)
    # Batch 1 in its three spellings: dict, [D] and [1, D].
    penv = uavirs.parallel_env(policy.config)
    pobs, _ = penv.reset(seed=1)
    as_dict = policy.act(pobs)
    single = policy.act(pobs["uav_0"])
    assert single.shape == (4, venv.action_dim)
    for m, a in enumerate(penv.agents):
        assert np.array_equal(as_dict[a], single[m])
    assert np.array_equal(policy.act(pobs["uav_0"][None, :])[0], single)
    # Batch-1 and batched inference agree to rounding (not bit for bit, by design).
    assert np.allclose(policy.act(obs[:1])[0], policy.act(obs)[0], atol=1e-5)
    # Exploration samples, and is reproducible after seeding.
    policy.seed(5)
    x = policy.act(obs, deterministic=False)
    policy.seed(5)
    assert np.array_equal(x, policy.act(obs, deterministic=False))
    assert not np.array_equal(x, batched)


SNAPSHOT = {
    "uavs": [[10, 20, 80], [30, 60, 85], [70, 40, 90], [50, 50, 78]],
    "weights": [1.0, 0.8, 0.6, 1.0],
    "user": [150, 50, 0],
    "eavesdroppers": [[135, 35, 0], [160, 70, 0]],
    "irs_policy": {"csi_bits": 2},
    "moves": [{"from": [0, 0, 80], "to": [10.21, 0, 80], "prev_speed": 3.0}],
}


def test_physics_equals_the_cli(cli, tmp_path):
    text = json.dumps(SNAPSHOT)
    path = tmp_path / "snap.json"
    path.write_text(text)
    rust = json.loads(cli("physics", "--input", path).stdout)
    ours = uavirs.physics(SNAPSHOT)
    assert ours == rust
    assert uavirs.physics(text) == rust
    # numpy inputs are welcome.
    as_numpy = {**SNAPSHOT, "uavs": np.array(SNAPSHOT["uavs"], dtype=np.float64)}
    assert uavirs.physics(as_numpy) == rust


@pytest.mark.parametrize(
    "snapshot",
    [
        {"uavs": [], "user": [1, 2, 0]},
        {"uavs": [[1, 2]], "user": [1, 2, 0]},
        {"uavs": [[1, 2, 80]], "user": [1, 2, 0], "weights": [0]},
        {"uavs": [[1, 2, 80]], "user": [1, 2, 0], "irs_policy": "magic"},
        {"uavs": [[1, 2, 80]], "user": [1, 2, 0], "surprise": 1},
        {"user": [1, 2, 0]},
    ],
)
def test_physics_refuses_with_the_cli_message(cli, tmp_path, snapshot):
    text = json.dumps(snapshot)
    path = tmp_path / "bad.json"
    path.write_text(text)
    proc = cli("physics", "--input", path, check=False)
    assert proc.returncode == 2 and proc.stdout == ""
    with pytest.raises(ValueError) as err:
        uavirs.physics(snapshot)
    assert proc.stderr.strip() == f"uavirs physics: {err.value}"


def test_config_errors_match_the_cli(cli, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[scenario.uav]\ncount = 0\n")
    proc = cli("simulate", "--config", bad, check=False)
    assert proc.returncode != 0
    with pytest.raises(uavirs.ConfigError) as err:
        uavirs.load_config(bad)
    sentence = "invalid scenario config: uav.count (N_M) must be at least 1"
    assert sentence in proc.stderr and sentence in str(err.value)
    with pytest.raises(uavirs.ConfigError, match=r"uav\.count \(N_M\) must be at least 1"):
        uavirs.parallel_env({"uav": {"count": 0}})
    # The default config is the CLI's.
    default_toml = tmp_path / "default.toml"
    default_toml.write_text(cli("config").stdout)
    assert uavirs.load_config(default_toml) == uavirs.default_config()
