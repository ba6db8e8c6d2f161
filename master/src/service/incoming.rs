//! The master's listening socket: how many connections it holds at once, how long a new one may
//! stay silent, and what it does when the process runs out of file descriptors. Without these a
//! few hundred idle TCP connections (or `ulimit -n 128` and a hundred) used up the descriptors,
//! and the accept loop then spun on EMFILE at a full core while real clients timed out.

use std::io;
use std::pin::Pin;
use std::sync::Arc;
use std::task::{Context, Poll};
use std::time::Duration;

use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{OwnedSemaphorePermit, Semaphore, mpsc};
use tokio::time::Sleep;
use tokio_stream::wrappers::ReceiverStream;
use tonic::transport::server::{Connected, TcpConnectInfo};

/// The longest pause after a failed accept (they double from 5 ms).
const MAX_ACCEPT_BACKOFF: Duration = Duration::from_secs(1);

/// The most connections the master holds at once: `configured`, and never more than the
/// process' descriptor limit allows (Linux: `/proc/self/limits`), so that a full table makes new
/// clients wait in the listen backlog rather than fail the master's own file operations.
pub(crate) fn connection_limit(configured: usize) -> usize {
    let soft = std::fs::read_to_string("/proc/self/limits")
        .ok()
        .and_then(|limits| {
            limits
                .lines()
                .find(|l| l.starts_with("Max open files"))
                .and_then(|l| l.split_whitespace().nth(3))
                .and_then(|v| v.parse::<usize>().ok())
        });
    match soft {
        // A quarter of the descriptors, 16 to 64, stay free for the run directory, the metrics
        // endpoint and the logs.
        Some(soft) => configured
            .min(soft.saturating_sub((soft / 4).clamp(16, 64)))
            .max(1),
        None => configured.max(1),
    }
}

/// How the connections the master may hold are shared between its two listeners.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct ConnectionShares {
    pub grpc: usize,
    pub metrics: usize,
}

/// The connections of [`connection_limit`] shared out: a sixteenth (1 to 64) for the metrics
/// endpoint, the rest for gRPC — so that together they stay within the descriptor limit, and
/// neither port's clients can take the other's slots (a scrape needs one connection a few times
/// a minute; workers and monitors need the rest).
pub(crate) fn connection_shares(configured: usize) -> ConnectionShares {
    let total = connection_limit(configured);
    let metrics = (total / 16).clamp(1, 64);
    ConnectionShares {
        grpc: total.saturating_sub(metrics).max(1),
        metrics,
    }
}

/// Accepts connections on `listener`: at most `limit` open at once (the next accept waits for a
/// slot), each closed if it sends nothing within `first_byte`, and accept errors (EMFILE,
/// ENFILE, ...) answered by backing off instead of retrying at once. Ends when the server drops
/// the stream.
pub(crate) fn incoming(
    listener: TcpListener,
    limit: usize,
    first_byte: Duration,
) -> ReceiverStream<io::Result<GuardedStream>> {
    let (tx, rx) = mpsc::channel(16);
    let slots = Arc::new(Semaphore::new(limit));
    tokio::spawn(async move {
        let mut backoff = Duration::from_millis(5);
        loop {
            let slot = tokio::select! {
                slot = slots.clone().acquire_owned() => slot.expect("the semaphore is never closed"),
                () = tx.closed() => return,
            };
            let accepted = tokio::select! {
                accepted = listener.accept() => accepted,
                () = tx.closed() => return,
            };
            match accepted {
                Ok((stream, _)) => {
                    backoff = Duration::from_millis(5);
                    // Small request/response pairs: without TCP_NODELAY every lease waits
                    // ~40 ms for a delayed ACK.
                    let _ = stream.set_nodelay(true);
                    let guarded = GuardedStream {
                        inner: stream,
                        _slot: slot,
                        silent_until: Some(Box::pin(tokio::time::sleep(first_byte))),
                    };
                    if tx.send(Ok(guarded)).await.is_err() {
                        return;
                    }
                }
                Err(e) => {
                    drop(slot);
                    tracing::warn!(error = %e, "cannot accept a connection; retrying in {} ms", backoff.as_millis());
                    tokio::time::sleep(backoff).await;
                    backoff = (backoff * 2).min(MAX_ACCEPT_BACKOFF);
                }
            }
        }
    });
    ReceiverStream::new(rx)
}

/// An accepted connection holding its slot; it fails its reads if no byte came in time.
pub(crate) struct GuardedStream {
    inner: TcpStream,
    _slot: OwnedSemaphorePermit,
    /// Until the first byte arrives.
    silent_until: Option<Pin<Box<Sleep>>>,
}

impl AsyncRead for GuardedStream {
    fn poll_read(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<io::Result<()>> {
        if let Some(deadline) = self.silent_until.as_mut()
            && deadline.as_mut().poll(cx).is_ready()
        {
            return Poll::Ready(Err(io::Error::new(
                io::ErrorKind::TimedOut,
                "the client sent nothing",
            )));
        }
        let before = buf.filled().len();
        let read = Pin::new(&mut self.inner).poll_read(cx, buf);
        if matches!(read, Poll::Ready(Ok(()))) && buf.filled().len() > before {
            self.silent_until = None;
        }
        read
    }
}

impl AsyncWrite for GuardedStream {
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

impl Connected for GuardedStream {
    type ConnectInfo = TcpConnectInfo;

    fn connect_info(&self) -> TcpConnectInfo {
        self.inner.connect_info()
    }
}
