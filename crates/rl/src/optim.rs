//! In-place Adam and Polyak averaging over candle `Var` storage.
//!
//! candle-nn's AdamW builds several new tensors per parameter per step and hides its moment
//! buffers (so they cannot be checkpointed). Here the moments live in flat `Vec<f32>`s and the
//! parameter is updated in place through an [`candle_core::InplaceOp1`]: no allocation per step.

use candle_core::backprop::GradStore;
use candle_core::{CpuStorage, Layout, Storage, Tensor};

use crate::RlError;
use crate::nets::ParamSet;

/// Run `f` on the contiguous f32 data of a CPU tensor.
pub fn with_f32<R>(t: &Tensor, f: impl FnOnce(&[f32]) -> R) -> Result<R, RlError> {
    let t = if t.is_contiguous() {
        t.clone()
    } else {
        t.contiguous()?
    };
    let (storage, layout) = t.storage_and_layout();
    let (start, end) = layout
        .contiguous_offsets()
        .ok_or_else(|| RlError::Shape("tensor not contiguous".into()))?;
    match &*storage {
        Storage::Cpu(CpuStorage::F32(v)) => Ok(f(&v[start..end])),
        _ => Err(RlError::Shape("expected an f32 CPU tensor".into())),
    }
}

/// An in-place update of one parameter tensor given a closure over its data.
struct InPlace<F: Fn(&mut [f32])>(F);

impl<F: Fn(&mut [f32])> candle_core::InplaceOp1 for InPlace<F> {
    fn name(&self) -> &'static str {
        "uavirs-inplace"
    }
    fn cpu_fwd(&self, storage: &mut CpuStorage, layout: &Layout) -> candle_core::Result<()> {
        let (start, end) = layout
            .contiguous_offsets()
            .ok_or_else(|| candle_core::Error::Msg("parameter not contiguous".into()))?;
        match storage {
            CpuStorage::F32(v) => {
                (self.0)(&mut v[start..end]);
                Ok(())
            }
            _ => Err(candle_core::Error::Msg("expected f32 parameter".into())),
        }
    }
}

/// Apply `f` to the data of `t` in place.
pub fn update_in_place(t: &Tensor, f: impl Fn(&mut [f32])) -> Result<(), RlError> {
    t.inplace_op1(&InPlace(f))?;
    Ok(())
}

/// Adam (Kingma & Ba) with bias correction, no weight decay, state in flat buffers.
#[derive(Debug, Clone)]
pub struct Adam {
    pub lr: f32,
    pub beta1: f32,
    pub beta2: f32,
    pub eps: f32,
    pub step: u64,
    /// First and second moments, one buffer per parameter tensor.
    pub m: Vec<Vec<f32>>,
    pub v: Vec<Vec<f32>>,
}

impl Adam {
    pub fn new(params: &ParamSet, lr: f64) -> Self {
        let sizes: Vec<usize> = params.vars.iter().map(|v| v.elem_count()).collect();
        Self {
            lr: lr as f32,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            step: 0,
            m: sizes.iter().map(|&n| vec![0.0; n]).collect(),
            v: sizes.iter().map(|&n| vec![0.0; n]).collect(),
        }
    }

    /// One step on every parameter that has a gradient in `grads` (others are untouched).
    pub fn step(&mut self, params: &ParamSet, grads: &GradStore) -> Result<(), RlError> {
        self.step += 1;
        let t = self.step as i32;
        let bc1 = 1.0 - self.beta1.powi(t);
        let bc2 = 1.0 - self.beta2.powi(t);
        let (b1, b2, eps) = (self.beta1, self.beta2, self.eps);
        let step_size = self.lr / bc1;
        let inv_sqrt_bc2 = 1.0 / bc2.sqrt();
        for (i, var) in params.vars.iter().enumerate() {
            let Some(g) = grads.get(var.as_tensor()) else {
                continue;
            };
            let m = std::cell::RefCell::new(&mut self.m[i]);
            let v = std::cell::RefCell::new(&mut self.v[i]);
            with_f32(g, |g| {
                update_in_place(var.as_tensor(), |p| {
                    let mut m = m.borrow_mut();
                    let mut v = v.borrow_mut();
                    for (((p, &g), m), v) in p.iter_mut().zip(g).zip(m.iter_mut()).zip(v.iter_mut())
                    {
                        *m = b1 * *m + (1.0 - b1) * g;
                        *v = b2 * *v + (1.0 - b2) * g * g;
                        *p -= step_size * *m / ((*v).sqrt() * inv_sqrt_bc2 + eps);
                    }
                })
            })??;
        }
        Ok(())
    }

    /// Flat state for checkpoints: `[step, m..., v...]` as f32 (step as two u32 halves).
    pub fn to_flat(&self) -> Vec<f32> {
        let mut out = Vec::with_capacity(2 + 2 * self.m.iter().map(Vec::len).sum::<usize>());
        out.push(f32::from_bits(self.step as u32));
        out.push(f32::from_bits((self.step >> 32) as u32));
        for b in self.m.iter().chain(&self.v) {
            out.extend_from_slice(b);
        }
        out
    }

    pub fn load_flat(&mut self, flat: &[f32]) -> Result<(), RlError> {
        let n: usize = self.m.iter().map(Vec::len).sum::<usize>() * 2 + 2;
        if flat.len() != n {
            return Err(RlError::Shape(format!(
                "optimiser state has {} values, expected {n}",
                flat.len()
            )));
        }
        self.step = u64::from(flat[0].to_bits()) | (u64::from(flat[1].to_bits()) << 32);
        let mut off = 2;
        for b in self.m.iter_mut().chain(self.v.iter_mut()) {
            let len = b.len();
            b.copy_from_slice(&flat[off..off + len]);
            off += len;
        }
        Ok(())
    }
}

/// Polyak averaging in place: target ← (1 − τ) target + τ source.
pub fn polyak(target: &ParamSet, source: &ParamSet, tau: f32) -> Result<(), RlError> {
    target.check_same(source)?;
    for (t, s) in target.vars.iter().zip(&source.vars) {
        with_f32(s.as_tensor(), |s| {
            update_in_place(t.as_tensor(), |t| {
                for (t, &s) in t.iter_mut().zip(s) {
                    *t = (1.0 - tau) * *t + tau * s;
                }
            })
        })??;
    }
    Ok(())
}
