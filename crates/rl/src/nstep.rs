//! n-step transitions for the off-policy critics' targets (beyond the paper; `train.n_step`,
//! 1 = the paper's one-step target).
//!
//! A producer (`uavirs train`'s loop, a service worker) packs one one-step row per environment
//! copy and slot; [`NStep`] turns each copy's stream of them into rows whose reward is the
//! discounted sum of n rewards, `R = r_t + γ r_{t+1} + … + γ^{n−1} r_{t+n−1}`, whose next
//! state is `s_{t+n}`, and whose state, actions, behaviour log-probs and progress are slot
//! t's. The learner bootstraps such a row with γⁿ ([`crate::config::TrainConfig::bootstrap_discount`]).
//! The row layout does not change, so the replay, the wire and the checkpoints carry n-step
//! rows as they carry one-step rows.
//!
//! Windows never span an episode's end: the time limit resets the environment, so the last
//! n − 1 slots of every episode have no n-step successor of their own and are dropped (the
//! window that ends at the last slot carries the episode-end flag). The intermediate slots'
//! entropy terms are not added to R, as is usual for n-step SAC.

use crate::RlError;
use crate::api::TransitionLayout;

/// Per-copy windows of the last n one-step rows, allocated once.
pub struct NStep {
    layout: TransitionLayout,
    n: usize,
    /// γ⁰ … γ^{n−1}.
    discounts: Vec<f64>,
    /// `[copies][n][width]`: each copy's rows in slot order, oldest first.
    window: Vec<f32>,
    /// Rows held per copy.
    held: Vec<usize>,
    /// The completed n-step rows of the last [`NStep::push`].
    out: Vec<f32>,
}

impl NStep {
    pub fn new(
        layout: TransitionLayout,
        copies: usize,
        n: usize,
        gamma: f64,
    ) -> Result<Self, RlError> {
        if n == 0 {
            return Err(RlError::Config("n_step must be at least 1".into()));
        }
        Ok(Self {
            layout,
            n,
            discounts: (0..n).map(|k| gamma.powi(k as i32)).collect(),
            window: vec![0.0; copies * n * layout.width()],
            held: vec![0; copies],
            out: Vec::with_capacity(copies * layout.width()),
        })
    }

    /// Feed one slot's one-step rows, one per copy in copy order; returns the n-step rows this
    /// slot completed (at most one per copy, in copy order). With n = 1 these are the input.
    pub fn push(&mut self, rows: &[f32]) -> &[f32] {
        let w = self.layout.width();
        debug_assert_eq!(rows.len(), self.held.len() * w);
        self.out.clear();
        if self.n == 1 {
            self.out.extend_from_slice(rows);
            return &self.out;
        }
        for (c, row) in rows.chunks_exact(w).enumerate() {
            self.push_copy(c, row);
        }
        &self.out
    }

    fn push_copy(&mut self, c: usize, row: &[f32]) {
        let (w, n) = (self.layout.width(), self.n);
        let window = &mut self.window[c * n * w..(c + 1) * n * w];
        window[self.held[c] * w..(self.held[c] + 1) * w].copy_from_slice(row);
        self.held[c] += 1;
        if self.held[c] == n {
            self.emit(c);
            let window = &mut self.window[c * n * w..(c + 1) * n * w];
            window.copy_within(w.., 0);
            self.held[c] -= 1;
        }
        if row[self.layout.episode_end()] == 1.0 {
            self.held[c] = 0;
        }
    }

    /// Append the n-step row of copy `c`'s full window.
    fn emit(&mut self, c: usize) {
        let (l, n) = (self.layout, self.n);
        let w = l.width();
        let window = &self.window[c * n * w..(c + 1) * n * w];
        let (first, last) = (&window[..w], &window[(n - 1) * w..]);
        let start = self.out.len();
        self.out.extend_from_slice(first);
        let row = &mut self.out[start..];
        for (m, r) in row[l.rewards()].iter_mut().enumerate() {
            let sum: f64 = (0..n)
                .map(|k| self.discounts[k] * f64::from(window[k * w + l.rewards().start + m]))
                .sum();
            *r = sum as f32;
        }
        row[l.next_state()].copy_from_slice(&last[l.next_state()]);
        row[l.episode_end()] = last[l.episode_end()];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const L: TransitionLayout = TransitionLayout {
        state_dim: 1,
        agents: 2,
        action_dim: 1,
    };

    /// Copy `c`'s one-step row of slot `t`: state t, action t, rewards (t, 10 t), next state
    /// t + 1, progress t / 100, the end flag at `end`.
    fn row(c: usize, t: usize, end: bool) -> Vec<f32> {
        let mut r = vec![0.0; L.width()];
        let t = t as f32 + 1000.0 * c as f32;
        r[L.state()].fill(t);
        r[L.actions()].fill(t);
        r[L.rewards()].copy_from_slice(&[t, 10.0 * t]);
        r[L.next_state()].fill(t + 1.0);
        r[L.behaviour_logp()].fill(-t);
        r[L.episode_end()] = f32::from(u8::from(end));
        r[L.progress()] = t / 100_000.0;
        r
    }

    fn slot(copies: usize, t: usize, end: bool) -> Vec<f32> {
        (0..copies).flat_map(|c| row(c, t, end)).collect()
    }

    #[test]
    fn one_step_passes_rows_through() {
        let mut ns = NStep::new(L, 2, 1, 0.9).unwrap();
        let input = slot(2, 3, false);
        assert_eq!(ns.push(&input), &input[..]);
    }

    /// Three copies, n = 3, γ = 0.5, episodes of 5 slots: every copy emits from its third slot
    /// on, with slot t's state and actions, the discounted sum of slots t..t+2's rewards and
    /// slot t+2's next state; the window ending at the last slot carries the end flag and the
    /// next episode starts a fresh window.
    #[test]
    fn windows_sum_discounted_rewards_and_stop_at_the_episode_end() {
        let (copies, n, gamma, slots) = (3, 3, 0.5, 5);
        let mut ns = NStep::new(L, copies, n, gamma).unwrap();
        let mut emitted = Vec::new();
        for episode in 0..2 {
            for t in 0..slots {
                let input = slot(copies, episode * slots + t, t + 1 == slots);
                let out = ns.push(&input).to_vec();
                let expect_rows = if t + 1 >= n { copies } else { 0 };
                assert_eq!(
                    out.len(),
                    expect_rows * L.width(),
                    "episode {episode} slot {t}"
                );
                emitted.extend(out.chunks_exact(L.width()).map(<[f32]>::to_vec));
            }
        }
        assert_eq!(emitted.len(), 2 * (slots - n + 1) * copies);
        for (i, r) in emitted.iter().enumerate() {
            let (episode, k, c) = (i / (copies * 3), i / copies % 3, i % copies);
            let t0 = episode * slots + k;
            let first = row(c, t0, false);
            assert_eq!(r[L.state()], first[L.state()]);
            assert_eq!(r[L.actions()], first[L.actions()]);
            assert_eq!(r[L.behaviour_logp()], first[L.behaviour_logp()]);
            assert_eq!(r[L.progress()], first[L.progress()]);
            let base = (t0 + 1000 * c) as f32;
            let sum = base + 0.5 * (base + 1.0) + 0.25 * (base + 2.0);
            assert_eq!(r[L.rewards()], [sum, 10.0 * sum]);
            assert_eq!(r[L.next_state()], [base + 3.0]);
            let last_of_episode = k == slots - n;
            assert_eq!(r[L.episode_end()], f32::from(u8::from(last_of_episode)));
        }
    }

    #[test]
    fn zero_steps_is_refused() {
        assert!(NStep::new(L, 1, 0, 0.9).is_err());
    }
}
