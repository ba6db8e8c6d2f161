//! The Prometheus scrape endpoint: `GET /metrics` over plain HTTP/1.1, one request per
//! connection. It is the master's own rather than the exporter's listener so that it accepts
//! through [`incoming`](super::incoming) as the gRPC port does — a bounded share of the
//! connections, silent ones closed, accept errors backed off — where the exporter's listener had
//! no bound, and a thousand idle connections to it took every descriptor of the master.

use std::io;
use std::time::Duration;

use metrics_exporter_prometheus::PrometheusHandle;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpListener;
use tokio_stream::StreamExt;

use super::incoming::{GuardedStream, incoming};

/// A request's head larger than this is refused (a scrape's is a few hundred bytes).
const MAX_REQUEST_HEAD: usize = 8 * 1024;

/// Serves scrapes of `metrics` on `listener` for as long as the process runs: at most `limit`
/// connections at once, each given `deadline` to send its request.
pub(crate) fn spawn(
    listener: TcpListener,
    limit: usize,
    deadline: Duration,
    metrics: PrometheusHandle,
) {
    tokio::spawn(async move {
        let mut connections = incoming(listener, limit, deadline);
        while let Some(connection) = connections.next().await {
            let Ok(stream) = connection else { continue };
            let metrics = metrics.clone();
            tokio::spawn(async move {
                // A client that trickles its request holds its slot no longer than this.
                let _ = tokio::time::timeout(deadline, answer(stream, &metrics)).await;
            });
        }
    });
}

async fn answer(mut stream: GuardedStream, metrics: &PrometheusHandle) -> io::Result<()> {
    let mut head = Vec::with_capacity(512);
    let mut buf = [0u8; 1024];
    while !head.windows(4).any(|w| w == b"\r\n\r\n") {
        if head.len() > MAX_REQUEST_HEAD {
            return respond(&mut stream, "431 Request Header Fields Too Large", "").await;
        }
        let n = stream.read(&mut buf).await?;
        if n == 0 {
            return Ok(());
        }
        head.extend_from_slice(&buf[..n]);
    }
    let line = head.split(|&b| b == b'\r').next().unwrap_or_default();
    let mut words = line.split(|&b| b == b' ');
    let method = words.next().unwrap_or_default();
    let path = words.next().unwrap_or_default();
    let path = path.split(|&b| b == b'?').next().unwrap_or_default();
    match (method, path) {
        (b"GET", b"/metrics" | b"/") => respond(&mut stream, "200 OK", &metrics.render()).await,
        (b"GET", _) => respond(&mut stream, "404 Not Found", "scrape /metrics\n").await,
        _ => respond(&mut stream, "405 Method Not Allowed", "GET /metrics\n").await,
    }
}

async fn respond(stream: &mut GuardedStream, status: &str, body: &str) -> io::Result<()> {
    let head = format!(
        "HTTP/1.1 {status}\r\nContent-Type: text/plain; version=0.0.4\r\nContent-Length: {}\r\n\
         Connection: close\r\n\r\n",
        body.len()
    );
    stream.write_all(head.as_bytes()).await?;
    stream.write_all(body.as_bytes()).await?;
    stream.shutdown().await
}
