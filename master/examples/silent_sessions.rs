//! A probe of a running master: opens `STREAMS` `WorkQueue/Session` streams that never say
//! hello, spread over connections of at most 32 streams, holds them for `HOLD` seconds, and
//! counts how they ended (refused at once, closed at the hello deadline, still open). For the
//! figures of the master's session limits: watch the master's memory while it runs.
//!   cargo run --release -p kinevo-master --example silent_sessions -- URL STREAMS HOLD

#![allow(clippy::unwrap_used)] // a test or an example: a panic is its failure report
use std::time::{Duration, Instant};

use kinevo_proto::v1::{self as pb, work_queue_client::WorkQueueClient};
use tokio_stream::wrappers::ReceiverStream;

#[tokio::main]
async fn main() {
    let mut args = std::env::args().skip(1);
    let url = args.next().expect("master URL");
    let streams: usize = args.next().map_or(8000, |a| a.parse().unwrap());
    let hold = Duration::from_secs(args.next().map_or(15, |a| a.parse().unwrap()));
    let mut senders = Vec::new();
    let mut calls = Vec::new();
    let started = Instant::now();
    for chunk in 0..streams.div_ceil(32) {
        let channel = tonic::transport::Endpoint::from_shared(url.clone())
            .unwrap()
            .connect()
            .await
            .expect("connect");
        for _ in 0..32.min(streams - chunk * 32) {
            let (tx, rx) = tokio::sync::mpsc::channel::<pb::SessionMessage>(1);
            senders.push(tx);
            let mut client = WorkQueueClient::new(channel.clone());
            calls.push(tokio::spawn(async move {
                let result = client.session(ReceiverStream::new(rx)).await;
                (result.map(|_| ()).map_err(|s| s.code()), started.elapsed())
            }));
        }
    }
    tokio::time::sleep(hold).await;
    let (mut refused, mut closed, mut open) = (0, 0, 0);
    let mut closed_after = Duration::ZERO;
    for call in calls {
        if !call.is_finished() {
            open += 1;
            call.abort();
            continue;
        }
        match call.await.unwrap() {
            (Err(tonic::Code::ResourceExhausted), _) => refused += 1,
            (Err(_), at) => {
                closed += 1;
                closed_after = closed_after.max(at);
            }
            (Ok(()), _) => open += 1,
        }
    }
    drop(senders);
    println!(
        "{streams} silent sessions: {refused} refused at once, {closed} closed by the master (the last after {:.1} s), {open} still open after {} s",
        closed_after.as_secs_f64(),
        hold.as_secs()
    );
}
