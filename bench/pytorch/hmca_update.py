#!/usr/bin/env python3
"""One HMCA learner update in PyTorch (CPU), the work of `uavirs bench update --algo hmca`.

The same update as the Rust fused engine (crates/rl/src/fused/mod.rs), at the same sizes
(`uavirs bench update` defaults: 8 agents, state 3*8 + 2 + 2 = 28, action 5 under the default
speed-heading mapping, hidden 256, d_k = 64, batch 256, twin critics), in eager PyTorch:

1. sample 256 rows of a 1024-row random replay (as the learner's `update()` does);
2. TD target: target actors draw a' ~ pi'(.|s') (reparameterised tanh-Gaussian), target twin
   attention critics give min_j Q'_j(s', a'), y = r + gamma (min_j Q'_j - alpha log pi');
3. critic step: L_Q = sum_twins sum_agents mean_batch (Q - y)^2, backward to every critic
   weight, Adam;
4. policy step through the updated critic (weights held fixed): own fresh action a~_m (feeds
   e_m and the query), replayed others (keys, values), L_pi = sum_m mean_b (alpha log pi_m -
   min_j Q_j,m), backward to the actor weights only, Adam;
5. Polyak averaging of both target sets (tau = 0.005). alpha = 0.01 is fixed (the default
   `auto_alpha = false`), so there is no temperature step.

Per-agent weights are stacked as [copies, in, out] and every layer is one torch.bmm/baddbmm
over all copies. The critic's first layer and f1 are stored split by input rows (g.w as
[state rows | action rows], f1.w as [e rows | x rows]): the same GEMMs as the Rust engine (it
also multiplies the two row blocks separately), and the policy step's backward reaches the
action rows only, as the engine's `backward_to_own` does.

`--precision bf16-autocast` wraps each forward pass in torch.autocast("cpu", bfloat16);
backward follows autocast's dtypes, Adam and Polyak stay fp32 on fp32 master weights.
`--check` runs numerical sanity checks instead of timing.
"""

import argparse
import ctypes
import json
import math
import os
import platform
import statistics
import sys
import time
from contextlib import nullcontext

import torch
import torch.nn.functional as F

HALF_LOG_2PI = 0.5 * math.log(2.0 * math.pi)
LN_2_X2 = 2.0 * math.log(2.0)
LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0


class Sizes:
    def __init__(self, agents, state, action, hidden, att, twins, batch):
        self.agents, self.state, self.action = agents, state, action
        self.hidden, self.att, self.twins, self.batch = hidden, att, twins, batch

    @property
    def copies(self):
        return self.twins * self.agents


# ---------------------------------------------------------------- parameters (PyTorch init)


def _uniform(shape, fan_in, gen):
    bound = 1.0 / math.sqrt(fan_in)
    return ((torch.rand(shape, generator=gen) * 2.0 - 1.0) * bound).requires_grad_()


def actor_params(z, gen):
    """Tensors of `TanhActorArch::shapes()` (stochastic head: mean and raw log sigma)."""
    A, S, H, O = z.agents, z.state, z.hidden, 2 * z.action
    return {
        "actor.l1.w": _uniform((A, S, H), S, gen),
        "actor.l1.b": _uniform((A, 1, H), S, gen),
        "actor.l2.w": _uniform((A, H, H), H, gen),
        "actor.l2.b": _uniform((A, 1, H), H, gen),
        "actor.out.w": _uniform((A, H, O), H, gen),
        "actor.out.b": _uniform((A, 1, O), H, gen),
    }


def critic_params(z, gen):
    """Tensors of `AttentionCriticArch::shapes()` (keys/values from actions), with g.w and f1.w
    split by input rows (same values, same GEMMs)."""
    N, T, S, D, H, K = z.copies, z.twins, z.state, z.action, z.hidden, z.att
    return {
        "critic.g.w_s": _uniform((N, S, H), S + D, gen),
        "critic.g.w_a": _uniform((N, D, H), S + D, gen),
        "critic.g.b": _uniform((N, 1, H), S + D, gen),
        "critic.wq": _uniform((T, H, K), H, gen),
        "critic.wk": _uniform((T, D, K), D, gen),
        "critic.wv": _uniform((T, D, K), D, gen),
        "critic.f1.w_e": _uniform((N, H, H), H + K, gen),
        "critic.f1.w_x": _uniform((N, K, H), H + K, gen),
        "critic.f1.b": _uniform((N, 1, H), H + K, gen),
        "critic.f2.w": _uniform((N, H, 1), H, gen),
        "critic.f2.b": _uniform((N, 1, 1), H, gen),
    }


def target_copy(params):
    return {k: v.detach().clone() for k, v in params.items()}


# ---------------------------------------------------------------- FLOP count (crates/rl/src/bench.rs)


def forward_flops(params, b, agents):
    """2 x multiply-adds of one forward pass: [copies, in, out] weights see b rows per copy;
    the attention's W_q, W_k, W_v ([twins, in, out]) see agents x b rows per twin."""
    total = 0
    for name, t in params.items():
        if t.dim() != 3 or name.endswith(".b"):
            continue
        rows = agents * b if name.split(".")[-1] in ("wq", "wk", "wv") else b
        c, i, o = t.shape
        total += 2 * c * rows * i * o
    return total


def update_flops(z, actor, critic):
    """4 F_actor + 6 F_critic, F_critic with the q.k and w.v products (`bench::update_flops`)."""
    fa = forward_flops(actor, z.batch, z.agents)
    fc = forward_flops(critic, z.batch, z.agents) + 2 * 2 * z.twins * z.batch * z.agents**2 * z.att
    return fa, fc, 4 * fa + 6 * fc


# ---------------------------------------------------------------- networks


def actor_forward(p, obs, eps, z):
    """All actors on obs [B, S] with noise eps [A, B, D]: actions tanh(u) [A, B, D], log pi [A, B]."""
    A, B, S, D = z.agents, obs.shape[0], z.state, z.action
    x = obs.unsqueeze(0).expand(A, B, S)
    h = torch.baddbmm(p["actor.l1.b"], x, p["actor.l1.w"]).relu_()
    h = torch.baddbmm(p["actor.l2.b"], h, p["actor.l2.w"]).relu_()
    out = torch.baddbmm(p["actor.out.b"], h, p["actor.out.w"]).float()
    mean, raw_log_std = out[..., :D], out[..., D:]
    log_std = raw_log_std.clamp(LOG_STD_MIN, LOG_STD_MAX)
    u = mean + log_std.exp() * eps
    normal = -0.5 * eps * eps - HALF_LOG_2PI - log_std
    # log(1 - tanh^2 u) = 2 (log 2 - u - softplus(-2u)), exact and finite for any u
    corr = LN_2_X2 - 2.0 * (u + F.softplus(-2.0 * u))
    return torch.tanh(u), (normal - corr).sum(-1)


def self_mask(z):
    m = torch.zeros(z.agents, z.agents)
    m.fill_diagonal_(float("-inf"))
    return m


def critic_forward(p, s, own, others, z, mask):
    """Q [twins, agents, B] of the twin attention critics (docs/model.md 8.3): e_m from (s, own_m),
    the query from e_m, keys and values from the `others` actions, x_m = sum_{n != m}
    softmax(q_m . k_n / sqrt(d_k)) v_n, Q_m = f2(ReLU(f1([e_m, x_m])))."""
    T, A, S, D, H, K = z.twins, z.agents, z.state, z.action, z.hidden, z.att
    N, B = T * A, s.shape[0]
    own_n = own.unsqueeze(0).expand(T, A, B, D).reshape(N, B, D)
    e = torch.baddbmm(p["critic.g.b"], s.unsqueeze(0).expand(N, B, S), p["critic.g.w_s"])
    e = torch.baddbmm(e, own_n, p["critic.g.w_a"]).relu_()  # [N, B, H]
    # query of all agents of a twin in one GEMM: [A*B, H] x [H, K] per twin
    q = torch.bmm(e.view(T, A * B, H), p["critic.wq"]).view(T, A, B, K).transpose(1, 2)
    if A > 1:
        kv_in = others.transpose(0, 1).reshape(1, B * A, D).expand(T, B * A, D)
        k = torch.bmm(kv_in, p["critic.wk"]).view(T, B, A, K)
        v = torch.bmm(kv_in, p["critic.wv"]).view(T, B, A, K)
        scores = torch.matmul(q, k.transpose(-1, -2)) * (1.0 / math.sqrt(K)) + mask  # [T, B, A, A]
        x = torch.matmul(torch.softmax(scores, dim=-1), v)  # [T, B, A, K]
        x = x.transpose(1, 2).reshape(N, B, K)
    else:  # a lone agent attends to nobody: x = 0
        x = torch.zeros((N, B, K), dtype=e.dtype)
    h = torch.baddbmm(p["critic.f1.b"], e, p["critic.f1.w_e"])
    h = torch.baddbmm(h, x, p["critic.f1.w_x"]).relu_()
    qv = torch.baddbmm(p["critic.f2.b"], h, p["critic.f2.w"])  # [N, B, 1]
    return qv.view(T, A, B).float()


# ---------------------------------------------------------------- the learner


def make_adam(params, impl, lr):
    kw = dict(lr=lr, betas=(0.9, 0.999), eps=1e-8)
    if impl == "fused":
        return torch.optim.Adam(params, fused=True, **kw)
    if impl == "foreach":
        return torch.optim.Adam(params, foreach=True, **kw)
    return torch.optim.Adam(params, foreach=False, **kw)


def pick_adam(impl):
    if impl != "auto":
        return impl
    try:  # fused CPU Adam exists since torch 2.4
        torch.optim.Adam([torch.zeros(1, requires_grad=True)], fused=True)
        return "fused"
    except (RuntimeError, TypeError, ValueError):
        return "foreach"


class Learner:
    def __init__(self, z, precision, adam_impl, seed=0, gamma=0.95, tau=0.005, alpha=0.01, lr=3e-4):
        self.z, self.gamma, self.tau = z, gamma, tau
        self.gen = torch.Generator().manual_seed(seed)
        self.actor = actor_params(z, self.gen)
        self.critic = critic_params(z, self.gen)
        self.actor_t = target_copy(self.actor)
        self.critic_t = target_copy(self.critic)
        self.adam = pick_adam(adam_impl)
        self.actor_opt = make_adam(list(self.actor.values()), self.adam, lr)
        self.critic_opt = make_adam(list(self.critic.values()), self.adam, lr)
        self.alpha = torch.full((z.agents, 1), alpha)
        self.mask = self_mask(z)
        self.bf16 = precision == "bf16-autocast"
        # replay: 4 x batch random rows in [-1, 1], the transition layout's width
        # (s, actions, rewards, s', behaviour log pi and extras: 2S + A*D + 2A + 2)
        S, A, D = z.state, z.agents, z.action
        self.width = 2 * S + A * D + 2 * A + 2
        self.replay = torch.rand((4 * z.batch, self.width), generator=self.gen) * 2.0 - 1.0

    def autocast(self):
        return torch.autocast("cpu", dtype=torch.bfloat16) if self.bf16 else nullcontext()

    def sample(self):
        z = self.z
        S, A, D, B = z.state, z.agents, z.action, z.batch
        idx = torch.randint(0, self.replay.shape[0], (B,), generator=self.gen)
        rows = self.replay.index_select(0, idx)
        s = rows[:, :S].contiguous()
        a = rows[:, S : S + A * D].reshape(B, A, D).transpose(0, 1).contiguous()  # agent-major
        r = rows[:, S + A * D : S + A * D + A].t().contiguous()  # [A, B]
        s2 = rows[:, S + A * D + A : 2 * S + A * D + A].contiguous()
        return s, a, r, s2

    def update(self, batch=None, noise=None):
        z = self.z
        s, a, r, s2 = self.sample() if batch is None else batch
        if noise is None:
            eps_t = torch.randn((z.agents, z.batch, z.action), generator=self.gen)
            eps = torch.randn((z.agents, z.batch, z.action), generator=self.gen)
        else:
            eps_t, eps = noise
        inv_b = 1.0 / z.batch

        # 1. TD target from the target actors and target twin critics
        with torch.no_grad():
            with self.autocast():
                a2, logp2 = actor_forward(self.actor_t, s2, eps_t, z)
                q2 = critic_forward(self.critic_t, s2, a2, a2, z, self.mask)
            y = r + self.gamma * (torch.amin(q2, dim=0) - self.alpha * logp2)

        # 2. critic step
        with self.autocast():
            q = critic_forward(self.critic, s, a, a, z, self.mask)
        critic_loss = (q - y).square().sum() * inv_b
        self.critic_opt.zero_grad(set_to_none=True)
        critic_loss.backward()
        self.critic_opt.step()

        # 3. policy step through the updated critic, its weights held fixed
        critic_fixed = {k: v.detach() for k, v in self.critic.items()}
        with self.autocast():
            a_new, logp = actor_forward(self.actor, s, eps, z)
            qp = critic_forward(critic_fixed, s, a_new, a, z, self.mask)
        actor_loss = (self.alpha * logp - torch.amin(qp, dim=0)).sum() * inv_b
        self.actor_opt.zero_grad(set_to_none=True)
        actor_loss.backward()
        self.actor_opt.step()

        # 4. (alpha fixed) 5. Polyak averaging: target <- (1 - tau) target + tau source
        with torch.no_grad():
            torch._foreach_lerp_(list(self.critic_t.values()), list(self.critic.values()), self.tau)
            torch._foreach_lerp_(list(self.actor_t.values()), list(self.actor.values()), self.tau)
        return {
            "critic_loss": critic_loss.item(),
            "actor_loss": actor_loss.item(),
            "mean_q": q.detach().mean().item(),
            "mean_logp": logp.detach().mean().item(),
        }


# ---------------------------------------------------------------- checks


def run_checks(z, adam_impl):
    """Numerical sanity: finite losses, every weight and target moves, the attention never sees
    the own agent's `others` action, log pi equals torch.distributions', the policy step leaves
    the critic alone, critic loss falls on a fixed batch, bf16-autocast close to fp32."""
    ok = True

    def report(name, passed, detail=""):
        nonlocal ok
        ok &= bool(passed)
        print(f"{'ok  ' if passed else 'FAIL'} {name}{': ' + detail if detail else ''}")

    L = Learner(z, "fp32", adam_impl, seed=1)
    before = {k: v.detach().clone() for k, v in {**L.actor, **L.critic}.items()}
    before_t = {k: v.clone() for k, v in {**L.actor_t, **L.critic_t}.items()}
    batch = L.sample()
    g = torch.Generator().manual_seed(7)
    noise = tuple(torch.randn((z.agents, z.batch, z.action), generator=g) for _ in range(2))
    st = L.update(batch, noise)
    report("losses finite", all(math.isfinite(v) for v in st.values()), json.dumps(st))
    live = {**L.actor, **L.critic}
    unchanged = [k for k, v in live.items() if torch.equal(v.detach(), before[k])]
    report("every actor and critic tensor changed", not unchanged, ", ".join(unchanged))
    tgt = {**L.actor_t, **L.critic_t}
    unmoved = [k for k, v in tgt.items() if torch.equal(v, before_t[k])]
    report("every target tensor moved (Polyak)", not unmoved, ", ".join(unmoved))
    # Polyak step size: target - before = tau (live - before) for the first update
    k = "critic.f1.w_e"
    err = (tgt[k] - (before_t[k] + L.tau * (live[k].detach() - before_t[k]))).abs().max().item()
    report("Polyak is (1 - tau) target + tau source", err < 1e-6, f"max err {err:.2e}")
    finite = all(torch.isfinite(v).all() for v in {**live, **tgt}.values())
    report("all weights finite", finite)
    report("critic grads exist after the critic step", all(v.grad is not None for v in L.critic.values()))

    s, a, r, s2 = batch
    with torch.no_grad():
        q0 = critic_forward(L.critic, s, a, a, z, L.mask)
        a_alt = a.clone()
        a_alt[0] = torch.rand_like(a_alt[0]) * 2 - 1
        q1 = critic_forward(L.critic, s, a, a_alt, z, L.mask)
    same0 = torch.equal(q0[:, 0], q1[:, 0])
    moved = (q0[:, 1:] - q1[:, 1:]).abs().max().item()
    report("Q_m ignores others_m (self-masked attention)", same0 and moved > 0, f"others moved by {moved:.2e}")

    # log pi against torch.distributions (tanh-squashed diagonal Gaussian)
    with torch.no_grad():
        obs, eps = s, noise[1]
        act, logp = actor_forward(L.actor, obs, eps, z)
        xx = obs.unsqueeze(0).expand(z.agents, -1, -1)
        h = torch.baddbmm(L.actor["actor.l1.b"], xx, L.actor["actor.l1.w"]).relu_()
        h = torch.baddbmm(L.actor["actor.l2.b"], h, L.actor["actor.l2.w"]).relu_()
        out = torch.baddbmm(L.actor["actor.out.b"], h, L.actor["actor.out.w"]).double()
        mean, ls = out[..., : z.action], out[..., z.action :].clamp(LOG_STD_MIN, LOG_STD_MAX)
        dist = torch.distributions.TransformedDistribution(
            torch.distributions.Normal(mean, ls.exp()), [torch.distributions.TanhTransform()]
        )
        u = mean + ls.exp() * eps.double()
        ref = dist.base_dist.log_prob(u) - torch.distributions.TanhTransform().log_abs_det_jacobian(u, torch.tanh(u))
        err = (ref.sum(-1) - logp.double()).abs().max().item()
    report("log pi matches torch.distributions", err < 1e-3, f"max err {err:.2e}")

    # the policy step must not touch the critic: the critic's grads stay those of the critic step
    L2 = Learner(z, "fp32", adam_impl, seed=2)
    L2.update(batch, noise)
    gsnap = {k: v.grad.clone() for k, v in L2.critic.items()}
    critic_fixed = {k: v.detach() for k, v in L2.critic.items()}
    a_new, logp = actor_forward(L2.actor, s, noise[1], z)
    loss = (L2.alpha * logp - torch.amin(critic_forward(critic_fixed, s, a_new, a, z, L2.mask), 0)).sum()
    loss.backward()
    report(
        "policy backward reaches actors only",
        all(torch.equal(v.grad, gsnap[k]) for k, v in L2.critic.items())
        and all(v.grad is not None for v in L2.actor.values()),
    )

    # critic loss falls over a few updates on one fixed batch
    L3 = Learner(z, "fp32", adam_impl, seed=3)
    losses = [L3.update(batch, noise)["critic_loss"] for _ in range(8)]
    report("critic loss falls on a fixed batch", losses[-1] < losses[0], " ".join(f"{x:.4f}" for x in losses))

    # bf16-autocast against fp32 from the same weights, batch and noise
    Lf = Learner(z, "fp32", adam_impl, seed=4)
    Lb = Learner(z, "bf16-autocast", adam_impl, seed=4)
    b0 = {k: v.detach().clone() for k, v in {**Lb.actor, **Lb.critic}.items()}
    sf, sb = Lf.update(batch, noise), Lb.update(batch, noise)
    same = [k for k, v in {**Lb.actor, **Lb.critic}.items() if torch.equal(v.detach(), b0[k])]
    report("bf16-autocast: every actor and critic tensor changed", not same, ", ".join(same))
    rel = abs(sb["critic_loss"] - sf["critic_loss"]) / abs(sf["critic_loss"])
    wd = max((Lb.actor[k] - Lf.actor[k]).abs().max().item() for k in Lf.actor)
    report(
        "bf16-autocast: finite, critic loss within 10 % of fp32",
        all(math.isfinite(v) for v in sb.values()) and rel < 0.1,
        f"fp32 {sf['critic_loss']:.5f} bf16 {sb['critic_loss']:.5f} (rel {rel:.2%}); "
        f"actor loss {sf['actor_loss']:.5f} / {sb['actor_loss']:.5f}; max actor weight diff {wd:.2e}",
    )
    return ok


# ---------------------------------------------------------------- main


def tune_allocator():
    """What `uavirs_rl::tune_allocator` does before `bench update`: raise glibc's mmap and trim
    thresholds so the update's multi-megabyte activations are reused from the heap instead of
    being mmapped, page-faulted and unmapped on every update. False off glibc."""
    try:
        libc = ctypes.CDLL("libc.so.6")
        M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3
        return bool(libc.mallopt(M_MMAP_THRESHOLD, 32 * 1024 * 1024)) and bool(
            libc.mallopt(M_TRIM_THRESHOLD, 1 << 30)
        )
    except (OSError, AttributeError):
        return False



def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--precision", choices=["fp32", "bf16-autocast"], default="fp32")
    ap.add_argument("--iters", type=int, default=20, help="timed updates per repeat")
    ap.add_argument("--warmup", type=int, default=3)
    ap.add_argument("--repeats", type=int, default=3, help="rounds of --iters timed updates")
    ap.add_argument("--adam", choices=["auto", "fused", "foreach", "for-loop"], default="auto",
                    help="torch.optim.Adam implementation (auto: fused if this torch has it on CPU)")
    ap.add_argument("--agents", type=int, default=8)
    ap.add_argument("--state", type=int, default=None, help="default 3*agents + 4 (one eavesdropper)")
    ap.add_argument("--action", type=int, default=5, help="5: the default speed-heading mapping")
    ap.add_argument("--hidden", type=int, default=256)
    ap.add_argument("--att", type=int, default=64)
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--check", action="store_true", help="numerical sanity checks, no timing")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--no-tune-allocator", action="store_true",
                    help="keep glibc's malloc defaults (the Rust bench tunes them)")
    args = ap.parse_args()

    tuned = False if args.no_tune_allocator else tune_allocator()
    torch.set_num_threads(args.threads)
    state = args.state if args.state is not None else 3 * args.agents + 4
    z = Sizes(args.agents, state, args.action, args.hidden, args.att, 2, args.batch)

    if args.check:
        sys.exit(0 if run_checks(z, args.adam) else 1)

    L = Learner(z, args.precision, args.adam, seed=args.seed)
    fa, fc, flops = update_flops(z, L.actor, L.critic)
    gflop = flops / 1e9
    for _ in range(args.warmup):
        L.update()
    rounds, all_ms = [], []
    for _ in range(max(1, args.repeats)):
        ms = []
        for _ in range(max(1, args.iters)):
            t0 = time.perf_counter()
            st = L.update()
            ms.append((time.perf_counter() - t0) * 1e3)
        rounds.append({"median_ms": statistics.median(ms), "min_ms": min(ms)})
        all_ms += ms
    med, mn = statistics.median(all_ms), min(all_ms)
    n_actor = sum(v.numel() for v in L.actor.values())
    n_critic = sum(v.numel() for v in L.critic.values())
    out = {
        "algo": "hmca",
        "engine": "pytorch-eager",
        "precision": args.precision,
        "threads": args.threads,
        "torch_threads": torch.get_num_threads(),
        "uavs": z.agents,
        "state_dim": z.state,
        "action_dim": z.action,
        "hidden": z.hidden,
        "attention_dim": z.att,
        "batch": z.batch,
        "iters": args.iters,
        "warmup": args.warmup,
        "repeats": rounds,
        "ms_per_update": med,
        "ms_min": mn,
        "updates_per_s": 1e3 / med,
        "gflop_per_update": gflop,
        "gflop_actor_forward": fa / 1e9,
        "gflop_critic_forward": fc / 1e9,
        "gflop_per_s": gflop / (med / 1e3),
        "params_actor": n_actor,
        "params_critic": n_critic,
        "adam": L.adam,
        "allocator_tuned": tuned,
        "last_stats": st,
        "torch_version": torch.__version__,
        "cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "python": platform.python_version(),
        "machine": platform.processor() or platform.machine(),
        "load_average": list(os.getloadavg()),
    }
    if args.json:
        print(json.dumps(out))
    else:
        print(
            f"hmca update (pytorch {torch.__version__}, {args.precision}, {out['cpu_capability']}, "
            f"adam {L.adam}), {z.agents} agents, batch {z.batch}, hidden {z.hidden}, "
            f"{args.threads} thread(s): {med:.1f} ms median ({mn:.1f} min) = {1e3 / med:.1f} updates/s; "
            f"{gflop:.4f} GFLOP/update (4 x {fa / 1e9:.4f} actor + 6 x {fc / 1e9:.4f} critic), "
            f"{out['gflop_per_s']:.1f} GFLOP/s"
        )
        for i, r in enumerate(rounds):
            print(f"  repeat {i}: {r['median_ms']:.1f} ms median, {r['min_ms']:.1f} ms min")
        print(f"  last update: {json.dumps(st)}")


if __name__ == "__main__":
    main()
