//! Where the named tensors of an architecture's [`Shapes`] lie in the engine's flat buffers,
//! and the copies between those buffers and the candle [`ParamSet`]s. Everything that needs
//! an offset asks by tensor name, so reordering `shapes()` cannot silently shift a kernel
//! onto the wrong weights.

use std::ops::Range;

use crate::RlError;
use crate::nets::{ParamSet, Shapes};
use crate::optim::{update_in_place, with_f32};

/// The tensors of one `Shapes`, back to back in its order.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Layout {
    tensors: Vec<(String, Range<usize>)>,
    len: usize,
}

impl Layout {
    pub fn new(shapes: &Shapes) -> Self {
        let mut off = 0;
        let tensors = shapes
            .iter()
            .map(|(name, s)| {
                let n = s.iter().product::<usize>();
                off += n;
                (name.clone(), off - n..off)
            })
            .collect();
        Self { tensors, len: off }
    }

    /// Total number of values.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Name and range of each tensor, in `shapes` order (the order of a `ParamSet`'s vars
    /// and of [`crate::optim::Adam`]'s moments).
    pub fn tensors(&self) -> impl Iterator<Item = (&str, Range<usize>)> {
        self.tensors.iter().map(|(n, r)| (n.as_str(), r.clone()))
    }

    /// The range of tensor `name`.
    pub fn range(&self, name: &str) -> Result<Range<usize>, RlError> {
        self.tensors
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, r)| r.clone())
            .ok_or_else(|| RlError::Shape(format!("fused engine: no tensor '{name}'")))
    }

    /// The start of tensor `name`.
    pub fn offset(&self, name: &str) -> Result<usize, RlError> {
        Ok(self.range(name)?.start)
    }
}

/// Offsets of the six tensors of a three-layer MLP (`{prefix}.l1`, `.l2`, `.out`, weight
/// and bias each) in a flat buffer: the actors', and the MLP critics'
/// ([`super::mlp_critic`]).
#[derive(Debug, Clone, Copy)]
pub struct MlpLayout {
    pub w1: usize,
    pub b1: usize,
    pub w2: usize,
    pub b2: usize,
    pub w3: usize,
    pub b3: usize,
}

impl MlpLayout {
    /// Twin `j` of an MLP critic (`agents` copies per twin, input width `input`, `hidden`
    /// wide) as a one-twin critic in the same flat buffer: every offset at the twin's first
    /// copy (copies are twin-major).
    pub fn twin(&self, agents: usize, input: usize, hidden: usize, j: usize) -> Self {
        let c = j * agents;
        Self {
            w1: self.w1 + c * input * hidden,
            b1: self.b1 + c * hidden,
            w2: self.w2 + c * hidden * hidden,
            b2: self.b2 + c * hidden,
            w3: self.w3 + c * hidden,
            b3: self.b3 + c,
        }
    }

    /// (offset, length) of every tensor's share of one twin at this one-twin layout.
    pub fn twin_ranges(&self, agents: usize, input: usize, hidden: usize) -> [(usize, usize); 6] {
        let (a, h) = (agents, hidden);
        [
            (self.w1, a * input * h),
            (self.b1, a * h),
            (self.w2, a * h * h),
            (self.b2, a * h),
            (self.w3, a * h),
            (self.b3, a),
        ]
    }

    /// The MLP named `prefix` (`"actor"`, `"critic"`) in `l`.
    pub fn new(l: &Layout, prefix: &str) -> Result<Self, RlError> {
        let o = |t: &str| l.offset(&format!("{prefix}.{t}"));
        Ok(Self {
            w1: o("l1.w")?,
            b1: o("l1.b")?,
            w2: o("l2.w")?,
            b2: o("l2.b")?,
            w3: o("out.w")?,
            b3: o("out.b")?,
        })
    }
}

/// Copy a `ParamSet` into a flat buffer laid out by `layout` (each var by its name).
pub fn params_to_flat(p: &ParamSet, layout: &Layout, flat: &mut [f32]) -> Result<(), RlError> {
    for (name, v) in p.names.iter().zip(&p.vars) {
        let dst = &mut flat[layout.range(name)?];
        with_f32(v.as_tensor(), |src| {
            if src.len() == dst.len() {
                dst.copy_from_slice(src);
                Ok(())
            } else {
                Err(RlError::Shape(format!(
                    "{name}: {} values, expected {}",
                    src.len(),
                    dst.len()
                )))
            }
        })??;
    }
    Ok(())
}

/// Copy a flat buffer laid out by `layout` into the `Var`s of a `ParamSet`, in place.
pub fn flat_to_params(flat: &[f32], layout: &Layout, p: &ParamSet) -> Result<(), RlError> {
    for (name, v) in p.names.iter().zip(&p.vars) {
        let src = &flat[layout.range(name)?];
        if v.elem_count() != src.len() {
            return Err(RlError::Shape(format!("{name}: size mismatch")));
        }
        update_in_place(v.as_tensor(), |dst| dst.copy_from_slice(src))?;
    }
    Ok(())
}
