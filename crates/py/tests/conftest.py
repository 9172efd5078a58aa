"""Shared fixtures: the release `uavirs` binary, a tiny scenario and tiny trained checkpoints.

The tests compare the Python bindings against the command-line program, so they need
`target/release/uavirs` (or the binary named by `UAVIRS_BIN`); without it they fail, they do
not skip.
"""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import pytest

import uavirs

REPO = Path(__file__).resolve().parents[3]

#: A small scenario (4 UAVs, 25 slots) and network, so that training and evaluation take
#: seconds. The fast SLL budget is the default for the reward.
TINY = {
    "scenario": {"uav": {"count": 4}, "episode": {"slots": 25}},
    "train": {
        "hidden": 16,
        "batch": 16,
        "attention_dim": 8,
        "learning_starts": 20,
        "replay_capacity": 2000,
        "publish_every": 5,
        "checkpoint_every": 0,
        "mappo_rollout": 25,
        "mappo_minibatch": 25,
        "mappo_epochs": 2,
    },
}


def _binary() -> Path:
    path = Path(os.environ.get("UAVIRS_BIN", REPO / "target" / "release" / "uavirs"))
    if not path.is_file():
        pytest.fail(
            f"{path} not found: build it first (cargo build --release -p uavirs-cli) "
            "or point UAVIRS_BIN at it"
        )
    return path


@pytest.fixture(scope="session")
def cli():
    """Run `uavirs ARGS...`; returns the CompletedProcess (text mode)."""
    binary = _binary()

    def run(*args: str, check: bool = True, stdin: str | None = None) -> subprocess.CompletedProcess:
        proc = subprocess.run(
            [str(binary), *map(str, args)],
            input=stdin,
            capture_output=True,
            text=True,
            timeout=600,
            env={**os.environ, "RUST_LOG": "warn"},
        )
        if check and proc.returncode != 0:
            raise AssertionError(
                f"uavirs {' '.join(map(str, args))} failed ({proc.returncode}):\n{proc.stderr}"
            )
        return proc

    return run


@pytest.fixture(scope="session")
def tiny_config() -> dict:
    return uavirs.load_config(TINY)


@pytest.fixture(scope="session")
def tiny_toml(tmp_path_factory, tiny_config) -> Path:
    path = tmp_path_factory.mktemp("config") / "tiny.toml"
    path.write_text(uavirs.config_to_toml(tiny_config))
    return path


@pytest.fixture(scope="session")
def checkpoints(tmp_path_factory, cli, tiny_toml) -> dict[str, Path]:
    """Run directories of `uavirs train` at a tiny budget: hmca and mappo (2 episodes)."""
    root = tmp_path_factory.mktemp("runs")
    runs = {}
    for algo in ("hmca", "mappo"):
        out = root / algo
        cli("train", "--algo", algo, "--config", tiny_toml, "--episodes", "2", "--seed", "3",
            "--out", out, "--quiet")
        assert (out / "checkpoint" / "config.toml").is_file()
        runs[algo] = out
    return runs


def json_lines(text: str) -> list[dict]:
    return [json.loads(line) for line in text.splitlines() if line.strip()]
