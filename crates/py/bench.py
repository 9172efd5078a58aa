"""Speed of the Python bindings against the Rust `uavirs bench env` (release builds).

    python crates/py/bench.py [--uavirs target/release/uavirs] [--json]

1. VecEnv, 64 copies, N_M = 8, fast SLL budget, 1 thread: copy-steps/s from Python against
   `uavirs bench env --envs 64` (same scenario, same uniform random actions, same seed).
2. parallel_env, one copy, from a Python loop: steps/s with the action dict built in the loop
   from a pre-drawn array, and with `action_space(agent).sample()` for every agent.

Runs are interleaved and repeated; the best of each is reported (other work on the machine
only ever slows a run down).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import time
from pathlib import Path

import numpy as np

import uavirs

REPO = Path(__file__).resolve().parents[2]


def rust_bench_env(binary: str, envs: int, steps: int) -> float:
    out = subprocess.run(
        [binary, "bench", "env", "--envs", str(envs), "--steps", str(steps), "--json"],
        capture_output=True, text=True, check=True,
    ).stdout
    return json.loads(out)["steps_per_second"]


def python_vecenv(envs: int, steps: int) -> float:
    # As `bench env`: default scenario, seed 1, UniformActions(7), warm-up, then time.
    venv = uavirs.VecEnv(envs, seed=1, threads=1)
    acts = uavirs.UniformActions(7)
    shape = (envs, venv.num_agents, venv.action_dim)
    for _ in range(min(steps, 200) // 10):
        venv.step(acts.sample(shape))
    t0 = time.perf_counter()
    for _ in range(steps):
        venv.step(acts.sample(shape))
    return steps * envs / (time.perf_counter() - t0)


def python_parallel(steps: int, sample: bool) -> float:
    env = uavirs.parallel_env()
    obs, _ = env.reset(seed=1)
    agents = env.possible_agents
    spaces = [env.action_space(a) for a in agents]
    pre = uavirs.UniformActions(7).sample((steps, len(agents), spaces[0].shape[0]))
    t0 = time.perf_counter()
    for t in range(steps):
        if not env.agents:
            env.reset()
        if sample:
            actions = {a: s.sample() for a, s in zip(agents, spaces)}
        else:
            row = pre[t]
            actions = {a: row[m] for m, a in enumerate(agents)}
        obs, rew, term, trunc, infos = env.step(actions)
    return steps / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--uavirs", default=str(REPO / "target" / "release" / "uavirs"))
    ap.add_argument("--envs", type=int, default=64)
    ap.add_argument("--vec-steps", type=int, default=100)
    ap.add_argument("--steps", type=int, default=5000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()

    rust, vec, par, par_sample = [], [], [], []
    for _ in range(args.repeats):
        rust.append(rust_bench_env(args.uavirs, args.envs, args.vec_steps))
        vec.append(python_vecenv(args.envs, args.vec_steps))
        par.append(python_parallel(args.steps, sample=False))
        par_sample.append(python_parallel(args.steps, sample=True))
    report = {
        "rust_bench_env_steps_per_s": max(rust),
        "python_vecenv_steps_per_s": max(vec),
        "vecenv_ratio": max(vec) / max(rust),
        "parallel_env_steps_per_s": max(par),
        "parallel_env_sampled_steps_per_s": max(par_sample),
        "envs": args.envs,
        "runs": {"rust": rust, "vecenv": vec, "parallel": par, "parallel_sampled": par_sample},
    }
    if args.json:
        print(json.dumps(report))
    else:
        print(f"VecEnv {args.envs} copies: Python {max(vec):.0f} copy-steps/s, Rust bench env "
              f"{max(rust):.0f} ({100 * report['vecenv_ratio']:.0f} %)")
        print(f"parallel_env: {max(par):.0f} steps/s (actions from an array), "
              f"{max(par_sample):.0f} steps/s (action_space.sample() per agent)")


if __name__ == "__main__":
    main()
