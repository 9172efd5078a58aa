"""The loop a uavirs user writes, training nothing.

* a random swarm and a hand-written heuristic (full weight, fly towards the IRS bearing at
  about 10 m/s, keep 3 m from the walls) through the PettingZoo ``parallel_env``;
* a trained swarm loaded from a run directory with ``load_policy`` (``--checkpoint``; make a
  tiny one with ``target/release/uavirs train --algo hmca --episodes 2 --out runs/tiny``);
* a plot of one episode per policy: the swarm's tracks seen from above and the secrecy rate
  slot by slot (matplotlib if installed, else the last frame of ``env.render()`` as PNG).

    python crates/py/examples/swarm.py [--checkpoint RUN_DIR] [--out episode.png] [--seed 0]
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable

import numpy as np

import uavirs

Actions = dict[str, np.ndarray]


def random_policy(env: uavirs.UavIrsParallelEnv) -> Callable[[Actions], Actions]:
    """Uniform actions from each agent's (seeded) action space."""
    return lambda obs: {a: env.action_space(a).sample() for a in env.agents}


def heuristic_policy(env: uavirs.UavIrsParallelEnv, speed: float = 10.0, margin: float = 3.0):
    """Full weight, head for the IRS at ``speed`` m/s, never closer than ``margin`` m to a wall.

    Actions are normalised: I = 1 is full weight and l = 0 holds the altitude; the horizontal
    pair is the heading's direction and a fifth value the speed under the default
    speed-heading action mapping, the velocity over v_max, (v_x, v_y) / v_max, under the
    Cartesian one, and (speed, heading) mapped from [0, v_max] and [0, 2 pi) under the polar one.
    """
    scenario = env.config["scenario"]
    box, dt = scenario["uav"], scenario["episode"]["dt"]
    mapping = box.get("action_mapping", "speed_heading")
    irs = np.asarray(scenario["irs"]["position"][:2])
    lo, hi = box["area_min"] + margin, box["area_max"] - margin

    def act(obs: Actions) -> Actions:
        uavs = uavirs.positions_from_state(next(iter(obs.values())), scenario)["uavs"]
        out = {}
        for m, agent in enumerate(env.agents):
            p = uavs[m, :2]
            bearing = irs - p
            step = speed * dt * bearing / max(np.linalg.norm(bearing), 1e-9)
            velocity = (np.clip(p + step, lo, hi) - p) / dt  # stop short of the walls
            v = float(np.linalg.norm(velocity))
            heading = math.atan2(velocity[1], velocity[0]) % (2 * math.pi) if v > 0 else 0.0
            if mapping == "polar":
                action = [1.0, 2 * v / box["v_max"] - 1, heading / math.pi - 1, 0.0]
            elif mapping == "speed_heading":
                action = [1.0, math.cos(heading), math.sin(heading), 0.0, 2 * v / box["v_max"] - 1]
            else:
                action = [1.0, *(velocity / box["v_max"]), 0.0]
            out[agent] = np.array(action, dtype=np.float32)
        return out

    return act


def trained_policy(policy: uavirs.Policy) -> Callable[[Actions], Actions]:
    """The deterministic actions of a checkpoint (what ``uavirs eval`` runs)."""
    return lambda obs: policy.act(obs, deterministic=True)


def run_episode(env: uavirs.UavIrsParallelEnv, act, seed: int) -> dict:
    """One episode; returns the per-slot metrics, the UAV tracks and the episode's figures."""
    obs, _ = env.reset(seed=seed)
    for i, a in enumerate(env.possible_agents):
        env.action_space(a).seed(seed + i)
    tracks = [env.positions()["uavs"]]
    secrecy, rewards = [], []
    episode = None
    while env.agents:
        obs, rew, _, _, infos = env.step(act(obs))
        tracks.append(env.positions()["uavs"])
        info = infos["uav_0"]
        secrecy.append(info["secrecy_rate"])
        rewards.append(info["mean_reward"])
        episode = info.get("episode", episode)
    return {
        "tracks": np.stack(tracks),  # [T + 1, N, 3]
        "secrecy": np.array(secrecy),
        "rewards": np.array(rewards),
        "episode": episode,
        "frame": env.render(),
    }


def plot(results: dict[str, dict], scenario: dict, out: str) -> str:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        name, last = next(reversed(results.items()))
        uavirs.write_png(out, last["frame"])
        return f"matplotlib is not installed: wrote the last frame of the {name} episode instead"
    fig, (top, rate) = plt.subplots(1, 2, figsize=(12, 4.8))
    u, g = scenario["uav"], scenario["ground"]
    top.add_patch(plt.Rectangle((u["area_min"],) * 2, u["area_max"] - u["area_min"],
                                u["area_max"] - u["area_min"], fc="#e4ecf8", ec="#7896c8"))
    top.add_patch(plt.Rectangle((g["x_min"], g["y_min"]), g["x_max"] - g["x_min"],
                                g["y_max"] - g["y_min"], fc="#e2f1de", ec="#82af78"))
    irs = scenario["irs"]["position"]
    top.plot([irs[0]], [irs[1]], "ks", label="IRS")
    for (name, r), colour in zip(results.items(), ["tab:gray", "tab:blue", "tab:orange"]):
        tr = r["tracks"]
        for m in range(tr.shape[1]):
            top.plot(tr[:, m, 0], tr[:, m, 1], color=colour, lw=1, label=name if m == 0 else None)
        top.plot(tr[-1, :, 0], tr[-1, :, 1], "o", color=colour, ms=3)
        rate.plot(np.arange(1, len(r["secrecy"]) + 1), r["secrecy"] / 1e6, color=colour, label=name)
    top.set_aspect("equal")
    top.set_xlabel("x (m)")
    top.set_ylabel("y (m)")
    top.set_title("UAV tracks (top view)")
    top.legend(loc="lower left", fontsize=8)
    rate.set_xlabel("slot")
    rate.set_ylabel("secrecy rate (Mbit/s)")
    rate.set_title("secrecy rate per slot")
    rate.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    return f"wrote {out}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--checkpoint", help="a run directory or checkpoint to load with load_policy")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="episode.png", help="where to save the plot")
    args = ap.parse_args()

    policy = uavirs.load_policy(args.checkpoint) if args.checkpoint else None
    # A trained policy only fits the scenario it was trained on: use its config then.
    env = uavirs.parallel_env(policy.config if policy else None, render_mode="rgb_array")
    policies = {"random": random_policy(env), "heuristic": heuristic_policy(env)}
    if policy:
        policies[f"{policy.algorithm} v{policy.version}"] = trained_policy(policy)
    else:
        print("(no --checkpoint given: skipping the trained swarm)")

    results = {name: run_episode(env, act, args.seed) for name, act in policies.items()}
    print(f"{'policy':<14} {'secrecy Mbit/s':>14} {'max SLL dB':>10} {'energy kJ':>10} "
          f"{'violations':>10} {'reward/slot':>11}")
    for name, r in results.items():
        e = r["episode"]
        print(f"{name:<14} {e['secrecy_rate'] / 1e6:>14.3f} {e['max_sll_db']:>10.2f} "
              f"{e['energy_j'] / 1e3:>10.1f} {e['violations']:>10d} {e['mean_reward']:>11.3f}")
    print(plot(results, env.config["scenario"], args.out))


if __name__ == "__main__":
    main()
