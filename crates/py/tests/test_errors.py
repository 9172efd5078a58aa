"""Bad input raises clear Python exceptions (and never takes the interpreter down)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

import uavirs


@pytest.fixture
def env():
    e = uavirs.parallel_env(uav__count=3)
    e.reset(seed=0)
    return e


def _ok(n=3):
    # Five action values per agent under the default speed-heading mapping.
    return {f"uav_{m}": np.zeros(5, np.float32) for m in range(n)}


def test_wrong_action_shapes(env):
    bad = _ok()
    bad["uav_1"] = np.zeros(3)
    with pytest.raises(ValueError, match=r"action of uav_1 has shape \(3,\), expected \(5,\)"):
        env.step(bad)
    bad["uav_1"] = np.zeros((1, 5))
    with pytest.raises(ValueError, match=r"shape \(1, 5\)"):
        env.step(bad)
    with pytest.raises(ValueError, match=r"actions has shape \(2, 5\), expected \(3, 5\)"):
        env.step(np.zeros((2, 5)))
    bad["uav_1"] = "fast"
    with pytest.raises(TypeError, match="action of uav_1 must be an array of numbers"):
        env.step(bad)
    # Nothing was stepped by the refused calls.
    _, _, _, _, infos = env.step(_ok())
    assert infos["uav_0"]["slot"] == 1


def test_non_finite_actions(env):
    bad = _ok()
    bad["uav_2"] = np.array([0, 0, np.nan, 0, 0], np.float32)
    with pytest.raises(ValueError, match=r"\[2, 2\] \(h_2 \(horizontal\) of uav_2\) is NaN"):
        env.step(bad)
    bad["uav_2"] = [0, np.inf, 0, 0, 0]
    with pytest.raises(ValueError, match="inf"):
        env.step(bad)
    venv = uavirs.VecEnv(2, uav__count=3)
    acts = np.zeros((2, 3, 5))
    acts[1, 0, 3] = np.nan
    with pytest.raises(ValueError, match=r"\[1, 0, 3\] \(l \(climb\) of uav_0\)"):
        venv.step(acts)
    with pytest.raises(ValueError, match=r"actions has shape \(2, 3\), expected \(2, 3, 5\)"):
        venv.step(np.zeros((2, 3)))
    with pytest.raises(TypeError):
        venv.step(None)


def test_unknown_and_missing_agents(env):
    bad = _ok()
    bad["uav_7"] = np.zeros(5)
    with pytest.raises(ValueError, match=r"unknown agent 'uav_7' in actions \(agents are uav_0 \.\.\. uav_2\)"):
        env.step(bad)
    with pytest.raises(ValueError, match="unknown agent 42"):
        env.step({**_ok(), 42: np.zeros(5)})
    missing = _ok()
    del missing["uav_0"]
    with pytest.raises(ValueError, match="no action for agent uav_0"):
        env.step(missing)
    with pytest.raises(KeyError):
        env.observation_space("uav_9")


@pytest.mark.parametrize(
    "config, exc, message",
    [
        ({"uav": {"count": 0}}, uavirs.ConfigError, r"uav\.count \(N_M\) must be at least 1"),
        ({"uav": {"bogus": 1}}, uavirs.ConfigError, r"uav.*unknown field `bogus`"),
        ({"scenario": {"radio": {"carrier_hz": "high"}}}, uavirs.ConfigError,
         r"scenario\.radio\.carrier_hz: invalid type: string"),
        ({"radio": {"carrier_hz": float("nan")}}, uavirs.ConfigError,
         r"radio\.carrier_hz must be a finite number"),
        ({"ground": {"kappa": 2.0}}, uavirs.ConfigError, r"ground\.kappa must lie in \[0, 1\]"),
        ({"train": {"gamma": 2.0}}, uavirs.ConfigError, "gamma and tau must lie in"),
        ({"sll": {"reward_budget": "slow"}}, uavirs.ConfigError, "unknown variant `slow`"),
        (3.5, TypeError, "config must be None, a dict or the path"),
        ("/nonexistent/run.toml", FileNotFoundError, "cannot read config"),
    ],
)
def test_bad_configs(config, exc, message):
    with pytest.raises(exc, match=message):
        uavirs.parallel_env(config)
    with pytest.raises(exc, match=message):
        uavirs.VecEnv(2, config)


def test_bad_overrides_and_toml(tmp_path):
    with pytest.raises(uavirs.ConfigError, match="unknown override 'wings'"):
        uavirs.load_config(wings=4)
    with pytest.raises(uavirs.ConfigError, match="unknown field `wings`"):
        uavirs.load_config(uav__wings=4)
    with pytest.raises(uavirs.ConfigError, match=r"scenario\.uav\.count is not a table"):
        uavirs.load_config(uav__count__x=1)
    assert uavirs.load_config(uav__count=5)["scenario"]["uav"]["count"] == 5
    assert uavirs.load_config(episode={"slots": 9})["scenario"]["episode"] == {"slots": 9, "dt": 1.0}
    broken = tmp_path / "broken.toml"
    broken.write_text("[uav\ncount = ")
    with pytest.raises(uavirs.ConfigError, match="cannot parse TOML"):
        uavirs.load_config(broken)
    unknown = tmp_path / "unknown.toml"
    unknown.write_text("[uav]\nwings = 4\n")
    with pytest.raises(uavirs.ConfigError, match="unknown field `wings`"):
        uavirs.load_config(unknown)


def test_bad_constructor_arguments_and_seeds():
    with pytest.raises(ValueError, match="num_envs"):
        uavirs.VecEnv(0)
    with pytest.raises(ValueError, match="threads"):
        uavirs.VecEnv(2, threads=0)
    env = uavirs.parallel_env()
    with pytest.raises(ValueError, match="seed must lie in"):
        env.reset(seed=-1)
    with pytest.raises(TypeError, match="seed must be an integer"):
        env.reset(seed=1.5)
    with pytest.raises(ValueError, match="render_mode"):
        uavirs.parallel_env(render_mode="human")


def test_bad_policies_and_snapshots(tmp_path, checkpoints):
    with pytest.raises(FileNotFoundError, match="no checkpoint at"):
        uavirs.load_policy(tmp_path / "nothing")
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "config.toml").write_text("[train]\nalgo = 'hmca'\n")
    with pytest.raises(FileNotFoundError, match="incomplete"):
        uavirs.load_policy(broken)
    (broken / "config.toml").write_text("[train]\nalgo = 'chess'\n")
    with pytest.raises(uavirs.ConfigError, match="unknown variant `chess`"):
        uavirs.load_policy(broken)
    policy = uavirs.load_policy(checkpoints["hmca"])
    with pytest.raises(ValueError, match=r"observations have shape \(2, 5\), expected \(n, 16\)"):
        policy.act(np.zeros((2, 5)))
    obs = np.zeros((2, 16), np.float32)
    obs[1, 3] = np.nan
    with pytest.raises(ValueError, match=r"observation value \[1, 3\] is NaN"):
        policy.act(obs)
    with pytest.raises(ValueError, match="unknown agent 'uav_9'"):
        policy.act({"uav_9": np.zeros(16)})
    with pytest.raises(ValueError, match="invalid input"):
        uavirs.physics({"uavs": [[1, 2, float("nan")]], "user": [1, 2, 0]})
    with pytest.raises(TypeError):
        uavirs.physics(42)
    with pytest.raises(ValueError, match="not a valid snapshot"):
        uavirs.physics("{not json")


def test_the_interpreter_survives_a_barrage():
    """Everything above in a fresh interpreter that must exit normally afterwards."""
    code = r"""
import numpy as np, uavirs
env = uavirs.parallel_env(uav__count=2); env.reset(seed=0)
for bad in [None, 1, "x", {}, {"uav_0": None}, {"uav_0": [1, 2, 3, 4], "uav_1": [np.nan] * 4},
            np.zeros((2, 4, 1)), {"uav_0": np.zeros(5), "uav_1": np.zeros(5), "uav_2": 0}]:
    try:
        env.step(bad)
    except (ValueError, TypeError):
        pass
    else:
        raise SystemExit(f"accepted {bad!r}")
for bad in [{"uavs": 1}, {"uavs": [[0, 0, 80]], "user": "here"}, "[]", "null"]:
    try:
        uavirs.physics(bad)
    except (ValueError, TypeError):
        pass
    else:
        raise SystemExit(f"physics accepted {bad!r}")
print("alive")
"""
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "alive"
