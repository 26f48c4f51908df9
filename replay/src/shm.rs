//! The shared-memory transport: actors on this host hand episodes over iceoryx2 instead of
//! gRPC, with the same validation, augmentation, stats and acknowledgements.
//!
//! Two iceoryx2 services per server, named from `--shm-service` (default `ker/v1/episodes`):
//! - a request-response service: the request is an [`EpisodeHeader`] plus the encoded
//!   `ker.v1.Episode`, the response the encoded `ker.v1.InsertAck`, routed back to the
//!   client that asked (so an actor learns exactly what was stored, as with gRPC);
//! - an event service (`…/ready`) that actors notify after each request, so this listener
//!   sleeps in the kernel until there is work instead of polling.
//!
//! Neither service overflows safely: a full buffer makes the sender wait or fail, never
//! overwrites. Every request that cannot be decoded is answered with an error and counted,
//! every response that cannot be delivered is counted, and dead actors' resources
//! (kill -9) are reclaimed on the next tick and counted. Everything iceoryx2 runs on one
//! thread. An insert is polled there once, which finishes it unless the rate limiter holds
//! it back; then it finishes on the tokio runtime and its request waits for the ack, so one
//! actor held back (or its eval episodes) never stalls the others, as with gRPC streams.

use std::collections::HashMap;
use std::future::Future;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::task::{Context, Poll, Waker};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use iceoryx2::active_request::ActiveRequest;
use iceoryx2::prelude::*;
use ker_proto::v1 as pb;
use prost::Message;
use tokio::runtime::Handle;
use tokio_util::sync::CancellationToken;

use crate::error::ShmError;
use crate::server::{Replay, refusal};
use crate::shm_payload::{EpisodeHeader, FORMAT};

/// How the shared-memory listener is set up.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ShmConfig {
    /// Request-response service name; the event service is this plus `/ready`.
    pub service: String,
    /// Actor processes (iceoryx2 clients, notifiers and nodes) the services admit at once.
    pub max_actors: usize,
    /// Requests one actor may have unanswered; the actor's `--max-in-flight` must not exceed it.
    pub max_in_flight: usize,
    /// Largest encoded episode accepted, in bytes (as gRPC's --max-message-bytes).
    pub max_episode_bytes: usize,
}

impl Default for ShmConfig {
    /// Room for 64 actors and an eval actor with spares, and the actors' default in-flight
    /// 4. Not larger: iceoryx2 0.10 pays for each actor connecting or leaving with a scan
    /// proportional to max_actors × max_in_flight (measured: 0.5 s of server CPU at
    /// 128 × 16, 30 ms at 16 × 8).
    fn default() -> Self {
        Self { service: "ker/v1/episodes".into(), max_actors: 80, max_in_flight: 4, max_episode_bytes: 4 << 20 }
    }
}

/// How long the listener sleeps without events before it looks for dead actors and for
/// shutdown.
const TICK: Duration = Duration::from_millis(250);
/// How often it looks for inserts the rate limiter released while some are held back.
const WAITING_TICK: Duration = Duration::from_millis(1);

type Request = ActiveRequest<ipc::Service, [u8], EpisodeHeader, [u8], ()>;

/// The running listener; [`ShmListener::join`] waits for it after shutdown is cancelled.
pub struct ShmListener {
    thread: JoinHandle<()>,
}

impl ShmListener {
    /// Creates (or, after a crash, reclaims and reopens) the services and starts serving them
    /// on a thread of its own. Fails if the services cannot be set up.
    pub fn start(replay: Arc<Replay>, config: ShmConfig, shutdown: CancellationToken) -> Result<Self, ShmError> {
        let runtime = Handle::current();
        let (ready_tx, ready_rx) = std::sync::mpsc::channel();
        let thread = std::thread::Builder::new()
            .name("shm-listener".into())
            .spawn(move || match Endpoint::open(&config) {
                Ok(endpoint) => {
                    replay.shm.set_service(&config.service);
                    let _ = ready_tx.send(Ok(()));
                    endpoint.serve(&replay, &config, &runtime, &shutdown);
                }
                Err(e) => {
                    let _ = ready_tx.send(Err(e));
                }
            })
            .map_err(|e| ShmError::Setup(format!("cannot start the listener thread: {e}")))?;
        match ready_rx.recv() {
            Ok(Ok(())) => Ok(Self { thread }),
            Ok(Err(e)) => Err(e),
            Err(_) => Err(ShmError::Setup("the listener thread died during set-up".into())),
        }
    }

    pub fn join(self) {
        let _ = self.thread.join();
    }
}

/// The iceoryx2 objects, alive for as long as the listener runs.
struct Endpoint {
    node: Node<ipc::Service>,
    server: iceoryx2::port::server::Server<ipc::Service, [u8], EpisodeHeader, [u8], ()>,
    listener: iceoryx2::port::listener::Listener<ipc::Service>,
}

fn setup<E: std::fmt::Debug>(what: &str, service: &str) -> impl FnOnce(E) -> ShmError {
    let what = what.to_owned();
    let service = service.to_owned();
    move |e| ShmError::Setup(format!("{what} for service {service:?}: {e:?}"))
}

impl Endpoint {
    fn open(config: &ShmConfig) -> Result<Self, ShmError> {
        let name = &config.service;
        let node = NodeBuilder::new()
            .name(&NodeName::new("ker-replay").map_err(setup("node name", name))?)
            // tokio handles SIGINT/SIGTERM; shutdown reaches this thread as a cancellation.
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(setup("cannot create the iceoryx2 node", name))?;
        // A server killed earlier leaves its ports behind; reclaim them before reopening.
        let cleaned = node.try_cleanup_dead_nodes();
        if cleaned.cleanups > 0 {
            tracing::warn!(nodes = cleaned.cleanups, "reclaimed iceoryx2 resources of dead processes");
        }
        let nodes = config.max_actors + 1;
        let service = node
            .service_builder(&ServiceName::new(name).map_err(setup("bad --shm-service name", name))?)
            .request_response::<[u8], [u8]>()
            .request_user_header::<EpisodeHeader>()
            .enable_safe_overflow_for_requests(false)
            .enable_safe_overflow_for_responses(false)
            .max_clients(config.max_actors)
            .max_servers(1)
            .max_nodes(nodes)
            .max_active_requests_per_client(config.max_in_flight)
            .max_loaned_requests(config.max_in_flight)
            .max_response_buffer_size(1)
            .open_or_create()
            .map_err(setup("cannot create or open the request-response service", name))?;
        let server = service
            .server_builder()
            .initial_max_slice_len(256)
            .allocation_strategy(AllocationStrategy::PowerOfTwo)
            .create()
            .map_err(setup("cannot create the server port (is another replay server serving it?)", name))?;
        let ready = format!("{name}/ready");
        let event = node
            .service_builder(&ServiceName::new(&ready).map_err(setup("bad event service name", &ready))?)
            .event()
            .max_notifiers(config.max_actors)
            .max_listeners(2)
            .max_nodes(nodes)
            .open_or_create()
            .map_err(setup("cannot create or open the event service", &ready))?;
        let listener = event.listener_builder().create().map_err(setup("cannot create the listener", &ready))?;
        tracing::info!(service = %name, max_actors = config.max_actors, "shared-memory listener ready");
        Ok(Self { node, server, listener })
    }

    fn serve(self, replay: &Arc<Replay>, config: &ShmConfig, runtime: &Handle, shutdown: &CancellationToken) {
        // Inserts the rate limiter holds back finish on the runtime; their requests wait here.
        let (done_tx, done_rx) = std::sync::mpsc::channel::<(u64, pb::InsertAck)>();
        let mut waiting: HashMap<u64, Request> = HashMap::new();
        let mut next_key = 0u64;
        let mut last_cleanup = Instant::now();
        while !shutdown.is_cancelled() {
            let nap = if waiting.is_empty() { TICK } else { WAITING_TICK };
            if let Err(e) = self.listener.timed_wait(|_| {}, nap) {
                tracing::error!(error = ?e, "shared-memory listener cannot wait for events; stopping it");
                return;
            }
            loop {
                match self.server.receive() {
                    Ok(Some(request)) => {
                        let header = *request.user_header();
                        match decode(&header, request.payload(), config.max_episode_bytes) {
                            Ok(episode) => {
                                replay.shm.episodes.fetch_add(1, Ordering::Relaxed);
                                let key = next_key;
                                next_key += 1;
                                match start_insert(replay, episode, runtime, shutdown, key, &done_tx) {
                                    Some(ack) => respond(&request, &ack, replay),
                                    None => {
                                        waiting.insert(key, request);
                                    }
                                }
                            }
                            Err(error) => {
                                replay.shm.malformed.fetch_add(1, Ordering::Relaxed);
                                tracing::debug!(%error, sequence = header.sequence, "malformed shared-memory episode");
                                respond(&request, &refusal(header.sequence, error), replay);
                            }
                        }
                    }
                    Ok(None) => break,
                    Err(e) => {
                        tracing::warn!(error = ?e, "cannot receive a shared-memory request");
                        break;
                    }
                }
            }
            while let Ok((key, ack)) = done_rx.try_recv() {
                if let Some(request) = waiting.remove(&key) {
                    respond(&request, &ack, replay);
                }
            }
            if last_cleanup.elapsed() >= TICK {
                last_cleanup = Instant::now();
                let cleaned = self.node.try_cleanup_dead_nodes();
                if cleaned.cleanups > 0 {
                    replay.shm.dead_actors.fetch_add(cleaned.cleanups, Ordering::Relaxed);
                    tracing::warn!(nodes = cleaned.cleanups, "an actor died without closing; reclaimed its shared memory");
                }
            }
        }
        // Inserts still waiting are abandoned unanswered: their actors resend them to the next server.
        tracing::info!(abandoned = waiting.len(), "shared-memory listener stopped");
    }
}

/// Runs an insert as far as it goes without waiting: its ack when it is done at once (the
/// usual case), else None after handing the rest to the runtime, which sends the ack with
/// `key` when the rate limiter lets it through (or drops it at shutdown).
fn start_insert(
    replay: &Arc<Replay>,
    episode: pb::Episode,
    runtime: &Handle,
    shutdown: &CancellationToken,
    key: u64,
    done: &std::sync::mpsc::Sender<(u64, pb::InsertAck)>,
) -> Option<pb::InsertAck> {
    let replay = replay.clone();
    let mut insert = Box::pin(async move { replay.insert(episode).await });
    let _context = runtime.enter();
    if let Poll::Ready(ack) = insert.as_mut().poll(&mut Context::from_waker(Waker::noop())) {
        return Some(ack);
    }
    let (done, shutdown) = (done.clone(), shutdown.clone());
    runtime.spawn(async move {
        tokio::select! {
            ack = insert => { let _ = done.send((key, ack)); }
            _ = shutdown.cancelled() => {}
        }
    });
    None
}

/// Sends `ack` as the response to `request`, counting it when the actor is gone.
fn respond(request: &Request, ack: &pb::InsertAck, replay: &Replay) {
    let bytes = ack.encode_to_vec();
    let sent = request
        .loan_slice_uninit(bytes.len())
        .map_err(|e| format!("{e:?}"))
        .and_then(|r| r.write_from_slice(&bytes).send().map_err(|e| format!("{e:?}")));
    if let Err(e) = sent {
        replay.shm.undelivered_acks.fetch_add(1, Ordering::Relaxed);
        tracing::warn!(error = %e, sequence = ack.sequence, "cannot deliver a shared-memory ack (actor gone?)");
    }
}

/// The episode a request carries, or why it is malformed (naming the field).
pub fn decode(header: &EpisodeHeader, payload: &[u8], max_bytes: usize) -> Result<pb::Episode, String> {
    if header.format != FORMAT {
        return Err(format!("header.format: {} is not this server's format {FORMAT}; update the actor or the server", header.format));
    }
    if header.payload_len as usize != payload.len() {
        return Err(format!("header.payload_len: {} but the payload has {} bytes", header.payload_len, payload.len()));
    }
    if payload.len() > max_bytes {
        return Err(format!("payload: {} bytes exceed --shm-max-episode-bytes {max_bytes}", payload.len()));
    }
    let episode = pb::Episode::decode(payload).map_err(|e| format!("payload: not an encoded ker.v1.Episode ({e})"))?;
    if episode.sequence != header.sequence {
        return Err(format!("sequence: {} in the episode but {} in the header", episode.sequence, header.sequence));
    }
    Ok(episode)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header(payload: &[u8], sequence: u64) -> EpisodeHeader {
        EpisodeHeader { format: FORMAT, payload_len: payload.len() as u32, sequence }
    }

    #[test]
    fn decode_names_what_is_wrong() {
        let episode = pb::Episode { env_id: "FetchPush-v4".into(), sequence: 7, ..Default::default() };
        let bytes = episode.encode_to_vec();
        assert_eq!(decode(&header(&bytes, 7), &bytes, 1 << 20).unwrap(), episode);
        let wrong_format = EpisodeHeader { format: FORMAT + 1, ..header(&bytes, 7) };
        assert!(decode(&wrong_format, &bytes, 1 << 20).unwrap_err().starts_with("header.format"));
        let short = &bytes[..bytes.len() - 1];
        assert!(decode(&header(&bytes, 7), short, 1 << 20).unwrap_err().starts_with("header.payload_len"));
        assert!(decode(&header(short, 7), short, 1 << 20).unwrap_err().starts_with("payload: not an encoded"));
        assert!(decode(&header(&bytes, 7), &bytes, 4).unwrap_err().contains("--shm-max-episode-bytes"));
        assert!(decode(&header(&bytes, 8), &bytes, 1 << 20).unwrap_err().starts_with("sequence"));
    }
}
