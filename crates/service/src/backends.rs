//! The backends a binary can select by name (`--backend`).

use crate::ServiceError;
use crate::backend::Backend;
use std::sync::Arc;

/// Names accepted by [`by_name`].
pub const NAMES: &[&str] = &["real", "stand-in"];

/// The default backend of the binaries.
pub const DEFAULT: &str = "real";

/// Looks a backend up by name.
pub fn by_name(name: &str) -> Result<Arc<dyn Backend>, ServiceError> {
    match name {
        "real" => Ok(Arc::new(crate::real::Real)),
        "stand-in" => Ok(Arc::new(crate::stand_in::StandIn::default())),
        other => Err(ServiceError::Config(format!(
            "unknown backend '{other}' (expected one of {})",
            NAMES.join(", ")
        ))),
    }
}
