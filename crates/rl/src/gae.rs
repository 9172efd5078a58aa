//! Generalised advantage estimation (Schulman et al. 2016) over interleaved rollout segments.
//!
//! On-policy rows reach the learner from many environment copies at once: one copy's rows
//! arrive in time order, but rows of different copies and workers interleave arbitrarily.
//! [`SegmentLinker`] recovers each copy's trajectory without being told which copy a row came
//! from: the successor of row `i` is the first later row whose `state` equals, bit for bit,
//! row `i`'s `next_state` (the same normalised observation written twice by the worker).
//! Rows with `episode_end` set are never linked, so GAE segments stop at episode ends.
//!
//! [`gae`] then runs the λ-recursion backwards over arrival order. Every row bootstraps with
//! V(s'): an episode end is a time limit, not a terminal (docs/model.md §8; treating it as
//! terminal would bias every value towards zero near the end of an episode), and a row whose
//! successor never arrived (the rollout was cut) is truncated the same way — its advantage is the
//! one-step TD error, which is exact in expectation given V.

use std::collections::HashMap;

use crate::RlError;

/// FNV-1a over the bit patterns of a state vector: the key that links a row to its successor.
fn state_key(state: &[f32]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for x in state {
        for b in x.to_bits().to_le_bytes() {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
    }
    h
}

fn same_bits(a: &[f32], b: &[f32]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
}

/// Incrementally links rows of interleaved trajectories to their successors.
///
/// Feed rows in arrival order with [`SegmentLinker::push`]; [`SegmentLinker::successors`] holds,
/// for every row pushed, the index of the same copy's next row (or `None`: episode end, or the
/// successor has not arrived). Each row is looked up once in a hash map: O(1) per row.
#[derive(Debug, Default, Clone)]
pub struct SegmentLinker {
    /// Open tails: key of a row's `next_state` → that row, waiting for its successor.
    open: HashMap<u64, usize>,
    successors: Vec<Option<usize>>,
    /// Open tails that lost their slot to a later row with an identical `next_state`.
    collisions: u64,
}

impl SegmentLinker {
    pub fn new() -> Self {
        Self::default()
    }

    /// Register row number `successors().len()`. `states(i)` must return the `(state,
    /// next_state)` of any earlier row `i`, so a hash hit is confirmed on the real bits.
    pub fn push<'a, F>(
        &mut self,
        state: &[f32],
        next_state: &[f32],
        episode_end: bool,
        states: F,
    ) -> usize
    where
        F: Fn(usize) -> (&'a [f32], &'a [f32]),
    {
        let row = self.successors.len();
        self.successors.push(None);
        let key = state_key(state);
        if let Some(&prev) = self.open.get(&key)
            && same_bits(states(prev).1, state)
        {
            self.successors[prev] = Some(row);
            self.open.remove(&key);
        }
        if !episode_end && self.open.insert(state_key(next_state), row).is_some() {
            // Two open rows expect the same next state (identical copies): the older one is
            // truncated (bootstrapped) rather than risk linking it to the wrong trajectory.
            self.collisions += 1;
        }
        row
    }

    pub fn successors(&self) -> &[Option<usize>] {
        &self.successors
    }

    /// Rows whose successor slot was taken by an identical later row (see [`Self::push`]).
    #[cfg(test)]
    pub fn collisions(&self) -> u64 {
        self.collisions
    }

    pub fn len(&self) -> usize {
        self.successors.len()
    }

    pub fn clear(&mut self) {
        self.open.clear();
        self.successors.clear();
    }
}

/// Per-row, per-agent inputs of GAE; every slice is `[rows, agents]` row-major except
/// `successors` (`[rows]`).
#[derive(Debug, Clone, Copy)]
pub struct GaeInput<'a> {
    pub agents: usize,
    pub rewards: &'a [f32],
    /// V(s_t) for each agent's value head.
    pub values: &'a [f32],
    /// V(s'_t): always used (time-limit episode ends and cut segments bootstrap).
    pub next_values: &'a [f32],
    /// Same copy's next row, strictly later; `None` ends the λ-recursion at this row.
    pub successors: &'a [Option<usize>],
}

/// Writes advantages `A_t = δ_t + γλ A_{succ(t)}` with `δ_t = r_t + γ V(s'_t) − V(s_t)` and the
/// value targets (λ-returns) `R_t = A_t + V(s_t)` into `advantages` and `returns`
/// (`[rows, agents]`).
pub fn gae(
    input: GaeInput<'_>,
    gamma: f32,
    lambda: f32,
    advantages: &mut [f32],
    returns: &mut [f32],
) -> Result<(), RlError> {
    let rows = input.successors.len();
    let n = rows * input.agents;
    for (name, len) in [
        ("rewards", input.rewards.len()),
        ("values", input.values.len()),
        ("next_values", input.next_values.len()),
        ("advantages", advantages.len()),
        ("returns", returns.len()),
    ] {
        if len != n {
            return Err(RlError::Shape(format!(
                "gae: {name} has {len} entries, expected {rows} rows x {} agents",
                input.agents
            )));
        }
    }
    let m = input.agents;
    // Successors are strictly later, so a backward sweep sees A_{succ(t)} before A_t.
    for t in (0..rows).rev() {
        let next = match input.successors[t] {
            Some(j) if j > t && j < rows => Some(j),
            Some(j) => {
                return Err(RlError::Shape(format!(
                    "gae: successor {j} of row {t} is not a later row of {rows}"
                )));
            }
            None => None,
        };
        for k in 0..m {
            let i = t * m + k;
            let delta = input.rewards[i] + gamma * input.next_values[i] - input.values[i];
            let tail = next.map_or(0.0, |j| gamma * lambda * advantages[j * m + k]);
            advantages[i] = delta + tail;
            returns[i] = advantages[i] + input.values[i];
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// One agent, one copy: an episode of 3 rows ending by time limit, then a 1-row episode
    /// cut by the end of the rollout. Hand-computed with γ = 0.5, λ = 0.5.
    #[test]
    fn gae_matches_hand_computation_with_time_limit_bootstrap() {
        let rewards = [1.0, 2.0, 3.0, 4.0];
        let values = [0.5, 1.0, 1.5, 2.0];
        let next_values = [1.0, 1.5, 10.0, 3.0]; // V(s'_2) = 10: time limit, still bootstrapped
        let successors = [Some(1), Some(2), None, None];
        let (mut adv, mut ret) = ([0.0; 4], [0.0; 4]);
        let input = GaeInput {
            agents: 1,
            rewards: &rewards,
            values: &values,
            next_values: &next_values,
            successors: &successors,
        };
        gae(input, 0.5, 0.5, &mut adv, &mut ret).unwrap();
        // δ = r + 0.5 V' − V: [1.0, 1.75, 6.5, 3.5]
        // A_2 = 6.5; A_1 = 1.75 + 0.25·6.5 = 3.375; A_0 = 1.0 + 0.25·3.375 = 1.84375; A_3 = 3.5
        let expected = [1.84375, 3.375, 6.5, 3.5];
        for (a, e) in adv.iter().zip(expected) {
            assert!((a - e).abs() < 1e-6, "{adv:?}");
        }
        for t in 0..4 {
            assert!((ret[t] - (expected[t] + values[t])).abs() < 1e-6);
        }
    }

    #[test]
    fn gae_is_per_agent_and_follows_interleaved_successors() {
        // Two copies interleaved: rows 0,2 are copy A (t0,t1), rows 1,3 copy B. Two agents.
        let rewards = [1.0, 0.0, 0.0, 1.0, 2.0, 0.0, 0.0, 2.0];
        let zeros = [0.0; 8];
        let successors = [Some(2), Some(3), None, None];
        let (mut adv, mut ret) = ([0.0; 8], [0.0; 8]);
        let input = GaeInput {
            agents: 2,
            rewards: &rewards,
            values: &zeros,
            next_values: &zeros,
            successors: &successors,
        };
        gae(input, 1.0, 1.0, &mut adv, &mut ret).unwrap();
        // With V = 0 and γλ = 1, A is the reward-to-go of each copy and agent.
        assert_eq!(adv, [3.0, 0.0, 0.0, 3.0, 2.0, 0.0, 0.0, 2.0]);
    }

    #[test]
    fn gae_rejects_bad_shapes_and_backward_links() {
        let one = [0.0];
        let input = GaeInput {
            agents: 1,
            rewards: &one,
            values: &one,
            next_values: &one,
            successors: &[Some(0)],
        };
        let (mut a, mut r) = ([0.0], [0.0]);
        assert!(gae(input, 0.9, 0.9, &mut a, &mut r).is_err());
        let mut short = [0.0; 0];
        let input = GaeInput {
            successors: &[None],
            ..input
        };
        assert!(gae(input, 0.9, 0.9, &mut short, &mut r).is_err());
    }

    #[test]
    fn linker_recovers_copies_and_cuts_at_episode_end() {
        // Copy A: s=1 → 2 → 3 (end) ; copy B: s=10 → 11 → 12 ; arriving time-major, interleaved.
        let rows: Vec<([f32; 1], [f32; 1], bool)> = vec![
            ([1.0], [2.0], false),
            ([10.0], [11.0], false),
            ([2.0], [3.0], true),
            ([11.0], [12.0], false),
            ([3.5], [4.0], false), // A's next episode: not linked to the end row
            ([12.0], [13.0], false),
        ];
        let mut linker = SegmentLinker::new();
        for (s, s2, end) in &rows {
            linker.push(s, s2, *end, |i| (&rows[i].0[..], &rows[i].1[..]));
        }
        assert_eq!(
            linker.successors(),
            &[Some(2), Some(3), None, Some(5), None, None]
        );
        assert_eq!(linker.collisions(), 0);
    }

    #[test]
    fn linker_truncates_on_identical_open_tails() {
        let rows: Vec<([f32; 1], [f32; 1])> = vec![([0.0], [1.0]), ([0.5], [1.0]), ([1.0], [2.0])];
        let mut linker = SegmentLinker::new();
        for (s, s2) in &rows {
            linker.push(s, s2, false, |i| (&rows[i].0[..], &rows[i].1[..]));
        }
        assert_eq!(linker.successors(), &[None, Some(2), None]);
        assert_eq!(linker.collisions(), 1);
    }
}
