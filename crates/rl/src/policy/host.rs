//! The actor's batch-1 forward on the host: plain mat-vecs over copied weights, with AVX-512
//! and AVX2 compilations of the same loop.

use crate::RlError;
use crate::nets::{self, ParamSet, TanhActorArch};

/// The actor's weights on the host, for the batch-1 forward (three small mat-vecs per agent:
/// at batch 1 candle's per-op tensor overhead is most of the cost).
pub(super) struct HostActor {
    /// `[agents, in, out]` weights and `[agents, out]` biases of the three layers.
    layers: [(Vec<f32>, Vec<f32>, usize, usize); 3],
    /// MAPPO's log σ `[agents, action_dim]`, clamped as the tensor path does (else empty).
    pub(super) log_std: Vec<f32>,
    h1: Vec<f32>,
    h2: Vec<f32>,
    pub(super) out: Vec<f32>,
    /// The noise of one explore call.
    pub(super) eps: Vec<f32>,
}

impl HostActor {
    pub(super) fn new(params: &ParamSet, arch: TanhActorArch) -> Result<Self, RlError> {
        let host = |name: &str| -> Result<Vec<f32>, RlError> {
            Ok(params
                .get(name)?
                .as_tensor()
                .flatten_all()?
                .to_vec1::<f32>()?)
        };
        let layer = |name: &str| -> Result<(Vec<f32>, Vec<f32>, usize, usize), RlError> {
            let d = params.get(&format!("{name}.w"))?.dims().to_vec();
            let (w, b) = (host(&format!("{name}.w"))?, host(&format!("{name}.b"))?);
            Ok((w, b, d[1], d[2]))
        };
        // MAPPO's state-independent log σ (GaussianActorArch); tanh actors have none.
        let log_std = if params.names.iter().any(|n| n == "actor.log_std") {
            host("actor.log_std")?
                .into_iter()
                .map(|x| x.clamp(nets::GAUSSIAN_LOG_STD_MIN, nets::GAUSSIAN_LOG_STD_MAX))
                .collect()
        } else {
            Vec::new()
        };
        let layers = [layer("actor.l1")?, layer("actor.l2")?, layer("actor.out")?];
        let out = layers[2].3;
        Ok(Self {
            layers,
            log_std,
            h1: vec![0.0; arch.hidden],
            h2: vec![0.0; arch.hidden],
            out: vec![0.0; out],
            eps: Vec::new(),
        })
    }

    /// Head output of agent `k` for one observation, into `self.out`.
    pub(super) fn forward(&mut self, k: usize, obs: &[f32]) {
        let [l1, l2, l3] = &self.layers;
        matvec(l1, k, obs, &mut self.h1, true);
        matvec(l2, k, &self.h1, &mut self.h2, true);
        matvec(l3, k, &self.h2, &mut self.out, false);
    }
}

/// `y = x W_k + b_k` (optionally ReLU) for copy `k` of a stacked `[copies, in, out]` layer,
/// summed over the inputs in order (row-major axpys: the inner loop vectorises). Runs an
/// AVX-512 (or AVX2) compilation of the same loop when the CPU has it: no FMA contraction, the
/// same order of operations, so every build gives the same bits.
fn matvec(
    layer: &(Vec<f32>, Vec<f32>, usize, usize),
    k: usize,
    x: &[f32],
    y: &mut [f32],
    relu: bool,
) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU supports AVX-512F (checked above).
            return unsafe { matvec_avx512(layer, k, x, y, relu) };
        }
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2 (checked above).
            return unsafe { matvec_avx2(layer, k, x, y, relu) };
        }
    }
    matvec_generic(layer, k, x, y, relu);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn matvec_avx512(
    layer: &(Vec<f32>, Vec<f32>, usize, usize),
    k: usize,
    x: &[f32],
    y: &mut [f32],
    relu: bool,
) {
    matvec_generic(layer, k, x, y, relu);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn matvec_avx2(
    layer: &(Vec<f32>, Vec<f32>, usize, usize),
    k: usize,
    x: &[f32],
    y: &mut [f32],
    relu: bool,
) {
    matvec_generic(layer, k, x, y, relu);
}

#[inline(always)]
fn matvec_generic(
    layer: &(Vec<f32>, Vec<f32>, usize, usize),
    k: usize,
    x: &[f32],
    y: &mut [f32],
    relu: bool,
) {
    let (w, b, fan_in, fan_out) = (&layer.0, &layer.1, layer.2, layer.3);
    let w = &w[k * fan_in * fan_out..(k + 1) * fan_in * fan_out];
    y.copy_from_slice(&b[k * fan_out..(k + 1) * fan_out]);
    for (xi, row) in x.iter().zip(w.chunks_exact(fan_out)) {
        for (yj, wij) in y.iter_mut().zip(row) {
            *yj += xi * wij;
        }
    }
    if relu {
        for v in y.iter_mut() {
            *v = v.max(0.0);
        }
    }
}
