//! IRS phase-control policies (docs/model.md §4): geometric (the paper's Eq. (21)), Wu & Zhang's
//! CSI alignment (continuous and b-bit by element-wise alternating optimisation), random, and a
//! secrecy-aware coordinate ascent on R_U − max_e R_E. [`CsiEstimator`] gives
//! the CSI policy an imperfect view of the channel: estimation error and delay.

use num_complex::Complex64;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::channel::{Channels, IrsGeometry, LinkParams, complex_normal};
use crate::config::IrsConfig;
use crate::math::{V3, cis};

const TWO_PI: f64 = 2.0 * std::f64::consts::PI;

/// Wrap an angle into [0, 2π).
pub(crate) fn wrap_phase(w: f64) -> f64 {
    let r = w.rem_euclid(TWO_PI);
    if r >= TWO_PI { 0.0 } else { r }
}

/// Eq. (21): cancel the LoS phase of every cascaded element towards the user, from positions
/// only. `u_a` points from the IRS to the VAA, `u_u` from the IRS to the user.
pub fn geometric(irs: &IrsGeometry, k: f64, u_a: V3, u_u: V3, out: &mut [f64]) {
    let (sr, sc) = (u_a[0] + u_u[0], u_a[1] + u_u[1]);
    for r in 0..irs.rows {
        for c in 0..irs.cols {
            let w = k * irs.spacing * (r as f64 * sr + c as f64 * sc);
            out[r * irs.cols + c] = wrap_phase(w);
        }
    }
}

/// Continuous CSI alignment: w_s = arg(h_AU) − arg(h_AR,s h_RU,s).
pub fn csi_continuous(ch: &Channels, node: usize, out: &mut [f64]) {
    csi_continuous_for(ch.direct(node), ch.cascade(node), out);
}

/// [`csi_continuous`] on given (e.g. estimated) direct and cascade coefficients.
pub(crate) fn csi_continuous_for(direct: Complex64, cascade: &[Complex64], out: &mut [f64]) {
    let direct = direct.arg();
    for (w, h) in out.iter_mut().zip(cascade) {
        *w = wrap_phase(direct - h.arg());
    }
}

/// b-bit CSI: round the continuous solution to the 2^b levels {2πi/2^b}, then set each
/// element in turn to its best level with the others fixed, until a sweep changes nothing.
pub(crate) fn csi_discrete(ch: &Channels, node: usize, bits: u32, out: &mut [f64]) {
    csi_discrete_for(ch.direct(node), ch.cascade(node), bits, out);
}

/// [`csi_discrete`] on given (e.g. estimated) direct and cascade coefficients.
pub(crate) fn csi_discrete_for(
    direct: Complex64,
    cascade: &[Complex64],
    bits: u32,
    out: &mut [f64],
) {
    csi_continuous_for(direct, cascade, out);
    if bits == 0 {
        return;
    }
    let levels = 1usize << bits;
    let step = TWO_PI / levels as f64;
    let mut total = direct;
    for (w, h) in out.iter_mut().zip(cascade) {
        let i = ((*w / step).round() as usize) % levels;
        *w = i as f64 * step;
        total += h * phasor(*w);
    }
    // Each accepted change strictly increases |total|, so this terminates; the cap is a guard.
    for _ in 0..1000 {
        let mut changed = false;
        for (w, h) in out.iter_mut().zip(cascade) {
            let others = total - h * phasor(*w);
            let (mut best_w, mut best) = (*w, (others + h * phasor(*w)).norm_sqr());
            for l in 0..levels {
                let cand = l as f64 * step;
                let v = (others + h * phasor(cand)).norm_sqr();
                if v > best * (1.0 + 1e-12) {
                    best = v;
                    best_w = cand;
                }
            }
            if best_w != *w {
                *w = best_w;
                changed = true;
            }
            total = others + h * phasor(*w);
        }
        if !changed {
            break;
        }
    }
}

/// Uniform random phases (the lower bound of Fig. 8).
pub fn random<R: Rng + ?Sized>(rng: &mut R, out: &mut [f64]) {
    for w in out {
        *w = rng.random_range(0.0..TWO_PI);
    }
}

/// Secrecy-aware phases: coordinate ascent on R_U − max_e R_E over `levels` candidate phases
/// per element, `sweeps` sweeps, starting from `out` (the caller passes the geometric
/// solution). Only moves that raise the objective are kept, so the result is never worse
/// than the start. `sums` is scratch space of one amplitude per node.
pub(crate) fn secrecy_ascent(
    ch: &Channels,
    p: &LinkParams,
    d_int: f64,
    sweeps: usize,
    levels: usize,
    sums: &mut Vec<Complex64>,
    out: &mut [f64],
) {
    let nodes = ch.nodes();
    sums.clear();
    sums.extend((0..nodes).map(|g| ch.combined(g, out)));
    let snr = 4.0 * std::f64::consts::PI * p.eta * p.total_power / (p.noise * d_int);
    let objective = |sums: &[Complex64]| secrecy_objective(sums, snr);
    let mut current = objective(sums);
    let step = TWO_PI / levels as f64;
    for _ in 0..sweeps {
        let mut improved = false;
        for s in 0..out.len() {
            let old = phasor(out[s]);
            let (mut best_w, mut best_val) = (out[s], current);
            for l in 1..levels {
                let cand = wrap_phase(out[s] + l as f64 * step);
                let delta = phasor(cand) - old;
                for (g, sum) in sums.iter_mut().enumerate() {
                    *sum += ch.cascade(g)[s] * delta;
                }
                let v = objective(sums);
                for (g, sum) in sums.iter_mut().enumerate() {
                    *sum -= ch.cascade(g)[s] * delta;
                }
                if v > best_val + 1e-12 * best_val.abs() {
                    best_val = v;
                    best_w = cand;
                }
            }
            if best_w != out[s] {
                let delta = phasor(best_w) - old;
                for (g, sum) in sums.iter_mut().enumerate() {
                    *sum += ch.cascade(g)[s] * delta;
                }
                out[s] = best_w;
                current = best_val;
                improved = true;
            }
        }
        if !improved {
            break;
        }
    }
}

/// What the `csi` policy knows of one node's channel (config `irs.csi_error_variance`,
/// `irs.csi_delay_slots`): the true channel of `delay` slots ago plus estimation error
/// e ~ CN(0, σ_e² · mean |h|²) per coefficient, the mean taken over the node's cascade
/// coefficients for those and |h_Ag|² for the direct one.
///
/// The error draws come from their own stream of the copy's seed, so a copy's flights,
/// ground mobility and fading are the same with and without estimation error: conditions
/// compare on identical channels. With σ_e² = 0 nothing is drawn. The history restarts with
/// every episode; until `delay` slots are stored the oldest one stands in.
#[derive(Debug, Clone)]
pub struct CsiEstimator {
    variance: f64,
    delay: usize,
    rng: ChaCha8Rng,
    /// Ring of `delay + 1` channels, each `stride` = N_S cascade coefficients then the direct.
    ring: Vec<Complex64>,
    stride: usize,
    /// Next slot written.
    head: usize,
    /// Channels stored since the episode began (at most `delay + 1`).
    stored: usize,
    episode: Option<u64>,
    estimate: Vec<Complex64>,
}

impl CsiEstimator {
    /// Stream of the estimation errors: above every copy's own stream (copies use 0, 1, ...).
    const ERROR_STREAM: u64 = 1 << 63;

    /// For copy `copy` of run `seed`, an IRS of `n_s` elements.
    pub fn new(cfg: &IrsConfig, n_s: usize, seed: u64, copy: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(Self::ERROR_STREAM | copy);
        let stride = n_s + 1;
        let zero = Complex64::new(0.0, 0.0);
        Self {
            variance: cfg.csi_error_variance,
            delay: cfg.csi_delay_slots,
            rng,
            ring: vec![zero; (cfg.csi_delay_slots + 1) * stride],
            stride,
            head: 0,
            stored: 0,
            episode: None,
            estimate: vec![zero; stride],
        }
    }

    /// Store this slot's true channel of `node` (slot `slot` of episode `episode`) and return
    /// the IRS's estimate as (direct, cascade). No allocation.
    pub fn observe(
        &mut self,
        ch: &Channels,
        node: usize,
        episode: u64,
        slot: usize,
    ) -> (Complex64, &[Complex64]) {
        let n_s = self.stride - 1;
        debug_assert_eq!(ch.elements(), n_s);
        if slot == 0 || self.episode != Some(episode) {
            self.episode = Some(episode);
            self.head = 0;
            self.stored = 0;
        }
        let len = self.delay + 1;
        let row = &mut self.ring[self.head * self.stride..(self.head + 1) * self.stride];
        row[..n_s].copy_from_slice(ch.cascade(node));
        row[n_s] = ch.direct(node);
        self.head = (self.head + 1) % len;
        self.stored = (self.stored + 1).min(len);
        // The oldest stored channel: `delay` slots ago once the ring is full.
        let oldest = (self.head + len - self.stored) % len;
        self.estimate
            .copy_from_slice(&self.ring[oldest * self.stride..(oldest + 1) * self.stride]);
        if self.variance > 0.0 {
            let (cascade, direct) = self.estimate.split_at_mut(n_s);
            let mean = cascade.iter().map(|h| h.norm_sqr()).sum::<f64>() / n_s.max(1) as f64;
            let sd = (self.variance * mean).sqrt();
            for h in cascade.iter_mut() {
                *h += complex_normal(&mut self.rng) * sd;
            }
            let sd = (self.variance * direct[0].norm_sqr()).sqrt();
            direct[0] += complex_normal(&mut self.rng) * sd;
        }
        (self.estimate[n_s], &self.estimate[..n_s])
    }
}

/// log2(1 + snr |S_U|²) − max_e log2(1 + snr |S_e|²): R_sec / B.
fn secrecy_objective(sums: &[Complex64], snr: f64) -> f64 {
    let user = (1.0 + snr * sums[0].norm_sqr()).log2();
    let worst = sums[1..]
        .iter()
        .map(|s| (1.0 + snr * s.norm_sqr()).log2())
        .fold(f64::NEG_INFINITY, f64::max);
    if worst.is_finite() {
        user - worst
    } else {
        user
    }
}

#[inline]
fn phasor(w: f64) -> Complex64 {
    let (c, s) = cis(w);
    Complex64::new(c, s)
}
