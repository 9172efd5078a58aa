#!/usr/bin/env python3
"""Is there a signal for evolution strategies to climb? (docs/notes/learning.md, round 13)

For each (β, σ) one generation of `uavirs train --algo es` is flown: `pairs` antithetic
pairs θ ± σε around the initial actors (under residual control, the heuristic itself), each
member on the same `episodes` episodes. From metrics.jsonl (members in order +0, −0, +1, …,
each member's episodes in a row) the pair differences d = f(θ + σε) − f(θ − σε) are taken
on the first and on the second half of the episodes separately. Their correlation over the
pairs says whether d is the direction's effect (near 1) or noise (near 0 or below).

Usage: es_signal.py BASE_CONFIG.toml [UAVIRS_BINARY]  (BASE_CONFIG: an `algo = "es"` run
config with a [train.es] table, e.g. any es run's config.toml of the round-13 ablation)
"""
import json, re, statistics as st, subprocess, sys, tempfile, os

base = open(sys.argv[1]).read()
uavirs = sys.argv[2] if len(sys.argv) > 2 else "uavirs"


def setting(text, key, value):
    return re.sub(rf"^{key} = .*$", f"{key} = {value}", text, flags=re.M)


def probe(beta, sigma, hidden=16, pairs=16, episodes=4, seed=0):
    c = re.sub(r"residual_scale = .*", f"residual_scale = {beta}", base)
    for key, value in [("hidden", hidden), ("sigma", sigma), ("pairs", pairs),
                       ("episodes_per_member", episodes), ("episodes", 2 * pairs * episodes),
                       ("seed", seed)]:
        c = setting(c, key, value)
    with tempfile.TemporaryDirectory() as tmp:
        cfg = os.path.join(tmp, "probe.toml")
        open(cfg, "w").write(c)
        out = os.path.join(tmp, "run")
        subprocess.run([uavirs, "train", "--config", cfg, "--out", out, "--quiet"],
                       capture_output=True, check=True)
        r = [json.loads(l)["mean_reward"] for l in open(os.path.join(out, "metrics.jsonl"))]
    m = [r[i * episodes:(i + 1) * episodes] for i in range(2 * pairs)]
    h = episodes // 2
    d1 = [st.mean(m[2 * i][:h]) - st.mean(m[2 * i + 1][:h]) for i in range(pairs)]
    d2 = [st.mean(m[2 * i][h:]) - st.mean(m[2 * i + 1][h:]) for i in range(pairs)]
    return st.correlation(d1, d2), st.mean(map(abs, d1 + d2))


print("beta  sigma    corr(d first half, d second half)  mean |d| (reward per agent-slot)")
for beta in [0.0, 0.1, 0.25, 1.0]:
    for sigma in [1e-4, 1e-3, 0.02, 0.05, 0.1]:
        corr, size = probe(beta, sigma)
        print(f"{beta:<5} {sigma:<8} {corr:+.2f}                               {size:.4f}",
              flush=True)
