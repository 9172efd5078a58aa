//! Does a trained off-policy critic know the value of what it rates? `uavirs eval --critic`
//! flies deterministic episodes and compares the critic's Q at the actions flown with the
//! discounted return that followed them, and asks the critic whether it prefers the policy's
//! actions to a = 0 (under residual control, the scripted controller's own action).

use std::path::Path;

use candle_core::{Device, Tensor};
use serde::Serialize;
use uavirs_env::{StepOut, VecEnv};

use crate::RlError;
use crate::api::{ActMode, Policy};
use crate::config::RunConfig;
use crate::offpolicy::ActorCritic;

/// What flies the episodes the critic is checked on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Flown {
    /// The trained policy's deterministic actions.
    Policy,
    /// a = 0 for every agent: the heuristic under residual control (`uav.residual_scale` >
    /// 0), a hover of the speed-heading mapping's centre otherwise.
    Zero,
}

/// The critic against the returns of one set of episodes. Compared are (slot, agent) pairs of
/// each episode's first half, whose returns are bootstrapped from the critic at the time
/// limit with weight at most γ^(T/2), as the learner bootstraps through it. (SAC's soft Q
/// also counts the entropy bonus −α log π, which deterministic episodes do not collect; at
/// the default α = 0.01 it is a small share of the bias.)
#[derive(Debug, Clone, Serialize)]
pub struct CriticCheck {
    pub flown: &'static str,
    pub compared: usize,
    /// Mean of min-over-twins Q(s_t, a_t) at the flown actions.
    pub mean_q: f64,
    /// Mean discounted return G_t of the same (slot, agent) pairs.
    pub mean_return: f64,
    /// Mean and root mean square of Q − G, and their correlation over the pairs.
    pub bias: f64,
    pub rmse: f64,
    pub correlation: f64,
    /// Mean of Q(s, π(s)) − Q(s, 0) over the same states: the critic's advantage of the
    /// policy's actions over a = 0 for one slot (all agents switching together).
    pub policy_over_zero: f64,
    /// Share of (state, agent) pairs where the critic rates π(s) above a = 0.
    pub prefers_policy: f64,
    /// The truth of that advantage at every tenth slot of each episode's first half: the
    /// return of π(s) then π, less that of a = 0 then π (both flown from a copy of the
    /// environment, bootstrapped alike at the time limit), per (state, agent) pair.
    pub branch_pairs: usize,
    pub branch_predicted: f64,
    pub branch_true: f64,
    /// Share of branch pairs where the critic's sign of the advantage is the true one.
    pub branch_sign_agreement: f64,
    /// The same share for a myopic yardstick: the sign of the first slot's reward difference.
    pub branch_myopic_agreement: f64,
}

/// Flies `episodes` deterministic episodes of the checkpoint in `dir` (trained with `cfg`)
/// with evaluation seed `seed`, actions from `flown`, and checks its critic on them.
pub fn check_critic(
    cfg: &RunConfig,
    dir: &Path,
    episodes: u64,
    seed: u64,
    flown: Flown,
) -> Result<CriticCheck, RlError> {
    if !cfg.train.algo.off_policy() {
        return Err(RlError::Config(format!(
            "{} has no Q critic to check (only hmca, masac, maddpg and sal)",
            cfg.train.algo.name()
        )));
    }
    let layout = crate::layout_of(&cfg.scenario);
    let mut net = ActorCritic::new(cfg, layout)?;
    net.load(dir)?;
    let mut policy = crate::make_policy(cfg, layout)?;
    policy.load(&net.export_policy()?)?;
    let roll = rollout(cfg, policy.as_mut(), episodes, seed, flown)?;
    let q = Critic {
        net: &net,
        dims: (layout.agents, layout.action_dim),
    };
    let q_flown = q.min_q(&roll.states, &roll.flown)?;
    let q_policy = q.min_q(&roll.states, &roll.policy)?;
    let zeros = vec![0.0; roll.flown.len()];
    let q_zero = q.min_q(&roll.states, &zeros)?;
    let end_actions = match flown {
        Flown::Policy => roll.end_policy.clone(),
        Flown::Zero => vec![0.0; roll.end_policy.len()],
    };
    let v_end = q.min_q(&roll.end_states, &end_actions)?;
    let returns = discounted_returns(&roll, &v_end, layout.agents, cfg.train.gamma);
    let (a, n) = (layout.agents, roll.slots.len());
    let mut pairs = Vec::new();
    let mut advantage = Vec::new();
    for (row, &(_, t)) in roll.slots.iter().enumerate() {
        if t >= roll.horizon / 2 {
            continue;
        }
        for m in 0..a {
            pairs.push((f64::from(q_flown[m * n + row]), returns[row * a + m]));
            advantage.push(f64::from(q_policy[m * n + row] - q_zero[m * n + row]));
        }
    }
    let mut check = summarise(flown, &pairs, &advantage);
    let per_row = |qs: &[f32], row: usize| (0..a).map(|m| qs[m * n + row]).collect::<Vec<_>>();
    let mut branch = Vec::new();
    for (row, env) in &roll.branches {
        let critic_says: Vec<f64> = per_row(&q_policy, *row)
            .iter()
            .zip(per_row(&q_zero, *row))
            .map(|(p, z)| f64::from(p - z))
            .collect();
        let first = &roll.policy[row * a * layout.action_dim..(row + 1) * a * layout.action_dim];
        let truth = branch_pair(env, policy.as_mut(), first, &q, cfg.train.gamma)?;
        branch.extend(
            critic_says
                .into_iter()
                .zip(truth)
                .map(|(c, (g, r))| (c, g, r)),
        );
    }
    check.add_branches(&branch);
    Ok(check)
}

/// Per agent: the true return difference of flying `first` (the policy's actions) rather
/// than a = 0 for one slot from `env`, then π in both, and the first slot's reward difference.
fn branch_pair(
    env: &VecEnv,
    policy: &mut dyn Policy,
    first: &[f32],
    q: &Critic,
    gamma: f64,
) -> Result<Vec<(f64, f64)>, RlError> {
    let (g_policy, r_policy) = branch_return(env, policy, first, q, gamma)?;
    let (g_zero, r_zero) = branch_return(env, policy, &vec![0.0; first.len()], q, gamma)?;
    Ok((0..g_policy.len())
        .map(|m| (g_policy[m] - g_zero[m], r_policy[m] - r_zero[m]))
        .collect())
}

impl CriticCheck {
    /// The branch statistics from (critic's advantage, true advantage, first-slot reward
    /// difference) per (state, agent) pair.
    fn add_branches(&mut self, branch: &[(f64, f64, f64)]) {
        let k = branch.len().max(1) as f64;
        let share = |agree: &dyn Fn(&(f64, f64, f64)) -> bool| {
            branch.iter().filter(|b| agree(b)).count() as f64 / k
        };
        self.branch_pairs = branch.len();
        self.branch_predicted = branch.iter().map(|b| b.0).sum::<f64>() / k;
        self.branch_true = branch.iter().map(|b| b.1).sum::<f64>() / k;
        self.branch_sign_agreement = share(&|b| (b.0 > 0.0) == (b.1 > 0.0));
        self.branch_myopic_agreement = share(&|b| (b.2 > 0.0) == (b.1 > 0.0));
    }
}

/// Per-agent discounted return of `first` in `env` (a copy), then the policy's deterministic
/// actions to the time limit, bootstrapped there from the critic; and the first slot's reward.
fn branch_return(
    env: &VecEnv,
    policy: &mut dyn Policy,
    first: &[f32],
    q: &Critic,
    gamma: f64,
) -> Result<(Vec<f64>, Vec<f64>), RlError> {
    let mut env = env.clone();
    let agents = q.dims.0;
    let mut step = StepOut::new(&env);
    let mut obs = vec![0.0; env.state_dim()];
    let mut act = first.to_vec();
    let mut logp = vec![0.0; agents];
    let (mut g, mut weight) = (vec![0.0f64; agents], 1.0f64);
    env.step(&act, &mut step)?;
    let first_reward: Vec<f64> = step.rewards.iter().map(|&r| f64::from(r)).collect();
    loop {
        for (m, gm) in g.iter_mut().enumerate() {
            *gm += weight * f64::from(step.rewards[m]);
        }
        weight *= gamma;
        if step.episode_end[0] {
            act_deterministic(policy, &step.next_obs, &mut act, &mut logp)?;
            let v = q.min_q(&step.next_obs, &act)?;
            for (gm, vm) in g.iter_mut().zip(v) {
                *gm += weight * f64::from(vm);
            }
            return Ok((g, first_reward));
        }
        env.observe(&mut obs);
        act_deterministic(policy, &obs, &mut act, &mut logp)?;
        env.step(&act, &mut step)?;
    }
}

/// States, actions and rewards of deterministic episodes, row per slot.
struct Rollout {
    /// `[n, S]`, `[n, A, D]` (actions flown, and the policy's at the same states), `[n, A]`.
    states: Vec<f32>,
    flown: Vec<f32>,
    policy: Vec<f32>,
    rewards: Vec<f32>,
    /// (episode, slot) of each row.
    slots: Vec<(usize, usize)>,
    /// The state each episode's time limit reached and the policy's actions there.
    end_states: Vec<f32>,
    end_policy: Vec<f32>,
    horizon: usize,
    /// (row, the environment before that row's step) at every tenth slot of each episode's
    /// first half: where the branches start.
    branches: Vec<(usize, VecEnv)>,
}

fn rollout(
    cfg: &RunConfig,
    policy: &mut dyn Policy,
    episodes: u64,
    seed: u64,
    flown: Flown,
) -> Result<Rollout, RlError> {
    let layout = crate::layout_of(&cfg.scenario);
    let mut env = VecEnv::new(&cfg.scenario, seed, 1)?;
    env.reset();
    let (sd, ad) = (layout.state_dim, layout.agents * layout.action_dim);
    let mut obs = vec![0.0; sd];
    let mut act = vec![0.0; ad];
    let mut logp = vec![0.0; layout.agents];
    let mut step = StepOut::new(&env);
    let mut r = Rollout {
        states: Vec::new(),
        flown: Vec::new(),
        policy: Vec::new(),
        rewards: Vec::new(),
        slots: Vec::new(),
        end_states: Vec::new(),
        end_policy: Vec::new(),
        horizon: cfg.scenario.slots_per_episode(),
        branches: Vec::new(),
    };
    let (mut episode, mut slot) = (0, 0);
    while (episode as u64) < episodes {
        env.observe(&mut obs);
        act_deterministic(policy, &obs, &mut act, &mut logp)?;
        r.states.extend_from_slice(&obs);
        r.policy.extend_from_slice(&act);
        if flown == Flown::Zero {
            act.fill(0.0);
        }
        r.flown.extend_from_slice(&act);
        if slot % 10 == 0 && slot < r.horizon / 2 {
            r.branches.push((r.slots.len(), env.clone()));
        }
        r.slots.push((episode, slot));
        env.step(&act, &mut step)?;
        r.rewards.extend_from_slice(&step.rewards);
        slot += 1;
        if step.episode_end[0] {
            r.end_states.extend_from_slice(&step.next_obs);
            act_deterministic(policy, &step.next_obs, &mut act, &mut logp)?;
            r.end_policy.extend_from_slice(&act);
            episode += 1;
            slot = 0;
        }
    }
    Ok(r)
}

/// The policy's deterministic actions for one state into `act`.
fn act_deterministic(
    policy: &mut dyn Policy,
    obs: &[f32],
    act: &mut [f32],
    logp: &mut [f32],
) -> Result<(), RlError> {
    policy.act(obs, 1, ActMode::Deterministic, act, logp)
}

/// G_t = r_t + γ G_{t+1} per agent, from the critic's value at the time limit; `[n, A]`.
fn discounted_returns(roll: &Rollout, v_end: &[f32], agents: usize, gamma: f64) -> Vec<f64> {
    let n = roll.slots.len();
    // v_end is `[A, E]`: one bootstrap value per agent and episode.
    let episodes = v_end.len() / agents;
    let mut g = vec![0.0; n * agents];
    let mut next = vec![0.0f64; agents];
    for row in (0..n).rev() {
        let (ep, t) = roll.slots[row];
        let last = row + 1 == n || roll.slots[row + 1].0 != ep;
        if last {
            for (m, v) in next.iter_mut().enumerate() {
                *v = f64::from(v_end[m * episodes + ep]);
            }
        }
        debug_assert!(t < roll.horizon);
        for m in 0..agents {
            let x = f64::from(roll.rewards[row * agents + m]) + gamma * next[m];
            g[row * agents + m] = x;
            next[m] = x;
        }
    }
    g
}

/// The checkpoint's critic on rows of states and actions (env layout).
struct Critic<'a> {
    net: &'a ActorCritic,
    dims: (usize, usize),
}

impl Critic<'_> {
    /// min over twins of Q per agent, `[A, n]`, all agents taking `actions` `[n, A, D]`.
    fn min_q(&self, states: &[f32], actions: &[f32]) -> Result<Vec<f32>, RlError> {
        let (a, d) = self.dims;
        let n = actions.len() / (a * d);
        let dev = Device::Cpu;
        let s = Tensor::from_slice(states, (n, states.len() / n), &dev)?;
        let acts = Tensor::from_slice(actions, (n, a, d), &dev)?
            .transpose(0, 1)?
            .contiguous()?;
        let pc = self.net.critic()?.detached();
        let q = self.net.critic_arch.min_q(&pc, &s, &acts, &acts, true)?;
        Ok(q.flatten_all()?.to_vec1::<f32>()?)
    }
}

fn summarise(flown: Flown, pairs: &[(f64, f64)], advantage: &[f64]) -> CriticCheck {
    let n = pairs.len().max(1) as f64;
    let mean_q = pairs.iter().map(|p| p.0).sum::<f64>() / n;
    let mean_return = pairs.iter().map(|p| p.1).sum::<f64>() / n;
    let mse = pairs.iter().map(|(q, g)| (q - g).powi(2)).sum::<f64>() / n;
    let cov = pairs
        .iter()
        .map(|(q, g)| (q - mean_q) * (g - mean_return))
        .sum::<f64>();
    let var_q = pairs.iter().map(|p| (p.0 - mean_q).powi(2)).sum::<f64>();
    let var_g = pairs
        .iter()
        .map(|p| (p.1 - mean_return).powi(2))
        .sum::<f64>();
    let k = advantage.len().max(1) as f64;
    CriticCheck {
        flown: match flown {
            Flown::Policy => "policy",
            Flown::Zero => "zero",
        },
        compared: pairs.len(),
        mean_q,
        mean_return,
        bias: mean_q - mean_return,
        rmse: mse.sqrt(),
        correlation: cov / (var_q * var_g).sqrt().max(f64::MIN_POSITIVE),
        policy_over_zero: advantage.iter().sum::<f64>() / k,
        prefers_policy: advantage.iter().filter(|&&x| x > 0.0).count() as f64 / k,
        branch_pairs: 0,
        branch_predicted: 0.0,
        branch_true: 0.0,
        branch_sign_agreement: 0.0,
        branch_myopic_agreement: 0.0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Algo;

    /// An untrained SAL checkpoint of 3 UAVs, 20-slot episodes, residual control, in a fresh
    /// directory.
    fn checkpoint(name: &str) -> (RunConfig, std::path::PathBuf) {
        let mut cfg = RunConfig::default();
        cfg.train.algo = Algo::Sal;
        cfg.train.hidden = 16;
        cfg.train.attention_dim = 8;
        cfg.scenario.uav.count = 3;
        cfg.scenario.uav.residual_scale = 0.1;
        cfg.scenario.episode.slots = 20;
        let dir = std::env::temp_dir().join(format!("uavirs-critic-{name}-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let net = ActorCritic::new(&cfg, crate::layout_of(&cfg.scenario)).unwrap();
        net.save(&dir).unwrap();
        (cfg, dir)
    }

    #[test]
    fn the_check_compares_every_first_half_slot_and_branches_every_tenth() {
        let (cfg, dir) = checkpoint("counts");
        for flown in [Flown::Policy, Flown::Zero] {
            let c = check_critic(&cfg, &dir, 2, 11, flown).unwrap();
            // 2 episodes × 10 first-half slots × 3 agents; branches at slot 0 only.
            assert_eq!(c.compared, 2 * 10 * 3);
            assert_eq!(c.branch_pairs, 2 * 3);
            for x in [
                c.mean_q,
                c.mean_return,
                c.rmse,
                c.correlation,
                c.branch_true,
            ] {
                assert!(x.is_finite());
            }
            assert!((0.0..=1.0).contains(&c.branch_sign_agreement));
        }
        std::fs::remove_dir_all(dir).unwrap();
    }

    #[test]
    fn a_branch_that_flies_the_policy_retraces_the_rollout_return() {
        // The branch starts from a copy of the environment, so flying π from it must give
        // the return the rollout recorded from that row: same random streams, same bootstrap.
        let (cfg, dir) = checkpoint("retrace");
        let layout = crate::layout_of(&cfg.scenario);
        let mut net = ActorCritic::new(&cfg, layout).unwrap();
        net.load(&dir).unwrap();
        let mut policy = crate::make_policy(&cfg, layout).unwrap();
        policy.load(&net.export_policy().unwrap()).unwrap();
        let roll = rollout(&cfg, policy.as_mut(), 2, 5, Flown::Policy).unwrap();
        let q = Critic {
            net: &net,
            dims: (layout.agents, layout.action_dim),
        };
        let v_end = q.min_q(&roll.end_states, &roll.end_policy).unwrap();
        let g = discounted_returns(&roll, &v_end, layout.agents, cfg.train.gamma);
        let d = layout.agents * layout.action_dim;
        assert_eq!(roll.branches.len(), 2);
        for (row, env) in &roll.branches {
            let first = &roll.policy[row * d..(row + 1) * d];
            let (b, _) = branch_return(env, policy.as_mut(), first, &q, cfg.train.gamma).unwrap();
            for m in 0..layout.agents {
                let want = g[row * layout.agents + m];
                assert!(
                    (b[m] - want).abs() <= 1e-6 * want.abs().max(1.0),
                    "{} vs {want}",
                    b[m]
                );
            }
        }
        std::fs::remove_dir_all(dir).unwrap();
    }

    #[test]
    fn learners_without_a_q_critic_are_refused() {
        let (mut cfg, dir) = checkpoint("refused");
        cfg.train.algo = Algo::Mappo;
        let err = check_critic(&cfg, &dir, 1, 0, Flown::Policy).unwrap_err();
        assert!(err.to_string().contains("no Q critic"), "{err}");
        std::fs::remove_dir_all(dir).unwrap();
    }
}
