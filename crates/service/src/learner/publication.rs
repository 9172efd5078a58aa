//! Weight publications encoded once and shared by every `Weights` stream.
//!
//! tonic encodes each message of each stream into that stream's own buffer, so N workers
//! (or N clients that open a stream and never read it) held N encoded copies of a 2.4 MB
//! publication: ~4.7 MB per unread stream. Here the training thread encodes a publication
//! once, as a whole gRPC frame, and the `Weights` method is served by [`SharedWeights`], a
//! thin HTTP layer in front of the generated service whose response body hands every stream
//! the same reference-counted bytes. Other methods pass through untouched.

use super::grpc::LearnerService;
use bytes::{BufMut, Bytes, BytesMut};
use http_body::Frame;
use http_body_util::{BodyExt, Limited, StreamBody};
use prost::Message;
use std::convert::Infallible;
use std::sync::Arc;
use tokio::sync::watch;
use tokio_stream::StreamExt;
use tonic::Status;
use tonic::body::Body;
use tonic::codegen::{BoxFuture, Context, Poll, Service, http};
use tonic::server::NamedService;
use uavirs_proto::v1::{WeightsRequest, WeightsUpdate};

/// One publication: the message (for its version and flags) and its gRPC frame.
#[derive(Debug)]
pub struct Publication {
    pub update: WeightsUpdate,
    /// `[0][u32 length, big-endian][protobuf]`, as sent on the wire.
    pub frame: Bytes,
}

impl Publication {
    pub fn new(update: WeightsUpdate) -> Self {
        let len = update.encoded_len();
        let mut frame = BytesMut::with_capacity(5 + len);
        frame.put_u8(0);
        frame.put_u32(len as u32);
        // Encoding into a buffer with room for it cannot fail.
        let _ = update.encode(&mut frame);
        Self {
            update,
            frame: frame.freeze(),
        }
    }
}

/// The latest-wins channel of publications.
pub type Publications = watch::Receiver<Arc<Publication>>;

/// The `Weights` method's path in the generated service.
const WEIGHTS_PATH: &str = "/uavirs.v1.Learner/Weights";
/// A `WeightsRequest` is a few bytes; anything much larger is not one.
const MAX_REQUEST_BYTES: usize = 1024;

/// Serves `Weights` from shared frames; every other call goes to `inner`.
#[derive(Clone)]
pub struct SharedWeights<S> {
    pub inner: S,
    pub service: Arc<LearnerService>,
}

impl<S> NamedService for SharedWeights<S> {
    const NAME: &'static str = "uavirs.v1.Learner";
}

impl<S> Service<http::Request<Body>> for SharedWeights<S>
where
    S: Service<http::Request<Body>, Response = http::Response<Body>, Error = Infallible>
        + Send
        + 'static,
    S::Future: Send + 'static,
{
    type Response = http::Response<Body>;
    type Error = Infallible;
    type Future = BoxFuture<Self::Response, Infallible>;

    fn poll_ready(&mut self, cx: &mut Context<'_>) -> Poll<Result<(), Infallible>> {
        self.inner.poll_ready(cx)
    }

    fn call(&mut self, req: http::Request<Body>) -> Self::Future {
        if req.uri().path() != WEIGHTS_PATH {
            return Box::pin(self.inner.call(req));
        }
        let service = self.service.clone();
        Box::pin(async move {
            Ok(weights(service, req)
                .await
                .unwrap_or_else(|status| status.into_http()))
        })
    }
}

/// Reads the request, admits the stream, and answers with a body of shared frames.
async fn weights(
    service: Arc<LearnerService>,
    req: http::Request<Body>,
) -> Result<http::Response<Body>, Status> {
    let bytes = Limited::new(req.into_body(), MAX_REQUEST_BYTES)
        .collect()
        .await
        .map_err(|e| Status::invalid_argument(format!("Weights request: {e}")))?
        .to_bytes();
    let request = decode_request(&bytes)?;
    let (slot, publications) = service.open_weights_stream(&request)?;
    let frames = StreamExt::map(frames(publications, request.have_version, slot), |bytes| {
        Ok::<_, Infallible>(Frame::data(bytes))
    });
    let end = tokio_stream::once(Ok(Frame::trailers(ok_trailers())));
    let body = Body::new(StreamBody::new(frames.chain(end)));
    http::Response::builder()
        .header("content-type", "application/grpc")
        .body(body)
        .map_err(|e| Status::internal(e.to_string()))
}

/// The one uncompressed gRPC frame of a unary request.
fn decode_request(bytes: &[u8]) -> Result<WeightsRequest, Status> {
    let bad = |why: &str| Status::invalid_argument(format!("Weights request: {why}"));
    let (header, message) = bytes
        .split_at_checked(5)
        .ok_or_else(|| bad("shorter than a gRPC frame header"))?;
    if header[0] != 0 {
        return Err(bad("compressed messages are not accepted"));
    }
    let len = u32::from_be_bytes([header[1], header[2], header[3], header[4]]) as usize;
    if len != message.len() {
        return Err(bad("frame length does not match the body"));
    }
    WeightsRequest::decode(message).map_err(|e| bad(&e.to_string()))
}

fn ok_trailers() -> http::HeaderMap {
    let mut trailers = http::HeaderMap::new();
    trailers.insert("grpc-status", http::HeaderValue::from_static("0"));
    trailers
}

/// The frames of the publications newer than `have` (latest wins: versions published while
/// the client was slow are skipped), ending after the shutdown publication or when the
/// learner stops publishing. `slot` counts the stream as open for as long as it lives.
fn frames<T: Send + 'static>(
    publications: Publications,
    have: u64,
    slot: T,
) -> impl tokio_stream::Stream<Item = Bytes> + Send + 'static {
    futures_util::stream::unfold(
        (publications, have, false, slot),
        |(mut rx, mut have, ended, slot)| async move {
            if ended {
                return None;
            }
            loop {
                let latest = rx.borrow_and_update().clone();
                if latest.update.version > have || latest.update.shutdown {
                    have = latest.update.version;
                    let ended = latest.update.shutdown;
                    return Some((latest.frame.clone(), (rx, have, ended, slot)));
                }
                if rx.changed().await.is_err() {
                    return None;
                }
            }
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_publication_is_one_grpc_frame_of_its_message() {
        let update = WeightsUpdate {
            version: 7,
            algo: "hmca".into(),
            weights: vec![1u8; 300].into(),
            ..WeightsUpdate::default()
        };
        let p = Publication::new(update.clone());
        assert_eq!(p.frame[0], 0);
        let len = u32::from_be_bytes([p.frame[1], p.frame[2], p.frame[3], p.frame[4]]) as usize;
        assert_eq!(len + 5, p.frame.len());
        assert_eq!(WeightsUpdate::decode(&p.frame[5..]).unwrap(), update);
    }

    #[test]
    fn requests_must_be_one_uncompressed_frame() {
        let req = WeightsRequest {
            worker_id: 3,
            have_version: 9,
        };
        let mut frame = vec![0, 0, 0, 0, req.encoded_len() as u8];
        req.encode(&mut frame).unwrap();
        assert_eq!(decode_request(&frame).unwrap(), req);
        assert!(decode_request(&frame[..3]).is_err());
        let mut compressed = frame.clone();
        compressed[0] = 1;
        assert!(decode_request(&compressed).is_err());
        let mut long = frame.clone();
        long.push(0);
        assert!(decode_request(&long).is_err());
    }

    #[tokio::test]
    async fn streams_share_one_buffer_and_skip_to_the_latest() {
        let first = Arc::new(Publication::new(WeightsUpdate {
            version: 1,
            ..WeightsUpdate::default()
        }));
        let (tx, rx) = watch::channel(first.clone());
        let mut a = Box::pin(frames(rx.clone(), 0, ()));
        let mut b = Box::pin(frames(rx, 0, ()));
        let (fa, fb) = (a.next().await.unwrap(), b.next().await.unwrap());
        assert_eq!(fa.as_ptr(), fb.as_ptr(), "the same bytes, not copies");
        for v in 2..=4 {
            tx.send_replace(Arc::new(Publication::new(WeightsUpdate {
                version: v,
                ..WeightsUpdate::default()
            })));
        }
        let latest = a.next().await.unwrap();
        assert_eq!(WeightsUpdate::decode(&latest[5..]).unwrap().version, 4);
        tx.send_replace(Arc::new(Publication::new(WeightsUpdate {
            version: 4,
            shutdown: true,
            ..WeightsUpdate::default()
        })));
        assert!(a.next().await.unwrap().len() >= 5);
        assert!(
            a.next().await.is_none(),
            "the stream ends after the shutdown"
        );
        drop(tx);
        assert!(b.next().await.is_some() && b.next().await.is_none());
    }
}
