//! The `physics` snapshot (SPEC §10): one JSON object in, every model quantity out.
