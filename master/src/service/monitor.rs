//! `kinevo.v1.Monitor`: what users call.

use std::pin::Pin;
use std::time::Duration;

use kinevo_proto::v1::{self as pb, monitor_server::Monitor};
use tokio::sync::{broadcast, mpsc};
use tokio_stream::Stream;
use tokio_stream::wrappers::ReceiverStream;
use tonic::{Request, Response, Status};

use super::convert;
use crate::error::RunError;
use crate::handle::MasterHandle;

#[derive(Debug, Clone)]
pub struct MonitorService {
    handle: MasterHandle,
    stalled_stream: Duration,
}

impl MonitorService {
    /// A watcher that takes no message for `stalled_stream` is cut off.
    pub fn new(handle: MasterHandle, stalled_stream: Duration) -> Self {
        MonitorService {
            handle,
            stalled_stream,
        }
    }
}

type RecordStream = Pin<Box<dyn Stream<Item = Result<pb::GenerationRecord, Status>> + Send>>;

#[tonic::async_trait]
impl Monitor for MonitorService {
    async fn get_status(
        &self,
        _: Request<pb::GetStatusRequest>,
    ) -> Result<Response<pb::GetStatusResponse>, Status> {
        let status = self.handle.lock().status(MasterHandle::now());
        Ok(Response::new(convert::status(status)))
    }

    async fn list_generations(
        &self,
        request: Request<pb::ListGenerationsRequest>,
    ) -> Result<Response<pb::ListGenerationsResponse>, Status> {
        let r = request.into_inner();
        let summaries = self.handle.lock().generations(r.from, r.to)?;
        Ok(Response::new(pb::ListGenerationsResponse {
            generations: summaries.iter().map(convert::generation_record).collect(),
        }))
    }

    type WatchGenerationsStream = RecordStream;

    async fn watch_generations(
        &self,
        request: Request<pb::WatchGenerationsRequest>,
    ) -> Result<Response<Self::WatchGenerationsStream>, Status> {
        let from = request.into_inner().from;
        // Subscribe before reading the finished ones, so no generation falls between the two.
        let mut live = self.handle.subscribe();
        let past = match self.handle.lock().generations(from, None) {
            Ok(past) => past,
            Err(RunError::UnknownGeneration { .. }) => Vec::new(),
            Err(e) => return Err(e.into()),
        };
        let (tx, rx) = mpsc::channel(16);
        let handle = self.handle.clone();
        let stall = self.stalled_stream;
        tokio::spawn(async move {
            let send = |message| send_or_cut_off(&tx, message, stall);
            let mut next = from;
            for s in &past {
                if !send(Ok(convert::generation_record(s))).await {
                    return;
                }
                next = s.record.generation + 1;
            }
            // A finished run (or a stopping server) has nothing more to send: end the stream so
            // clients, and a graceful shutdown, are not left waiting.
            let done = handle.done_streaming();
            tokio::pin!(done);
            let mut ending = false;
            loop {
                let item = if ending {
                    // Generations that finished just before the end are still sent.
                    match live.try_recv() {
                        Ok(s) => Ok(s),
                        Err(_) => return,
                    }
                } else {
                    tokio::select! {
                        item = live.recv() => item,
                        () = &mut done => {
                            ending = true;
                            continue;
                        }
                    }
                };
                let message = match item {
                    Ok(s) if s.record.generation < next => continue,
                    Ok(s) => {
                        next = s.record.generation + 1;
                        Ok(convert::generation_record(&s))
                    }
                    Err(broadcast::error::RecvError::Lagged(n)) => Err(Status::data_loss(format!(
                        "the watcher fell {n} generations behind; call ListGenerations and watch again"
                    ))),
                    Err(broadcast::error::RecvError::Closed) => return,
                };
                if !send(message).await {
                    return;
                }
            }
        });
        Ok(Response::new(Box::pin(ReceiverStream::new(rx))))
    }

    async fn get_individual(
        &self,
        request: Request<pb::GetIndividualRequest>,
    ) -> Result<Response<pb::Individual>, Status> {
        let r = request.into_inner();
        let view = self.handle.lock().individual(r.generation, r.candidate)?;
        Ok(Response::new(convert::individual(view)))
    }
}

/// Sends one message of a stream; false when the client went away or took nothing for `stall`
/// (it is then cut off).
async fn send_or_cut_off(
    tx: &mpsc::Sender<Result<pb::GenerationRecord, Status>>,
    message: Result<pb::GenerationRecord, Status>,
    stall: Duration,
) -> bool {
    match tx.send_timeout(message, stall).await {
        Ok(()) => true,
        Err(mpsc::error::SendTimeoutError::Timeout(_)) => {
            tracing::warn!(
                "a generation watcher read nothing for {} s: cut off",
                stall.as_secs()
            );
            false
        }
        Err(mpsc::error::SendTimeoutError::Closed(_)) => false,
    }
}
