//! Stacked per-agent networks (candle, CPU): tanh-squashed Gaussian actors, the self-attention
//! critic of docs/model.md §8 and MLP critics.
//!
//! Every network kind holds the weights of all its copies stacked, `[copies, in, out]`, and runs
//! one batched matmul per layer for all of them. A copy is an agent, or (critics) an agent of one
//! twin: twin critics are stacked too, `copies = twins * agents`, twin-major.
//!
//! The architectures ([`TanhActorArch`], [`AttentionCriticArch`], [`MlpCriticArch`]) are pure shape
//! descriptions whose `forward` takes the parameters as a slice of tensors in the order of
//! `shapes()`. The same code thus runs on trainable [`candle_core::Var`]s, on detached copies
//! (a policy loss must not compute critic weight gradients) and on target networks.

use candle_core::{DType, Device, Tensor, Var};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::RlError;

mod io;

#[cfg(test)]
mod tests;

/// log σ is clamped into this range (Spinning Up's bounds) so σ never collapses or explodes.
pub const LOG_STD_MIN: f32 = -20.0;
pub const LOG_STD_MAX: f32 = 2.0;

/// Named parameter shapes of an architecture, in `forward` order.
pub type Shapes = Vec<(String, Vec<usize>)>;

/// A trainable (or target) parameter set: one `Var` per entry of an architecture's `shapes()`.
#[derive(Clone)]
pub struct ParamSet {
    pub names: Vec<String>,
    pub vars: Vec<Var>,
}

impl ParamSet {
    /// PyTorch-style init: weights and biases uniform in ±1/sqrt(fan_in), fan_in = dim -2 of the
    /// weight (the `in` of `[copies, in, out]`); biases take the fan-in of their weight.
    pub fn init(shapes: &Shapes, seed: u64) -> Result<Self, RlError> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut names = Vec::with_capacity(shapes.len());
        let mut vars = Vec::with_capacity(shapes.len());
        let mut fan_in = 1usize;
        for (name, shape) in shapes {
            if !name.ends_with(".b") {
                fan_in = shape[shape.len().saturating_sub(2)].max(1);
            }
            let bound = 1.0 / (fan_in as f32).sqrt();
            let n: usize = shape.iter().product();
            let data: Vec<f32> = (0..n).map(|_| rng.random_range(-bound..bound)).collect();
            vars.push(Var::from_vec(data, shape.as_slice(), &Device::Cpu)?);
            names.push(name.clone());
        }
        Ok(Self { names, vars })
    }

    /// The var of tensor `name` (a name of the architecture's `shapes()`).
    pub fn get(&self, name: &str) -> Result<&Var, RlError> {
        self.names
            .iter()
            .position(|n| n == name)
            .map(|i| &self.vars[i])
            .ok_or_else(|| RlError::Shape(format!("no parameter '{name}'")))
    }

    /// The parameters as tensors that carry gradients.
    pub fn tensors(&self) -> Vec<Tensor> {
        self.vars.iter().map(|v| v.as_tensor().clone()).collect()
    }

    /// The parameters as tensors cut from the graph (no gradient flows into them).
    pub fn detached(&self) -> Vec<Tensor> {
        self.vars.iter().map(|v| v.as_detached_tensor()).collect()
    }

    /// A deep copy (new storage), e.g. to initialise a target network.
    pub fn deep_clone(&self) -> Result<Self, RlError> {
        let vars = self
            .vars
            .iter()
            .map(|v| Var::from_tensor(&v.as_tensor().copy()?))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self {
            names: self.names.clone(),
            vars,
        })
    }

    pub fn check_same(&self, other: &ParamSet) -> Result<(), RlError> {
        let same = self.names == other.names
            && self
                .vars
                .iter()
                .zip(&other.vars)
                .all(|(a, b)| a.dims() == b.dims());
        if same {
            Ok(())
        } else {
            Err(RlError::Shape("parameter sets differ".into()))
        }
    }
}

fn linear_shapes(out: &mut Shapes, name: &str, copies: usize, fan_in: usize, fan_out: usize) {
    out.push((format!("{name}.w"), vec![copies, fan_in, fan_out]));
    out.push((format!("{name}.b"), vec![copies, 1, fan_out]));
}

/// One stacked linear layer: `x` is `[copies, B, in]`, or `[B, in]` shared by all copies.
fn linear(x: &Tensor, w: &Tensor, b: &Tensor) -> candle_core::Result<Tensor> {
    x.broadcast_matmul(w)?.broadcast_add(b)
}

/// `[B, S]` shared by `copies` networks → `[copies, B, S]` (materialised: the CPU matmul wants
/// real strides).
fn repeat_copies(x: &Tensor, copies: usize) -> candle_core::Result<Tensor> {
    let mut dims = vec![copies];
    dims.extend_from_slice(x.dims());
    x.unsqueeze(0)?.broadcast_as(dims)?.contiguous()
}

/// Numerically stable softplus: max(x, 0) + log(1 + exp(−|x|)).
pub fn softplus(x: &Tensor) -> candle_core::Result<Tensor> {
    x.relu()? + x.abs()?.neg()?.exp()?.affine(1.0, 1.0)?.log()?
}

/// Softmax over the last dimension that tolerates −inf entries (masked), with a backward pass
/// (candle-nn's fused `softmax_last_dim` has none). The max shift is detached: it is a
/// constant for the softmax, so no gradient is lost.
pub fn softmax_last(x: &Tensor) -> candle_core::Result<Tensor> {
    let max = x.max_keepdim(candle_core::D::Minus1)?.detach();
    let e = x.broadcast_sub(&max)?.exp()?;
    let s = e.sum_keepdim(candle_core::D::Minus1)?;
    e.broadcast_div(&s)
}

/// Log-density of a tanh-squashed diagonal Gaussian, summed over the last (action) dimension.
///
/// `u` is the pre-tanh sample, `z = (u − μ)/σ`. Uses log(1 − tanh²u) = 2(log 2 − u −
/// softplus(−2u)), exact and finite for any u (no 1 − a² on a saturated action).
pub fn tanh_gaussian_logp(u: &Tensor, z: &Tensor, log_std: &Tensor) -> candle_core::Result<Tensor> {
    let half_log_2pi = 0.5 * (2.0 * std::f64::consts::PI).ln();
    let normal = (z.sqr()?.affine(-0.5, -half_log_2pi)? - log_std)?;
    let corr =
        (softplus(&u.affine(-2.0, 0.0)?)? + u)?.affine(-2.0, 2.0 * std::f64::consts::LN_2)?;
    (normal - corr)?.sum(candle_core::D::Minus1)
}

/// Reparameterised sample: `u = μ + σ ε`, action `tanh(u)`, log-prob `[.., agents]`.
pub fn tanh_gaussian_sample(
    mean: &Tensor,
    log_std: &Tensor,
    eps: &Tensor,
) -> candle_core::Result<(Tensor, Tensor)> {
    let u = (mean + (log_std.exp()? * eps)?)?;
    let logp = tanh_gaussian_logp(&u, eps, log_std)?;
    Ok((u.tanh()?, logp))
}

/// Log-prob of given squashed actions `a` in (−1, 1) (e.g. MAPPO's stored actions): inverts the
/// tanh, clamping |a| ≤ 1 − 1e-6 so a saturated action stays finite. The tests' check of the
/// change of variables.
#[cfg(test)]
pub fn tanh_gaussian_logp_of_action(
    mean: &Tensor,
    log_std: &Tensor,
    action: &Tensor,
) -> candle_core::Result<Tensor> {
    let a = action.clamp(-1.0 + 1e-6, 1.0 - 1e-6)?;
    // atanh(a) = 0.5 ln((1 + a)/(1 − a))
    let u = ((a.affine(1.0, 1.0)?.log()? - a.affine(-1.0, 1.0)?.log()?)? * 0.5)?;
    let z = (u.broadcast_sub(mean)? / log_std.exp()?)?;
    tanh_gaussian_logp(&u, &z, log_std)
}

/// Per-agent MLP actor: state → hidden → hidden → (mean, log σ) over `action_dim`, ReLU.
/// Squashed by tanh: stochastic (mean and log σ, the SAC family) or, with `stochastic =
/// false` (MADDPG), only the pre-tanh deterministic action. MAPPO's unsquashed Gaussian actor
/// is [`GaussianActorArch`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TanhActorArch {
    pub agents: usize,
    pub state_dim: usize,
    pub hidden: usize,
    pub action_dim: usize,
    pub stochastic: bool,
}

impl TanhActorArch {
    pub fn shapes(&self) -> Shapes {
        let mut s = Vec::new();
        let out = if self.stochastic {
            2 * self.action_dim
        } else {
            self.action_dim
        };
        linear_shapes(&mut s, "actor.l1", self.agents, self.state_dim, self.hidden);
        linear_shapes(&mut s, "actor.l2", self.agents, self.hidden, self.hidden);
        linear_shapes(&mut s, "actor.out", self.agents, self.hidden, out);
        s
    }

    /// `obs` `[B, state_dim]` → head output `[agents, B, out]` (one batched matmul per layer).
    pub fn head(&self, p: &[Tensor], obs: &Tensor) -> candle_core::Result<Tensor> {
        let h = linear(obs, &p[0], &p[1])?.relu()?;
        let h = linear(&h, &p[2], &p[3])?.relu()?;
        linear(&h, &p[4], &p[5])
    }

    /// Gaussian actor: `(mean, log σ)`, each `[agents, B, action_dim]`, log σ clamped.
    pub fn mean_log_std(
        &self,
        p: &[Tensor],
        obs: &Tensor,
    ) -> candle_core::Result<(Tensor, Tensor)> {
        let out = self.head(p, obs)?;
        let d = self.action_dim;
        let mean = out.narrow(2, 0, d)?;
        let log_std = out.narrow(2, d, d)?.clamp(LOG_STD_MIN, LOG_STD_MAX)?;
        Ok((mean, log_std))
    }

    /// The deterministic action `[agents, B, action_dim]`: tanh of the mean (or of the
    /// deterministic head).
    pub fn deterministic(&self, p: &[Tensor], obs: &Tensor) -> candle_core::Result<Tensor> {
        let out = self.head(p, obs)?;
        out.narrow(2, 0, self.action_dim)?.tanh()
    }
}

/// log σ of [`GaussianActorArch`] at initialisation: σ = 1, as the reference (`AddBias(zeros)`).
/// On the small scenario it beat σ = 0.5 on all 7 seeds tried (docs/notes/mappo.md).
pub const GAUSSIAN_LOG_STD_INIT: f32 = 0.0;
/// Bounds of [`GaussianActorArch`]'s log σ parameter (σ ∈ [0.0067, 1.65]).
pub const GAUSSIAN_LOG_STD_MIN: f32 = -5.0;
pub const GAUSSIAN_LOG_STD_MAX: f32 = 0.5;
/// Scale of the mean head's initial weights (the reference's orthogonal gain 0.01): the
/// initial policy is centred in the action box for every state.
pub const GAUSSIAN_MEAN_INIT_SCALE: f32 = 0.01;

/// MAPPO's actor, the `DiagGaussian` of `marlbenchmark/on-policy`: per agent an MLP state →
/// hidden → hidden → mean (ReLU, no squashing) and a **state-independent** log σ parameter per
/// action dimension. Actions are plain Gaussian samples; the environment clips them into
/// [−1, 1], and the stored action is the raw sample, so its log-prob is exact (no atanh of a
/// saturated float). The deterministic action is the mean clipped into [−1, 1].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GaussianActorArch {
    pub agents: usize,
    pub state_dim: usize,
    pub hidden: usize,
    pub action_dim: usize,
}

impl GaussianActorArch {
    /// Parameter names, in `forward` order: `actor.l1`, `actor.l2`, `actor.out` (mean head,
    /// `action_dim` outputs) as [`TanhActorArch`], then `actor.log_std` `[agents, 1, action_dim]`.
    pub fn shapes(&self) -> Shapes {
        let mut s = Vec::new();
        linear_shapes(&mut s, "actor.l1", self.agents, self.state_dim, self.hidden);
        linear_shapes(&mut s, "actor.l2", self.agents, self.hidden, self.hidden);
        linear_shapes(
            &mut s,
            "actor.out",
            self.agents,
            self.hidden,
            self.action_dim,
        );
        s.push((
            "actor.log_std".into(),
            vec![self.agents, 1, self.action_dim],
        ));
        s
    }

    /// The initial parameters of seed `seed`: [`ParamSet::init`] for the MLP, the mean head
    /// scaled by [`GAUSSIAN_MEAN_INIT_SCALE`], log σ = [`GAUSSIAN_LOG_STD_INIT`].
    pub fn init(&self, seed: u64) -> Result<ParamSet, RlError> {
        let params = ParamSet::init(&self.shapes(), seed)?;
        for name in ["actor.out.w", "actor.out.b"] {
            let v = params.get(name)?;
            v.set(
                &v.as_tensor()
                    .affine(f64::from(GAUSSIAN_MEAN_INIT_SCALE), 0.0)?,
            )?;
        }
        let log_std = params.get("actor.log_std")?;
        log_std.set(&Tensor::full(
            GAUSSIAN_LOG_STD_INIT,
            log_std.dims(),
            &Device::Cpu,
        )?)?;
        Ok(params)
    }

    /// `obs` `[B, state_dim]` → mean `[agents, B, action_dim]`.
    pub fn mean(&self, p: &[Tensor], obs: &Tensor) -> candle_core::Result<Tensor> {
        let h = linear(obs, &p[0], &p[1])?.relu()?;
        let h = linear(&h, &p[2], &p[3])?.relu()?;
        linear(&h, &p[4], &p[5])
    }

    /// log σ `[agents, 1, action_dim]`, clamped into the bounds.
    pub fn log_std(&self, p: &[Tensor]) -> candle_core::Result<Tensor> {
        p[6].clamp(GAUSSIAN_LOG_STD_MIN, GAUSSIAN_LOG_STD_MAX)
    }

    /// The deterministic action `[agents, B, action_dim]`: the mean clipped into [−1, 1].
    pub fn deterministic(&self, p: &[Tensor], obs: &Tensor) -> candle_core::Result<Tensor> {
        self.mean(p, obs)?.clamp(-1.0, 1.0)
    }
}

/// Log-density of a diagonal Gaussian at `x` (`[agents, B, d]`; `log_std` broadcasts),
/// summed over the last dimension: `[agents, B]`.
pub fn gaussian_logp(x: &Tensor, mean: &Tensor, log_std: &Tensor) -> candle_core::Result<Tensor> {
    let half_log_2pi = 0.5 * (2.0 * std::f64::consts::PI).ln();
    let z = x.broadcast_sub(mean)?.broadcast_div(&log_std.exp()?)?;
    z.sqr()?
        .affine(-0.5, -half_log_2pi)?
        .broadcast_sub(log_std)?
        .sum(candle_core::D::Minus1)
}

/// Entropy of a diagonal Gaussian per agent, `Σ_d (log σ_d + ½ log(2πe))`: `log_std`
/// `[agents, 1, d]` → `[agents]`.
pub fn gaussian_entropy(log_std: &Tensor) -> candle_core::Result<Tensor> {
    let c = 0.5 * (2.0 * std::f64::consts::PI * std::f64::consts::E).ln();
    log_std
        .affine(1.0, c)?
        .sum(candle_core::D::Minus1)?
        .squeeze(1)
}

/// The self-attention critic of docs/model.md §8 (Eq. (28)), `twins` stacked copies per agent.
///
/// e_m = ReLU(g_m([s, a_m])); q_m = e_m W_q; k_n = a_n W_k; v_n = a_n W_v (W_q, W_k, W_v shared
/// by the agents of one twin); x_m = Σ_{n≠m} softmax(q_m·k_n/√d_k) v_n;
/// Q_m = f_m([e_m, x_m]) with f_m two layers (hidden, ReLU, then 1). d_v = d_k.
/// With `kv_from_embeddings` the keys and values are k_n = e_n W_k, v_n = e_n W_v instead
/// (MAAC's choice: e_n carries the state as well as a_n).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AttentionCriticArch {
    pub agents: usize,
    pub state_dim: usize,
    pub action_dim: usize,
    pub hidden: usize,
    pub attention_dim: usize,
    pub twins: usize,
    pub kv_from_embeddings: bool,
}

impl AttentionCriticArch {
    pub fn shapes(&self) -> Shapes {
        let (t, n, d) = (self.twins, self.twins * self.agents, self.attention_dim);
        let mut s = Vec::new();
        linear_shapes(
            &mut s,
            "critic.g",
            n,
            self.state_dim + self.action_dim,
            self.hidden,
        );
        s.push(("critic.wq".into(), vec![t, self.hidden, d]));
        let kv_in = if self.kv_from_embeddings {
            self.hidden
        } else {
            self.action_dim
        };
        s.push(("critic.wk".into(), vec![t, kv_in, d]));
        s.push(("critic.wv".into(), vec![t, kv_in, d]));
        linear_shapes(&mut s, "critic.f1", n, self.hidden + d, self.hidden);
        linear_shapes(&mut s, "critic.f2", n, self.hidden, 1);
        s
    }

    /// Q `[twins, agents, B]` and the attention weights `[twins, B, agents(m), agents(n)]`.
    ///
    /// `own` `[agents, B, act]` feeds e_m (and so the query) of each agent; `others` feeds the
    /// keys and values. Because x_m never attends to agent m itself, passing fresh actions as
    /// `own` and replayed ones as `others` gives every Q_m(s, ã_m, a_{-m}) of the policy loss
    /// (Eq. (27)) in one pass.
    pub fn forward(
        &self,
        p: &[Tensor],
        s: &Tensor,
        own: &Tensor,
        others: &Tensor,
    ) -> candle_core::Result<(Tensor, Tensor)> {
        let (t, a, d) = (self.twins, self.agents, self.attention_dim);
        let b = s.dim(0)?;
        // g_m([s, a_m]) for all twins × agents.
        let s_a = s.unsqueeze(0)?.broadcast_as((a, b, self.state_dim))?;
        let x = Tensor::cat(&[&s_a, own], 2)?;
        let x = if t == 1 {
            x
        } else {
            repeat_copies(&x, t)?.reshape((t * a, b, self.state_dim + self.action_dim))?
        };
        let e = linear(&x, &p[0], &p[1])?.relu()?; // [t*a, b, h]
        let q = e
            .reshape((t, a * b, self.hidden))?
            .matmul(&p[2])?
            .reshape((t, a, b, d))?
            .transpose(1, 2)?
            .contiguous()?; // [t, b, a, d]
        let kv_input = if self.kv_from_embeddings {
            self.embeddings_of_others(p, s, others)?
        } else {
            let acts =
                others
                    .transpose(0, 1)?
                    .contiguous()?
                    .reshape((1, b * a, self.action_dim))?;
            acts.broadcast_as((t, b * a, self.action_dim))?
                .contiguous()?
        };
        let k = kv_input.matmul(&p[3])?.reshape((t, b, a, d))?;
        let v = kv_input.matmul(&p[4])?.reshape((t, b, a, d))?;
        let (x_att, w) = if a > 1 {
            let scores = (q.matmul(&k.transpose(2, 3)?)? * (1.0 / (d as f64).sqrt()))?;
            let w = softmax_last(&scores.broadcast_add(&self_mask(a)?)?)?; // [t, b, a, a]
            let x_att = w.matmul(&v)?.transpose(1, 2)?.contiguous()?; // [t, a, b, d]
            (x_att, w)
        } else {
            // A lone agent has nobody to attend to: x = 0.
            let w = Tensor::zeros((t, b, a, a), DType::F32, s.device())?;
            (Tensor::zeros((t, a, b, d), DType::F32, s.device())?, w)
        };
        let x_att = x_att.reshape((t * a, b, d))?;
        let h = linear(&Tensor::cat(&[&e, &x_att], 2)?, &p[5], &p[6])?.relu()?;
        let q_val = linear(&h, &p[7], &p[8])?.reshape((t, a, b))?;
        Ok((q_val, w))
    }
}

impl AttentionCriticArch {
    /// e_n = ReLU(g_n([s, a_n])) of the `others` actions as `[t, b·a, hidden]` (batch-major,
    /// the layout of the keys). Recomputed even when `others` is `own`: the values, and the
    /// gradients summed over both uses, are those of one shared embedding.
    fn embeddings_of_others(
        &self,
        p: &[Tensor],
        s: &Tensor,
        others: &Tensor,
    ) -> candle_core::Result<Tensor> {
        let (t, a) = (self.twins, self.agents);
        let b = s.dim(0)?;
        let s_a = s.unsqueeze(0)?.broadcast_as((a, b, self.state_dim))?;
        let x = Tensor::cat(&[&s_a, others], 2)?;
        let x = if t == 1 {
            x
        } else {
            repeat_copies(&x, t)?.reshape((t * a, b, self.state_dim + self.action_dim))?
        };
        let e = linear(&x, &p[0], &p[1])?.relu()?;
        e.reshape((t, a, b, self.hidden))?
            .transpose(1, 2)?
            .contiguous()?
            .reshape((t, b * a, self.hidden))
    }
}

/// `[a, a]` additive mask: −inf on the diagonal (never attend to self), 0 elsewhere.
fn self_mask(a: usize) -> candle_core::Result<Tensor> {
    let data: Vec<f32> = (0..a * a)
        .map(|i| {
            if i / a == i % a {
                f32::NEG_INFINITY
            } else {
                0.0
            }
        })
        .collect();
    Tensor::from_vec(data, (a, a), &Device::Cpu)
}

/// MLP critic per agent (twins stacked): input → hidden → hidden → 1, ReLU.
/// Centralised (MASAC, MADDPG): input (s, all actions). Independent (SAL): (s, a_m).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MlpCriticArch {
    pub agents: usize,
    pub state_dim: usize,
    pub action_dim: usize,
    pub hidden: usize,
    pub twins: usize,
    pub centralised: bool,
}

impl MlpCriticArch {
    pub fn input_dim(&self) -> usize {
        if self.centralised {
            self.state_dim + self.agents * self.action_dim
        } else {
            self.state_dim + self.action_dim
        }
    }

    pub fn shapes(&self) -> Shapes {
        let n = self.twins * self.agents;
        let mut s = Vec::new();
        linear_shapes(&mut s, "critic.l1", n, self.input_dim(), self.hidden);
        linear_shapes(&mut s, "critic.l2", n, self.hidden, self.hidden);
        linear_shapes(&mut s, "critic.out", n, self.hidden, 1);
        s
    }

    /// Q `[twins, agents, B]` of Q_m(s, own_m, others_{-m}) (centralised) or Q_m(s, own_m).
    /// `own`, `others`: `[agents, B, act]`. With `same = true` the caller promises
    /// own == others and the centralised input is built once for all copies.
    pub fn forward(
        &self,
        p: &[Tensor],
        s: &Tensor,
        own: &Tensor,
        others: &Tensor,
        same: bool,
    ) -> candle_core::Result<Tensor> {
        let (t, a) = (self.twins, self.agents);
        let b = s.dim(0)?;
        let x = if self.centralised && same {
            // One input row for all copies: [B, S + A*act].
            let joint = own
                .transpose(0, 1)?
                .contiguous()?
                .reshape((b, a * self.action_dim))?;
            Tensor::cat(&[s, &joint], 1)?
        } else {
            let per_agent = if self.centralised {
                self.joint_with_own(own, others)?
            } else {
                own.clone()
            };
            let s_a = s.unsqueeze(0)?.broadcast_as((a, b, self.state_dim))?;
            let x = Tensor::cat(&[&s_a, &per_agent], 2)?;
            if t == 1 {
                x
            } else {
                repeat_copies(&x, t)?.reshape((t * a, b, self.input_dim()))?
            }
        };
        let h = linear(&x, &p[0], &p[1])?.relu()?;
        let h = linear(&h, &p[2], &p[3])?.relu()?;
        linear(&h, &p[4], &p[5])?.reshape((t, a, b))
    }

    /// `[agents, B, agents*act]`: row m is the joint action with block m from `own`, the
    /// others from `others` (Eq. (27): fresh own action, replayed actions of the rest).
    fn joint_with_own(&self, own: &Tensor, others: &Tensor) -> candle_core::Result<Tensor> {
        let (a, d) = (self.agents, self.action_dim);
        let b = own.dim(1)?;
        let joint_others = others
            .transpose(0, 1)?
            .contiguous()?
            .reshape((1, b, a * d))?
            .broadcast_as((a, b, a * d))?;
        let own_tiled = own.repeat((1, 1, a))?; // [a, b, a*d], block n = own_m
        let mask: Vec<f32> = (0..a * a * d)
            .map(|i| {
                if (i % (a * d)) / d == i / (a * d) {
                    1.0
                } else {
                    0.0
                }
            })
            .collect();
        let mask = Tensor::from_vec(mask, (a, 1, a * d), own.device())?;
        let keep = mask.affine(-1.0, 1.0)?;
        joint_others.broadcast_mul(&keep)? + own_tiled.broadcast_mul(&mask)?
    }
}

/// Standard normal noise `[shape]` from a seeded generator (not candle's global RNG, so runs
/// are reproducible).
pub fn normal_tensor(rng: &mut impl Rng, shape: &[usize]) -> Result<Tensor, RlError> {
    let n: usize = shape.iter().product();
    let data: Vec<f32> = (0..n)
        .map(|_| rng.sample::<f32, _>(rand_distr::StandardNormal))
        .collect();
    Ok(Tensor::from_vec(data, shape, &Device::Cpu)?)
}
