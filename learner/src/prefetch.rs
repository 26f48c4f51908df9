//! Minibatches from the replay server's SampleStream, decoded in a background task and
//! queued ahead of the training step, so it never waits on the network while data is
//! available. Reconnects by itself when the server goes away. [`ReplayBatches`] is the
//! trainer's `BatchSource` over it.

use std::sync::{Arc, OnceLock};
use std::time::Duration;

use ker_proto::v1 as pb;
use ker_runtime::access::Authed;
use pb::replay_service_client::ReplayServiceClient;
use tokio::runtime::Handle;
use tokio::sync::mpsc;
use tokio_util::sync::CancellationToken;
use tonic::Code;

use crate::batch::TrainBatch;
use crate::wiring::BatchSource;

/// How long one sample waits on the replay server's rate limiter before the stream is
/// asked again (waiting is normal: the learner is ahead of the actors).
const SAMPLE_TIMEOUT_MS: u32 = 5_000;
/// How long a progress row waits for the server's stats: a server that hangs (or is
/// gone at shutdown) costs that row, not the run.
const STATS_TIMEOUT: Duration = Duration::from_secs(10);

/// What the prefetch task asks the replay server for.
#[derive(Debug, Clone)]
pub struct Sampling {
    pub env_id: String,
    pub batch_size: u32,
    /// Seeds the server's draws. The server seeds batch i of a stream with seed + i, so
    /// stream k (one per reconnect) starts far from the others, at seed + k·φ·2⁶⁴. None:
    /// the server's own randomness.
    pub seed: Option<u64>,
}

/// The replay server's minibatches, queued ahead by the prefetch task, and its Stats. The
/// trainer's thread blocks on `rt` for them; a cancelled `shutdown` ends the batches, and
/// so does a refusal that asking again cannot change (then [`ReplayBatches::refusal`]
/// holds it).
pub struct ReplayBatches {
    rt: Handle,
    batches: mpsc::Receiver<TrainBatch>,
    client: ReplayServiceClient<Authed>,
    env_id: String,
    shutdown: CancellationToken,
    refusal: Arc<OnceLock<ServerRefusal>>,
}

/// The replay server's answer to a sample stream that no retry can change (an env it has no
/// task for, a batch above its limit, a token it refuses), with the setting to fix.
#[derive(Debug, Clone, thiserror::Error)]
#[error("the replay server at {addr} refuses this learner's sample stream: {message}; {fix}")]
pub struct ServerRefusal {
    pub addr: String,
    pub message: String,
    pub fix: &'static str,
}

/// The setting to fix for a status that asking again would only meet again; None for one
/// that may pass (the server restarting, overloaded, or the rate limiter's wait).
fn lasting(code: Code) -> Option<&'static str> {
    match code {
        Code::InvalidArgument | Code::NotFound => {
            Some("check --env against the replay server's task table (`replay tasks`)")
        }
        Code::ResourceExhausted => Some(
            "lower the learner's batch_size (--set batch_size=N) or raise the server's \
             --max-batch-size",
        ),
        Code::Unauthenticated | Code::PermissionDenied => {
            Some("check --token-file (and --tls-ca) against the server's")
        }
        _ => None,
    }
}

/// Starts the prefetch task on `client` (`addr` names it in logs), `depth` batches at most
/// queued, on `rt`.
pub fn spawn(
    rt: &Handle,
    client: ReplayServiceClient<Authed>,
    addr: String,
    sampling: Sampling,
    depth: usize,
    shutdown: CancellationToken,
) -> ReplayBatches {
    let (tx, rx) = mpsc::channel(depth.max(1));
    let env_id = sampling.env_id.clone();
    let refusal = Arc::new(OnceLock::new());
    rt.spawn(run(
        client.clone().max_decoding_message_size(256 << 20),
        addr,
        sampling,
        tx,
        shutdown.clone(),
        refusal.clone(),
    ));
    ReplayBatches {
        rt: rt.clone(),
        batches: rx,
        client,
        env_id,
        shutdown,
        refusal,
    }
}

impl ReplayBatches {
    /// Where the prefetch task leaves a lasting refusal before it stops: once the batches
    /// end, it tells a refused learner from a stopped one.
    pub fn refusal(&self) -> Arc<OnceLock<ServerRefusal>> {
        self.refusal.clone()
    }
}

impl BatchSource for ReplayBatches {
    fn next_batch(&mut self) -> Option<TrainBatch> {
        let (batches, shutdown) = (&mut self.batches, &self.shutdown);
        self.rt.block_on(async {
            tokio::select! { b = batches.recv() => b, _ = shutdown.cancelled() => None }
        })
    }

    /// None, with the reason logged, while the server cannot answer in [`STATS_TIMEOUT`]
    /// (the channel reconnects).
    fn table_stats(&mut self) -> Option<pb::TableStats> {
        let (client, env_id) = (&mut self.client, &self.env_id);
        let answer = self.rt.block_on(async {
            let mut request = tonic::Request::new(pb::StatsRequest {});
            request.set_timeout(STATS_TIMEOUT);
            client.stats(request).await
        });
        let found = answer.map(|stats| {
            stats
                .into_inner()
                .tables
                .into_iter()
                .find(|t| &t.env_id == env_id)
        });
        match found {
            Ok(Some(table)) => Some(table),
            Ok(None) => {
                tracing::warn!(
                    env_id,
                    "the replay server's stats have no table for this env"
                );
                None
            }
            Err(status) => {
                tracing::warn!(%status, "cannot get the replay server's stats");
                None
            }
        }
    }
}

/// Why a stream could not be opened, and how long to wait before the next try.
enum Refused {
    /// The server is not there (yet): back off, warn once.
    Unavailable(tonic::Status),
    /// The server answered and said no: retry after a pause, logging each time.
    Other,
    /// The server said no in a way no retry changes: stop.
    Lasting(ServerRefusal),
}

/// Opens sample streams one after another (one per reconnect, each with its own seed) and
/// drains each into `tx`, until `shutdown` or until the trainer is gone.
async fn run(
    client: ReplayServiceClient<Authed>,
    addr: String,
    sampling: Sampling,
    tx: mpsc::Sender<TrainBatch>,
    shutdown: CancellationToken,
    refusal: Arc<OnceLock<ServerRefusal>>,
) {
    let mut request = pb::SampleRequest {
        env_id: sampling.env_id,
        batch_size: sampling.batch_size,
        seed: 0,
        timeout_ms: SAMPLE_TIMEOUT_MS,
    };
    let mut streams = 0u64;
    let mut backoff = Duration::from_millis(200);
    let mut warned = false;
    while !shutdown.is_cancelled() {
        // 0 asks the server for an unseeded stream, so a seeded one never uses it.
        request.seed = sampling.seed.map_or(0, |s| {
            s.wrapping_add(streams.wrapping_mul(0x9E37_79B9_7F4A_7C15))
                .max(1)
        });
        streams += 1;
        let opened = tokio::select! {
            _ = shutdown.cancelled() => return,
            s = open(&client, &addr, &request) => s,
        };
        let pause = match opened {
            Ok(stream) => {
                (warned, backoff) = (false, Duration::from_millis(200));
                match drain(stream, &addr, &tx, &shutdown).await {
                    Drained::Ended => continue,
                    Drained::Done => return,
                }
            }
            Err(Refused::Other) => Duration::from_secs(5),
            Err(Refused::Lasting(r)) => {
                tracing::error!(error = %r, "the learner stops");
                // The only writer; dropping `tx` then ends the trainer's batches.
                let _ = refusal.set(r);
                return;
            }
            Err(Refused::Unavailable(e)) => {
                if !warned {
                    tracing::warn!(addr, error = %e.message(), "replay server unavailable; retrying");
                    warned = true;
                }
                let pause = backoff;
                backoff = (backoff * 2).min(Duration::from_secs(5));
                pause
            }
        };
        tokio::time::sleep(pause).await;
    }
}

/// One sample stream, or why not (logged here, except an unavailable server's).
async fn open(
    client: &ReplayServiceClient<Authed>,
    addr: &str,
    request: &pb::SampleRequest,
) -> Result<tonic::Streaming<pb::Batch>, Refused> {
    let req = pb::SampleStreamRequest {
        request: Some(request.clone()),
        count: 0,
    };
    match client.clone().sample_stream(req).await {
        Ok(r) => Ok(r.into_inner()),
        Err(e) if let Some(fix) = lasting(e.code()) => Err(Refused::Lasting(ServerRefusal {
            addr: addr.to_owned(),
            message: e.message().to_owned(),
            fix,
        })),
        Err(e) if e.code() != Code::Unavailable => {
            tracing::error!(addr, status = %e, "the replay server refused the sample stream; retrying");
            Err(Refused::Other)
        }
        Err(e) => Err(Refused::Unavailable(e)),
    }
}

/// How a stream's draining ended.
enum Drained {
    /// The stream ended or broke: open another.
    Ended,
    /// Shutdown, or the trainer dropped its end of the queue.
    Done,
}

/// Decodes the stream's batches into `tx` until it ends, breaks or is no longer wanted.
async fn drain(
    mut stream: tonic::Streaming<pb::Batch>,
    addr: &str,
    tx: &mpsc::Sender<TrainBatch>,
    shutdown: &CancellationToken,
) -> Drained {
    loop {
        let next = tokio::select! {
            _ = shutdown.cancelled() => return Drained::Done,
            m = stream.message() => m,
        };
        match next {
            Ok(Some(batch)) => match TrainBatch::from_proto(&batch) {
                Ok(b) => {
                    if tx.send(b).await.is_err() {
                        return Drained::Done;
                    }
                }
                Err(e) => {
                    tracing::error!(error = %e, "malformed batch from the replay server; skipped")
                }
            },
            Ok(None) => return Drained::Ended,
            // The rate limiter held the batch back: the actors are behind. Ask again.
            Err(s) if s.code() == Code::DeadlineExceeded => return Drained::Ended,
            Err(s) => {
                tracing::warn!(addr, status = %s, "sample stream broke; reconnecting");
                return Drained::Ended;
            }
        }
    }
}
