//! Physics and decision process of the UAV-swarm VAA + IRS scenario (SPEC §1–7).
//! Placeholder: the simulator issue replaces this with the real crate.

use serde::{Deserialize, Serialize};

#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct EnvError(pub String);

#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct ScenarioConfig {}

impl ScenarioConfig {
    pub fn validate(&self) -> Result<(), EnvError> {
        Ok(())
    }
}
