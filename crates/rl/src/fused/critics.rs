//! The fused engine's critic: the twin self-attention critics of HMCA ([`super::critic`]) or
//! the twin MLP critics of MASAC, SAL and MADDPG ([`super::mlp_critic`]). The update loop
//! calls these four operations and never looks inside.

use super::MAX_AGENTS;
use super::critic::{self, CriticAct, CriticDims, CriticLayout};
use super::gemm::Parallelism;
use super::layout::{Layout, MlpLayout};
use super::mlp_critic::{self, MlpAct, MlpDims};
use super::twins::{self, Halves};
use crate::RlError;
use crate::offpolicy::CriticArch;

/// Sizes and flat layout of the critic (copy `c = j·A + m`: agent m of twin j).
#[derive(Debug, Clone, Copy)]
pub enum CriticNet {
    Attention(CriticDims, CriticLayout),
    Mlp(MlpDims, MlpLayout),
}

impl CriticNet {
    /// The engine's critic for `arch`, whose flat layout is `layout` (of `arch.shapes()`); an
    /// error for what the engine does not implement.
    pub fn new(arch: &CriticArch, layout: &Layout) -> Result<Self, RlError> {
        match *arch {
            // The paper's critic (keys and values from actions) or MAAC's (from embeddings).
            CriticArch::Attention(a) if a.agents <= MAX_AGENTS => {
                let d = CriticDims {
                    agents: a.agents,
                    state: a.state_dim,
                    action: a.action_dim,
                    hidden: a.hidden,
                    att: a.attention_dim,
                    twins: a.twins,
                    kv_embeddings: a.kv_from_embeddings,
                };
                Ok(Self::Attention(d, CriticLayout::new(layout)?))
            }
            CriticArch::Mlp(a) => {
                let d = MlpDims {
                    agents: a.agents,
                    state: a.state_dim,
                    action: a.action_dim,
                    hidden: a.hidden,
                    twins: a.twins,
                    centralised: a.centralised,
                };
                Ok(Self::Mlp(d, MlpLayout::new(layout, "critic")?))
            }
            CriticArch::Attention(_) => Err(RlError::Config(format!(
                "the fused engine has no attention critic for more than {MAX_AGENTS} agents"
            ))),
        }
    }

    /// Whether the fused engine implements `arch`.
    pub fn supports(arch: &CriticArch) -> bool {
        Self::new(arch, &Layout::new(&arch.shapes())).is_ok()
    }

    pub fn agents(&self) -> usize {
        match self {
            Self::Attention(d, _) => d.agents,
            Self::Mlp(d, _) => d.agents,
        }
    }

    pub fn action(&self) -> usize {
        match self {
            Self::Attention(d, _) => d.action,
            Self::Mlp(d, _) => d.action,
        }
    }

    pub fn state(&self) -> usize {
        match self {
            Self::Attention(d, _) => d.state,
            Self::Mlp(d, _) => d.state,
        }
    }

    pub fn twins(&self) -> usize {
        match self {
            Self::Attention(d, _) => d.twins,
            Self::Mlp(d, _) => d.twins,
        }
    }

    pub fn copies(&self) -> usize {
        self.twins() * self.agents()
    }

    /// Whether tensor `name` gets a gradient in the critic step: with one agent the
    /// attention is not in the graph, so wq, wk, wv get none (candle's GradStore has no
    /// entry).
    pub fn has_grad(&self, name: &str) -> bool {
        match self {
            Self::Attention(d, _) => {
                d.agents > 1 || !matches!(name, "critic.wq" | "critic.wk" | "critic.wv")
            }
            Self::Mlp(..) => true,
        }
    }

    /// A workspace for `batch` rows.
    pub fn workspace(&self, batch: usize) -> CriticWs {
        let pass = match *self {
            Self::Attention(d, l) => Pass::Attention(d, l, Box::new(CriticAct::new(d, batch))),
            Self::Mlp(d, l) => Pass::Mlp(d, l, Box::new(MlpAct::new(d, batch))),
        };
        CriticWs { pass, halves: None }
    }
}

/// Activations and scratch of one critic pass; it carries the sizes and layout it was made
/// for, so a pass can never mix two critics. With two threads the twins run side by side
/// ([`super::twins`]) in two one-twin passes made on first use.
pub struct CriticWs {
    pass: Pass,
    halves: Option<Box<Halves<Pass>>>,
}

/// One pass over the critic of its dims and layout (all twins, or one twin's share).
enum Pass {
    Attention(CriticDims, CriticLayout, Box<CriticAct>),
    Mlp(MlpDims, MlpLayout, Box<MlpAct>),
}

impl Pass {
    fn twins(&self) -> usize {
        match self {
            Self::Attention(d, ..) => d.twins,
            Self::Mlp(d, ..) => d.twins,
        }
    }

    fn qv(&self) -> &[f32] {
        match self {
            Self::Attention(.., w) => &w.qv,
            Self::Mlp(.., w) => &w.qv,
        }
    }

    fn qv_mut(&mut self) -> &mut [f32] {
        match self {
            Self::Attention(.., w) => &mut w.qv,
            Self::Mlp(.., w) => &mut w.qv,
        }
    }

    fn kernel(&self) -> Option<super::bf16::Kernel> {
        match self {
            Self::Attention(.., w) => w.bf.kern,
            Self::Mlp(.., w) => w.bf.kern,
        }
    }

    fn set_kernel(&mut self, kern: Option<super::bf16::Kernel>) {
        match self {
            Self::Attention(.., w) => w.bf.kern = kern,
            Self::Mlp(.., w) => w.bf.kern = kern,
        }
    }

    /// Twin `j` of this (two-twin) pass as a one-twin pass into the same flat buffers.
    fn twin(&self, j: usize) -> Self {
        let mut half = match self {
            Self::Attention(d, l, w) => {
                let one = CriticDims { twins: 1, ..*d };
                Self::Attention(one, l.twin(*d, j), Box::new(CriticAct::new(one, w.batch)))
            }
            Self::Mlp(d, l, w) => {
                let one = MlpDims { twins: 1, ..*d };
                let lj = l.twin(d.agents, d.input(), d.hidden, j);
                Self::Mlp(one, lj, Box::new(MlpAct::new(one, w.batch)))
            }
        };
        half.set_kernel(self.kernel());
        half
    }

    /// Length of `down` `[A, B, D]`.
    fn down_len(&self) -> usize {
        match self {
            Self::Attention(d, _, w) => d.agents * w.batch * d.action,
            Self::Mlp(d, _, w) => d.agents * w.batch * d.action,
        }
    }

    /// (offset, length) of each tensor's share of this one-twin pass that gets a gradient
    /// (length 0: none; with one agent the attention's wq, wk, wv, and the MLP's unused tail).
    fn grad_ranges(&self) -> [(usize, usize); 9] {
        match self {
            Self::Attention(d, l, _) => {
                let mut r = l.twin_ranges(*d);
                if d.agents == 1 {
                    for x in &mut r[2..=4] {
                        x.1 = 0;
                    }
                }
                r
            }
            Self::Mlp(d, l, _) => {
                let mut r = [(0, 0); 9];
                r[..6].copy_from_slice(&l.twin_ranges(d.agents, d.input(), d.hidden));
                r
            }
        }
    }

    fn forward(&mut self, p: &[f32], s: &[f32], own: &[f32], others: &[f32], par: Parallelism) {
        match self {
            Self::Attention(d, l, w) => critic::forward(*d, l, p, s, own, others, w, par),
            Self::Mlp(d, l, w) => mlp_critic::forward(*d, l, p, s, own, others, w, par),
        }
    }

    fn backward(
        &mut self,
        p: &[f32],
        others: &[f32],
        dqv: &[f32],
        g: &mut [f32],
        par: Parallelism,
    ) {
        match self {
            Self::Attention(d, l, w) => critic::backward(*d, l, p, others, dqv, w, g, par),
            Self::Mlp(d, l, w) => mlp_critic::backward(*d, l, p, dqv, w, g, par),
        }
    }

    fn backward_to_own(
        &mut self,
        p: &[f32],
        others: &[f32],
        dqv: &[f32],
        down: &mut [f32],
        par: Parallelism,
    ) {
        match self {
            Self::Attention(d, l, w) => {
                critic::backward_to_own(*d, l, p, others, dqv, w, down, par);
            }
            Self::Mlp(d, l, w) => mlp_critic::backward_to_own(*d, l, p, dqv, w, down, par),
        }
    }
}

impl CriticWs {
    /// Q `[N, B]` of the last forward pass.
    pub fn qv(&self) -> &[f32] {
        self.pass.qv()
    }

    /// Route the large GEMMs of this workspace through a bf16 kernel (`None`: f32).
    pub fn set_bf16_kernel(&mut self, kern: Option<super::bf16::Kernel>) {
        self.pass.set_kernel(kern);
        self.halves = None;
    }

    /// The twin split of `par`, if it applies: the one-twin passes (made on first use) and
    /// the whole pass whose Q they fill.
    fn split(&mut self, par: Parallelism) -> Option<(&mut Halves<Pass>, &mut Pass)> {
        if !twins::splits(self.pass.twins(), par) {
            return None;
        }
        let pass = &mut self.pass;
        let h = self.halves.get_or_insert_with(|| {
            Box::new(Halves::new([pass.twin(0), pass.twin(1)], pass.down_len()))
        });
        Some((h, pass))
    }

    /// Q of every copy for state `s` `[B, S]`, `own` and `others` `[A, B, D]`: agent m's
    /// Q takes its own action from `own`, everybody else's from `others`.
    pub fn forward(&mut self, p: &[f32], s: &[f32], own: &[f32], others: &[f32], par: Parallelism) {
        let Some((h, pass)) = self.split(par) else {
            return self.pass.forward(p, s, own, others, par);
        };
        let none = Parallelism::None;
        h.forward(
            pass.qv_mut(),
            |a| a.forward(p, s, own, others, none),
            Pass::qv,
        );
    }

    /// Backward of the last forward pass from `dqv = ∂L/∂Q` `[N, B]` into the weight
    /// gradients `g` (overwritten; tensors without a gradient, see
    /// [`CriticNet::has_grad`], untouched).
    pub fn backward(
        &mut self,
        p: &[f32],
        others: &[f32],
        dqv: &[f32],
        g: &mut [f32],
        par: Parallelism,
    ) {
        let Some((h, _)) = self.split(par) else {
            return self.pass.backward(p, others, dqv, g, par);
        };
        let ranges = h.acts[1].grad_ranges();
        let none = Parallelism::None;
        h.backward(dqv, g, &ranges, |dq, a, g| {
            a.backward(p, others, dq, g, none);
        });
    }

    /// Backward of the last forward pass to the own actions only: `down` `[A, B, D]` =
    /// Σ_twins ∂L/∂own (overwritten); the critic weights are constants.
    pub fn backward_to_own(
        &mut self,
        p: &[f32],
        others: &[f32],
        dqv: &[f32],
        down: &mut [f32],
        par: Parallelism,
    ) {
        let Some((h, _)) = self.split(par) else {
            return self.pass.backward_to_own(p, others, dqv, down, par);
        };
        let none = Parallelism::None;
        h.backward_to_own(dqv, down, |dq, a, d| {
            a.backward_to_own(p, others, dq, d, none);
        });
    }
}
