//! Generated messages and gRPC stubs of the `uavirs.v1` actor/learner protocol
//! (`proto/uavirs/v1/learner.proto`), plus the protocol version both sides must agree on.

/// Bumped on any incompatible change of the messages' meaning; checked at registration.
pub const PROTOCOL_VERSION: u32 = 2;

#[allow(clippy::all, missing_docs, unused_qualifications)]
pub mod v1 {
    tonic::include_proto!("uavirs.v1");
}

pub use prost;
pub use prost::bytes;
