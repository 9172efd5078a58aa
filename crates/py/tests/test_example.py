"""The example script runs end to end: random, heuristic and a trained checkpoint."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "swarm.py"


def test_example_runs(tmp_path, checkpoints):
    out = tmp_path / "episode.png"
    proc = subprocess.run(
        [sys.executable, str(EXAMPLE), "--checkpoint", str(checkpoints["hmca"]), "--out", str(out)],
        capture_output=True, text=True, timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert lines[0].split()[0] == "policy"
    assert [line.split()[0] for line in lines[1:4]] == ["random", "heuristic", "hmca"]
    assert out.read_bytes().startswith(b"\x89PNG\r\n\x1a\n")


@pytest.mark.parametrize("mapping", ["cartesian", "polar", "speed_heading"])
def test_heuristic_keeps_off_the_walls(mapping):
    """The heuristic of the example never touches the box (3 m margin), radiates fully and
    heads for the IRS, under every action mapping."""
    sys.path.insert(0, str(EXAMPLE.parent))
    try:
        import swarm
    finally:
        sys.path.pop(0)
    import uavirs

    env = uavirs.parallel_env(uav__action_mapping=mapping)
    act = swarm.heuristic_policy(env)
    obs, _ = env.reset(seed=2)
    irs = np.array(env.config["scenario"]["irs"]["position"][:2])
    start = np.linalg.norm(env.positions()["uavs"][:, :2] - irs, axis=1)
    while env.agents:
        actions = act(obs)
        assert all(a[0] == 1.0 and a[3] == 0.0 for a in actions.values())
        obs, _, _, _, infos = env.step(actions)
        assert infos["uav_0"]["boundary_violations"] == 0
        box = env.positions()["uavs"][:, :2]
        assert (box >= 3 - 1e-3).all() and (box <= 97 + 1e-3).all()
    end = np.linalg.norm(box - irs, axis=1)
    assert (end <= start + 1e-3).all() and end.max() < 55
