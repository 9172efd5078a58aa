//! When to update and when to publish: the two rules every training loop shares.
//!
//! `uavirs train` (the single-process [`crate::trainer::Trainer`]) and `learner serve` (the
//! service's training thread) both keep updates ≈ replay_ratio × inserted transitions and
//! refresh the acting policy every `publish_every` updates; they use these two types so the
//! rules cannot drift apart.

/// Keeps updates ≈ `replay_ratio` × transitions inserted while the learner is ready.
///
/// Credit accrues only for transitions inserted once the learner is ready, and starts at zero
/// in each process, so a resumed run whose replay starts empty does not burst through the
/// updates it "owes" for data it no longer holds (sheeprl PR #280).
#[derive(Debug, Clone)]
pub struct RateLimiter {
    ratio: f64,
    credit: f64,
}

impl RateLimiter {
    pub fn new(ratio: f64) -> Self {
        Self { ratio, credit: 0.0 }
    }

    /// Counts `rows` inserted transitions; `ready`: the learner is ready after the insert.
    pub fn inserted(&mut self, rows: usize, ready: bool) {
        if ready {
            self.credit += self.ratio * rows as f64;
        }
    }

    /// Whether an update is due (an off-policy learner; on-policy ones update when ready).
    pub fn due(&self) -> bool {
        self.credit >= 1.0
    }

    /// Counts one update made.
    pub fn spend(&mut self) {
        self.credit -= 1.0;
    }
}

/// Publishes the acting policy every `every` updates (counted from the last publication).
#[derive(Debug, Clone)]
pub struct PublishSchedule {
    every: u64,
    last: u64,
}

impl PublishSchedule {
    /// `updates`: the learner's update count now (a resumed learner's is not 0).
    pub fn new(every: u64, updates: u64) -> Self {
        Self {
            every: every.max(1),
            last: updates,
        }
    }

    pub fn due(&self, updates: u64) -> bool {
        updates.saturating_sub(self.last) >= self.every
    }

    /// Records a publication at `updates`.
    pub fn published(&mut self, updates: u64) {
        self.last = updates;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn credit_accrues_only_while_ready() {
        let mut l = RateLimiter::new(0.5);
        l.inserted(100, false);
        assert!(!l.due(), "not ready: no credit");
        l.inserted(1, true);
        assert!(!l.due());
        l.inserted(1, true);
        assert!(l.due());
        l.spend();
        assert!(!l.due());
        l.inserted(4, true);
        let mut updates = 0;
        while l.due() {
            l.spend();
            updates += 1;
        }
        assert_eq!(updates, 2, "0.5 x 4 rows");
    }

    #[test]
    fn publication_counts_from_the_last_one() {
        let mut p = PublishSchedule::new(10, 105);
        assert!(!p.due(110));
        assert!(p.due(115));
        p.published(115);
        assert!(!p.due(124) && p.due(125));
        assert!(
            PublishSchedule::new(0, 0).due(1),
            "every 0 means every update"
        );
    }
}
