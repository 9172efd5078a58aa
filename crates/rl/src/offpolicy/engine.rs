//! What an off-policy learner's updates run on, as a type: candle's autograd (the reference)
//! on the `ParamSet`s, or the fused engine on its flat buffers with the `ParamSet`s as a
//! lazily synced copy. The `ParamSet`s are only reachable through accessors that bring them
//! up to date first, so nobody can read a stale copy, and the fused engine is only handed
//! out for an update after it has taken any change made on the candle side.

use std::sync::Mutex;

use crate::RlError;
use crate::fused::FusedEngine;
use crate::nets::ParamSet;

/// The four networks of an actor-critic learner as candle `ParamSet`s.
pub struct Params {
    pub actor: ParamSet,
    pub actor_target: ParamSet,
    pub critic: ParamSet,
    pub critic_target: ParamSet,
}

impl Params {
    /// The four sets with the checkpoint's file stems (`<name>.safetensors`).
    pub fn named(&self) -> [(&'static str, &ParamSet); 4] {
        [
            ("actor", &self.actor),
            ("actor_target", &self.actor_target),
            ("critic", &self.critic),
            ("critic_target", &self.critic_target),
        ]
    }
}

/// Which copy of a group of parameters is newer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Newer {
    Neither,
    /// The fused engine's flat buffers (after a fused update).
    Flat,
    /// The `ParamSet`s (after a candle step or a load).
    Params,
}

/// The engine of an [`super::ActorCritic`].
pub enum Engine {
    /// candle autograd: the `ParamSet`s are the live parameters.
    Candle(Params),
    /// The hand-fused engine ([`crate::fused`]).
    Fused(Box<Fused>),
}

/// The fused engine and the `ParamSet` copy of its parameters, synced per group: the actor
/// (all an export needs), and the rest (critic and both targets).
pub struct Fused {
    engine: FusedEngine,
    params: Params,
    actor: Mutex<Newer>,
    rest: Mutex<Newer>,
}

fn lock(m: &Mutex<Newer>) -> std::sync::MutexGuard<'_, Newer> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

impl Fused {
    /// `ParamSet`s ← flat buffers where the flat buffers are newer.
    fn sync(&self, actor: bool, rest: bool) -> Result<(), RlError> {
        let p = &self.params;
        if actor {
            let mut st = lock(&self.actor);
            if *st == Newer::Flat {
                self.engine.push_actor(&p.actor)?;
                *st = Newer::Neither;
            }
        }
        if rest {
            let mut st = lock(&self.rest);
            if *st == Newer::Flat {
                self.engine
                    .push_rest(&p.actor_target, &p.critic, &p.critic_target)?;
                *st = Newer::Neither;
            }
        }
        Ok(())
    }

    /// Flat buffers ← `ParamSet`s where the `ParamSet`s are newer.
    fn pull(&mut self) -> Result<(), RlError> {
        let p = &self.params;
        let st = self.actor.get_mut().unwrap_or_else(|e| e.into_inner());
        if *st == Newer::Params {
            self.engine.pull_actor(&p.actor)?;
            *st = Newer::Neither;
        }
        let st = self.rest.get_mut().unwrap_or_else(|e| e.into_inner());
        if *st == Newer::Params {
            self.engine
                .pull_rest(&p.actor_target, &p.critic, &p.critic_target)?;
            *st = Newer::Neither;
        }
        Ok(())
    }

    fn mark(&mut self, newer: Newer) {
        for m in [&mut self.actor, &mut self.rest] {
            *m.get_mut().unwrap_or_else(|e| e.into_inner()) = newer;
        }
    }
}

impl Engine {
    /// The candle engine on `params`, or, given `fused`, the fused engine starting from them.
    pub fn new(params: Params, fused: Option<FusedEngine>) -> Result<Self, RlError> {
        Ok(match fused {
            None => Self::Candle(params),
            Some(engine) => {
                let mut f = Fused {
                    engine,
                    params,
                    actor: Mutex::new(Newer::Params),
                    rest: Mutex::new(Newer::Params),
                };
                f.pull()?;
                Self::Fused(Box::new(f))
            }
        })
    }

    pub fn is_fused(&self) -> bool {
        matches!(self, Self::Fused(_))
    }

    /// The fused engine, if any, to look at (phase timings, GEMM kernel).
    pub fn fused(&self) -> Option<&FusedEngine> {
        match self {
            Self::Candle(_) => None,
            Self::Fused(f) => Some(&f.engine),
        }
    }

    /// The fused engine, if any, for an update: it first takes any newer `ParamSet`s, which
    /// then count as older than it.
    pub fn fused_mut(&mut self) -> Result<Option<&mut FusedEngine>, RlError> {
        match self {
            Self::Candle(_) => Ok(None),
            Self::Fused(f) => {
                f.pull()?;
                f.mark(Newer::Flat);
                Ok(Some(&mut f.engine))
            }
        }
    }

    /// The fused engine to configure (threads, GEMM kernel), parameters untouched.
    #[cfg(test)]
    pub fn fused_config(&mut self) -> Option<&mut FusedEngine> {
        match self {
            Self::Candle(_) => None,
            Self::Fused(f) => Some(&mut f.engine),
        }
    }

    /// All four `ParamSet`s, up to date.
    pub fn params(&self) -> Result<&Params, RlError> {
        self.synced(true, true)
    }

    /// All four `ParamSet`s, up to date, for a candle step or a load that changes them in
    /// place: the fused engine takes them before its next update.
    pub fn params_mut(&mut self) -> Result<&Params, RlError> {
        if let Self::Fused(f) = self {
            f.sync(true, true)?;
            f.mark(Newer::Params);
        }
        self.synced(false, false)
    }

    /// The actor, up to date (only the actor is copied).
    pub fn actor(&self) -> Result<&ParamSet, RlError> {
        Ok(&self.synced(true, false)?.actor)
    }

    pub fn actor_target(&self) -> Result<&ParamSet, RlError> {
        Ok(&self.synced(false, true)?.actor_target)
    }

    pub fn critic(&self) -> Result<&ParamSet, RlError> {
        Ok(&self.synced(false, true)?.critic)
    }

    pub fn critic_target(&self) -> Result<&ParamSet, RlError> {
        Ok(&self.synced(false, true)?.critic_target)
    }

    fn synced(&self, actor: bool, rest: bool) -> Result<&Params, RlError> {
        match self {
            Self::Candle(p) => Ok(p),
            Self::Fused(f) => {
                f.sync(actor, rest)?;
                Ok(&f.params)
            }
        }
    }
}
