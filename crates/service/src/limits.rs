//! Bounds on what clients can hold: TCP connections on either port, and the process's file
//! descriptor budget.
//!
//! Without them, 1 100 idle connections exhaust a 1 024-descriptor limit and the next
//! checkpoint fails with EMFILE. Connections beyond the cap are closed at once, and a
//! connection that says nothing within the greeting timeout (no HTTP/2 preface) is closed
//! too, so idle sockets cannot keep the slots.

use crate::state::Stats;
use std::io;
use std::pin::Pin;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::task::{Context, Poll};
use std::time::Duration;
use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{OwnedSemaphorePermit, Semaphore, mpsc};
use tokio_stream::wrappers::ReceiverStream;
use tonic::transport::server::{Connected, TcpConnectInfo};

/// Connection limits of one port.
#[derive(Debug, Clone, Copy)]
pub struct ConnectionLimits {
    /// Open connections at most.
    pub max_connections: usize,
    /// How long a new connection may stay silent before it is closed.
    pub greeting_timeout: Duration,
}

impl Default for ConnectionLimits {
    fn default() -> Self {
        Self {
            max_connections: 256,
            greeting_timeout: Duration::from_secs(10),
        }
    }
}

/// A connection holding one of its port's slots until it closes.
pub struct LimitedStream {
    inner: TcpStream,
    _slot: OwnedSemaphorePermit,
    stats: Arc<Stats>,
}

impl Drop for LimitedStream {
    fn drop(&mut self) {
        self.stats.connections_open.fetch_sub(1, Ordering::Relaxed);
    }
}

impl AsyncRead for LimitedStream {
    fn poll_read(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<io::Result<()>> {
        Pin::new(&mut self.inner).poll_read(cx, buf)
    }
}

impl AsyncWrite for LimitedStream {
    fn poll_write(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<io::Result<usize>> {
        Pin::new(&mut self.inner).poll_write(cx, buf)
    }
    fn poll_flush(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.inner).poll_flush(cx)
    }
    fn poll_shutdown(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.inner).poll_shutdown(cx)
    }
    fn poll_write_vectored(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        bufs: &[io::IoSlice<'_>],
    ) -> Poll<io::Result<usize>> {
        Pin::new(&mut self.inner).poll_write_vectored(cx, bufs)
    }
    fn is_write_vectored(&self) -> bool {
        self.inner.is_write_vectored()
    }
}

impl Connected for LimitedStream {
    type ConnectInfo = TcpConnectInfo;
    fn connect_info(&self) -> TcpConnectInfo {
        self.inner.connect_info()
    }
}

/// Accepts connections on `listener` within `limits`, yielding those that greet in time.
pub fn limited_incoming(
    listener: TcpListener,
    limits: ConnectionLimits,
    stats: Arc<Stats>,
) -> ReceiverStream<io::Result<LimitedStream>> {
    let slots = Arc::new(Semaphore::new(limits.max_connections.max(1)));
    let (tx, rx) = mpsc::channel(limits.max_connections.max(1));
    tokio::spawn(async move {
        loop {
            // The server is gone once the stream is dropped: release the port with it.
            let sock = tokio::select! {
                s = accept(&listener, &stats) => s,
                () = tx.closed() => return,
            };
            let Some(sock) = sock else {
                continue;
            };
            let Ok(slot) = slots.clone().try_acquire_owned() else {
                stats.connections_refused.fetch_add(1, Ordering::Relaxed);
                continue;
            };
            let _ = sock.set_nodelay(true);
            let (tx, stats) = (tx.clone(), stats.clone());
            tokio::spawn(async move {
                if !greets(&sock, limits.greeting_timeout).await {
                    stats.connections_refused.fetch_add(1, Ordering::Relaxed);
                    return;
                }
                stats.connections_open.fetch_add(1, Ordering::Relaxed);
                let conn = LimitedStream {
                    inner: sock,
                    _slot: slot,
                    stats,
                };
                let _ = tx.send(Ok(conn)).await;
            });
        }
    });
    ReceiverStream::new(rx)
}

/// One accepted connection; `None` (after a pause) when accept failed, e.g. with EMFILE, so
/// a descriptor shortage slows accepting down instead of spinning.
pub(crate) async fn accept(listener: &TcpListener, stats: &Stats) -> Option<TcpStream> {
    match listener.accept().await {
        Ok((sock, _)) => Some(sock),
        Err(e) => {
            stats.accept_errors.fetch_add(1, Ordering::Relaxed);
            tracing::warn!(error = %e, "accept failed");
            tokio::time::sleep(Duration::from_millis(100)).await;
            None
        }
    }
}

/// Whether the peer sends its first byte within `timeout`.
async fn greets(sock: &TcpStream, timeout: Duration) -> bool {
    let mut first = [0u8; 1];
    matches!(
        tokio::time::timeout(timeout, sock.peek(&mut first)).await,
        Ok(Ok(n)) if n > 0
    )
}

/// Raises the soft limit on open files to the hard limit, so the connection caps, not the
/// descriptor budget, are what bound clients. Returns the limit in force.
pub fn raise_fd_limit() -> io::Result<u64> {
    let mut lim = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: getrlimit and setrlimit only read and write the struct we pass.
    unsafe {
        if libc::getrlimit(libc::RLIMIT_NOFILE, &mut lim) != 0 {
            return Err(io::Error::last_os_error());
        }
        if lim.rlim_cur < lim.rlim_max {
            let raised = libc::rlimit {
                rlim_cur: lim.rlim_max,
                rlim_max: lim.rlim_max,
            };
            if libc::setrlimit(libc::RLIMIT_NOFILE, &raised) == 0 {
                lim = raised;
            }
        }
    }
    Ok(lim.rlim_cur)
}
