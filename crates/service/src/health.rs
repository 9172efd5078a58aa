//! `learner health`: asks a learner's standard gRPC health service whether it is serving.

use crate::ServiceError;
use std::time::Duration;
use tonic_health::pb::HealthCheckRequest;
use tonic_health::pb::health_check_response::ServingStatus;
use tonic_health::pb::health_client::HealthClient;

/// `Ok(())` when the learner at `addr` reports SERVING for the `uavirs.v1.Learner` service.
pub async fn check(
    addr: &str,
    timeout: Duration,
    tls: Option<&crate::tls::ClientTls>,
) -> Result<(), ServiceError> {
    let channel = crate::tls::endpoint(addr, tls, timeout)?
        .timeout(timeout)
        .connect()
        .await?;
    let reply = HealthClient::new(channel)
        .check(HealthCheckRequest {
            service: "uavirs.v1.Learner".into(),
        })
        .await?
        .into_inner();
    match reply.status() {
        ServingStatus::Serving => Ok(()),
        other => Err(ServiceError::Other(format!(
            "learner is {}",
            other.as_str_name()
        ))),
    }
}
