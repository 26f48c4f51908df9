//! The gRPC face of [`Replay`]: the `ReplayService` implementation, health and reflection,
//! and a server that stops gracefully.

use std::future::Future;
use std::pin::Pin;
use std::sync::Arc;

use ker_proto::v1 as pb;
use ker_runtime::access::{ServeError, ServerAccess};
use pb::replay_service_server::{ReplayService, ReplayServiceServer};
use tokio::net::TcpListener;
use tokio::sync::mpsc;
use tokio_stream::wrappers::ReceiverStream;
use tokio_stream::{Stream, StreamExt};
use tokio_util::sync::CancellationToken;
use tonic::service::interceptor::InterceptedService;
use tonic::{Request, Response, Status, Streaming};

use crate::server::Replay;

/// Batches a SampleStream keeps ready ahead of the client.
const PREFETCH: usize = 4;
/// Episodes ReadEpisodes copies out under one read lock.
const READ_PAGE: usize = 64;

type BoxStream<T> = Pin<Box<dyn Stream<Item = Result<T, Status>> + Send>>;

/// The tonic service; cheap to clone.
#[derive(Clone)]
pub struct Service {
    replay: Arc<Replay>,
    /// Cancelled on shutdown so that long-lived streams end and the server can stop.
    shutdown: CancellationToken,
}

impl Service {
    pub fn new(replay: Arc<Replay>, shutdown: CancellationToken) -> Self {
        Self { replay, shutdown }
    }
}

#[tonic::async_trait]
impl ReplayService for Service {
    type InsertStream = BoxStream<pb::InsertAck>;
    type SampleStreamStream = BoxStream<pb::Batch>;
    type ReadEpisodesStream = BoxStream<pb::StoredEpisode>;

    async fn insert(
        &self,
        request: Request<Streaming<pb::Episode>>,
    ) -> Result<Response<Self::InsertStream>, Status> {
        let mut inbound = request.into_inner();
        let (tx, rx) = mpsc::channel(16);
        let replay = Arc::clone(&self.replay);
        let shutdown = self.shutdown.clone();
        tokio::spawn(async move {
            loop {
                let next = tokio::select! {
                    biased;
                    _ = shutdown.cancelled() => break,
                    next = inbound.next() => next,
                };
                let reply = match next {
                    None => break,
                    // An insert the rate limiter holds back is abandoned at shutdown: it was
                    // not stored, so the actor resends it to the next server. One it let in
                    // is stored and acknowledged before the stream ends.
                    Some(Ok(episode)) => {
                        match replay.insert_unless(episode, shutdown.cancelled()).await {
                            Some(ack) => Ok(ack),
                            None => break,
                        }
                    }
                    // A transport error or an oversize message: report it and end the stream.
                    Some(Err(status)) => Err(oversize_to_resource_exhausted(status)),
                };
                let last = reply.is_err();
                if tx.send(reply).await.is_err() || last {
                    break;
                }
            }
        });
        Ok(Response::new(Box::pin(ReceiverStream::new(rx))))
    }

    async fn sample(
        &self,
        request: Request<pb::SampleRequest>,
    ) -> Result<Response<pb::Batch>, Status> {
        let request = request.into_inner();
        tokio::select! {
            _ = self.shutdown.cancelled() => Err(crate::error::RequestError::ShuttingDown.into()),
            batch = self.replay.sample(&request) => Ok(Response::new(batch?)),
        }
    }

    async fn sample_stream(
        &self,
        request: Request<pb::SampleStreamRequest>,
    ) -> Result<Response<Self::SampleStreamStream>, Status> {
        let pb::SampleStreamRequest { request, count } = request.into_inner();
        let request = request.unwrap_or_default();
        // A bad request fails the call itself, not its first batch.
        self.replay.check_sample(&request)?;
        let (tx, rx) = mpsc::channel(PREFETCH);
        let replay = Arc::clone(&self.replay);
        let shutdown = self.shutdown.clone();
        tokio::spawn(async move {
            let mut sent = 0u64;
            while count == 0 || sent < count {
                let mut req = request.clone();
                if req.seed != 0 {
                    req.seed = req.seed.wrapping_add(sent);
                }
                let batch = tokio::select! {
                    _ = shutdown.cancelled() => break,
                    _ = tx.closed() => break,
                    b = replay.sample(&req) => b.map_err(Status::from),
                };
                let last = batch.is_err();
                if tx.send(batch).await.is_err() || last {
                    break;
                }
                sent += 1;
            }
        });
        Ok(Response::new(Box::pin(ReceiverStream::new(rx))))
    }

    async fn stats(
        &self,
        _: Request<pb::StatsRequest>,
    ) -> Result<Response<pb::StatsResponse>, Status> {
        Ok(Response::new(self.replay.stats()))
    }

    async fn read_episodes(
        &self,
        request: Request<pb::ReadEpisodesRequest>,
    ) -> Result<Response<Self::ReadEpisodesStream>, Status> {
        let request = request.into_inner();
        // Fail a bad request at once, then page through the table, so the read lock is
        // held for one page at a time however much is read.
        self.replay.read(&pb::ReadEpisodesRequest {
            limit: 1,
            ..request.clone()
        })?;
        let (tx, rx) = mpsc::channel(READ_PAGE);
        let replay = Arc::clone(&self.replay);
        tokio::spawn(async move {
            let mut left = if request.limit == 0 {
                u64::MAX
            } else {
                request.limit as u64
            };
            let mut after_id = request.after_id;
            while left > 0 {
                let page = READ_PAGE.min(left as usize) as u32;
                let episodes = match replay.read(&pb::ReadEpisodesRequest {
                    after_id,
                    limit: page,
                    ..request.clone()
                }) {
                    Ok(e) if e.is_empty() => break,
                    Ok(e) => e,
                    Err(e) => {
                        let _ = tx.send(Err(e.into())).await;
                        break;
                    }
                };
                left -= episodes.len() as u64;
                after_id = episodes.last().map_or(after_id, |e| e.id);
                for e in episodes {
                    if tx.send(Ok(e)).await.is_err() {
                        return;
                    }
                }
            }
        });
        Ok(Response::new(Box::pin(ReceiverStream::new(rx))))
    }
}

/// tonic refuses an oversize message with OUT_OF_RANGE; gRPC's convention (and our
/// clients) expect RESOURCE_EXHAUSTED and the flag to raise.
fn oversize_to_resource_exhausted(status: Status) -> Status {
    if status.code() == tonic::Code::OutOfRange && status.message().contains("too large") {
        Status::resource_exhausted(format!(
            "episode: {} (raise it with --max-message-bytes)",
            status.message()
        ))
    } else {
        status
    }
}

/// The largest episode message a server may be set to take: what the write-ahead log and
/// the checkpoints hold in one record, less room for the record's other fields, so that
/// every episode acknowledged can be read back.
pub const MAX_DECODE_BYTES: usize =
    (crate::record_file::MAX_RECORD_BYTES - crate::record_file::MAX_RECORD_BYTES / 64) as usize;

/// Limits on what one message may be.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MessageLimits {
    /// Largest message decoded; larger episodes are refused with RESOURCE_EXHAUSTED before
    /// they are read.
    pub max_decode_bytes: usize,
    pub max_encode_bytes: usize,
}

impl Default for MessageLimits {
    fn default() -> Self {
        Self {
            max_decode_bytes: 4 << 20,
            max_encode_bytes: 64 << 20,
        }
    }
}

/// Serves `replay` on `listener` with health and reflection until `shutdown` resolves; then
/// ends open streams (acks already computed are flushed) and returns. `access` says who may
/// call (see [`ker_runtime::access`]).
pub async fn serve(
    replay: Arc<Replay>,
    listener: TcpListener,
    limits: MessageLimits,
    access: ServerAccess,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> Result<(), ServeError> {
    let token = CancellationToken::new();
    let (health_reporter, health) = tonic_health::server::health_reporter();
    health_reporter
        .set_serving::<ReplayServiceServer<Service>>()
        .await;
    let reflection = tonic_reflection::server::Builder::configure()
        .register_encoded_file_descriptor_set(ker_proto::FILE_DESCRIPTOR_SET)
        .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
        .build_v1()
        .expect("the embedded descriptor sets are valid");
    let service = ReplayServiceServer::new(Service::new(replay, token.clone()))
        .max_decoding_message_size(limits.max_decode_bytes)
        .max_encoding_message_size(limits.max_encode_bytes);
    let stop = token.clone();
    let signal = async move {
        shutdown.await;
        tracing::info!("shutting down: ending open streams");
        health_reporter
            .set_not_serving::<ReplayServiceServer<Service>>()
            .await;
        stop.cancel();
    };
    access
        .builder()?
        .add_service(health)
        .add_service(InterceptedService::new(reflection, access.token.clone()))
        .add_service(InterceptedService::new(service, access.token.clone()))
        .serve_with_incoming_shutdown(ker_runtime::transport::incoming(listener), signal)
        .await?;
    Ok(())
}
