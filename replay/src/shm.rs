//! The shared-memory transport: actors on this host hand episodes over iceoryx2 instead of
//! gRPC, with the same validation, augmentation, stats and acknowledgements.
//!
//! Two iceoryx2 services per server, named from `--shm-service` (default `ker/v1/episodes`):
//! - a request-response service: the request is an [`EpisodeHeader`] plus an encoded
//!   `ker.v1.EpisodeBatch` (the episodes an actor had waiting), the response an encoded
//!   `ker.v1.InsertAckBatch` with one ack per episode, routed back to the client that asked
//!   (so an actor learns exactly what was stored, as with gRPC);
//! - an event service (`…/ready`) that actors notify after each request, so this listener
//!   sleeps in the kernel until there is work instead of polling.
//!
//! Neither service overflows safely: a full buffer makes the sender wait or fail, never
//! overwrites. Every request that cannot be decoded is answered with an error for each of
//! its episodes and counted, every response that cannot be delivered is counted, and dead
//! actors' resources (kill -9) are reclaimed within [`DEAD_ACTOR_SCAN`] and counted.
//! Everything iceoryx2 runs on one thread. A request's inserts are polled there once,
//! which finishes them unless one has to wait (for the rate limiter, or for the write-ahead
//! log's sync to disk with a data directory); then they finish on the tokio runtime, which
//! wakes this thread through an eventfd, and the request waits for its acks, so one actor held back (or its eval episodes) never stalls the others, as with
//! gRPC streams. Requests are served in rounds, each actor's first before anyone's second
//! (see `Session::take_requests`), so no actor starves behind others that send again.
//! An answered request is held until its actor has taken the answer, and a stopping
//! listener answers the requests whose inserts are under way and waits for them to be
//! taken (up to [`DRAIN`]): an answer that left with the server would have its episodes
//! stored twice by the resend. Episodes that shutdown gave up while the rate limiter held
//! them back are answered [`GIVEN_UP`], so the actor resends those and not the ones stored
//! before them in the same request.

use std::collections::HashMap;
use std::future::Future;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::task::{Context, Poll, Waker};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use iceoryx2::active_request::ActiveRequest;
use iceoryx2::prelude::*;
use iceoryx2::service::builder::request_response::{
    RequestResponseOpenError, RequestResponseOpenOrCreateError,
};
use ker_proto::v1 as pb;
use prost::Message;
use rustix::event::{EventfdFlags, PollFd, PollFlags, Timespec, eventfd, poll};
use rustix::fd::{BorrowedFd, OwnedFd};
use rustix::io::Errno;
use tokio::runtime::Handle;
use tokio_util::sync::CancellationToken;

use crate::error::ShmError;
use crate::server::{Replay, refusal};
use crate::shm_payload::{EpisodeHeader, FORMAT, GIVEN_UP};

/// How the shared-memory listener is set up.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ShmConfig {
    /// Request-response service name; the event service is this plus `/ready`.
    pub service: String,
    /// Actor processes (iceoryx2 clients, notifiers and nodes) the services admit at once.
    pub max_actors: usize,
    /// Requests one actor may have unanswered; an actor's larger `--max-in-flight` is capped to it.
    pub max_in_flight: usize,
    /// Largest encoded episode accepted, in bytes (the server's --max-message-bytes, as for gRPC); a request
    /// may hold up to [`crate::shm_payload::MAX_EPISODES_PER_REQUEST`] of them.
    pub max_episode_bytes: usize,
}

/// How long the listener sleeps without events before it looks for shutdown.
const TICK: Duration = Duration::from_millis(250);
/// How often it looks for actors that died without closing. Not every tick: iceoryx2 0.10
/// reads every node's files to find the dead ones, which costs an idle server with many
/// actors connected real work, and a dead actor only holds one of the `max_actors` slots
/// until then.
const DEAD_ACTOR_SCAN: Duration = Duration::from_secs(5);
/// How long a stopping listener waits for the inserts the rate limiter had let in to be
/// stored and logged, so that it can answer their requests before it goes.
const DRAIN: Duration = Duration::from_secs(5);

type Request = ActiveRequest<ipc::Service, [u8], EpisodeHeader, [u8], ()>;

/// The running listener; [`ShmListener::join`] waits for it after shutdown is cancelled.
pub struct ShmListener {
    thread: JoinHandle<()>,
}

impl ShmListener {
    /// Creates (or, after a crash, reclaims and reopens) the services and starts serving them
    /// on a thread of its own. Fails if the services cannot be set up.
    pub fn start(
        replay: Arc<Replay>,
        config: ShmConfig,
        shutdown: CancellationToken,
    ) -> Result<Self, ShmError> {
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
            Err(_) => Err(ShmError::Setup(
                "the listener thread died during set-up".into(),
            )),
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
    /// An eventfd the runtime writes when an insert the rate limiter held back is done, so
    /// the listener sleeps until then instead of polling for it.
    finished: Arc<OwnedFd>,
}

fn setup<E: std::fmt::Debug>(what: &str, service: &str) -> impl FnOnce(E) -> ShmError {
    let what = what.to_owned();
    let service = service.to_owned();
    move |e| ShmError::Setup(format!("{what} for service {service:?}: {e:?}"))
}

/// Actors connected to a stopped server keep its service, and with it that server's limits,
/// which a server asking for more cannot reopen.
const STALE_LIMITS: &str = "cannot raise --shm-max-actors or --shm-max-in-flight while actors of an earlier server still hold \
     the service (stop them first, or serve a new --shm-service)";

/// Whether the service exists with lower limits than this server asks for.
fn smaller_limits(e: &RequestResponseOpenOrCreateError) -> bool {
    use RequestResponseOpenError::*;
    matches!(
        e,
        RequestResponseOpenOrCreateError::RequestResponseOpenError(
            DoesNotSupportRequestedAmountOfClients
                | DoesNotSupportRequestedAmountOfNodes
                | DoesNotSupportRequestedAmountOfActiveRequestsPerClient
                | DoesNotSupportRequestedAmountOfClientRequestLoans
        )
    )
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
            tracing::warn!(
                nodes = cleaned.cleanups,
                "reclaimed iceoryx2 resources of dead processes"
            );
        }
        let nodes = config.max_actors + 1;
        let service = node
            .service_builder(
                &ServiceName::new(name).map_err(setup("bad --shm-service name", name))?,
            )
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
            .map_err(|e| {
                let what = if smaller_limits(&e) {
                    STALE_LIMITS
                } else {
                    "cannot create or open the request-response service"
                };
                setup(what, name)(e)
            })?;
        let server = service
            .server_builder()
            .initial_max_slice_len(256)
            .allocation_strategy(AllocationStrategy::PowerOfTwo)
            .create()
            .map_err(setup(
                "cannot create the server port (is another replay server serving it?)",
                name,
            ))?;
        let ready = format!("{name}/ready");
        let event = node
            .service_builder(
                &ServiceName::new(&ready).map_err(setup("bad event service name", &ready))?,
            )
            .event()
            // Actors only ever notify event 0, and each wake scans every possible id (255 by default).
            .event_id_max_value(0)
            .max_notifiers(config.max_actors)
            .max_listeners(2)
            .max_nodes(nodes)
            .open_or_create()
            .map_err(setup("cannot create or open the event service", &ready))?;
        let listener = event
            .listener_builder()
            .create()
            .map_err(setup("cannot create the listener", &ready))?;
        let finished = eventfd(0, EventfdFlags::NONBLOCK | EventfdFlags::CLOEXEC)
            .map_err(setup("cannot create an eventfd", name))?;
        tracing::info!(service = %name, max_actors = config.max_actors, "shared-memory listener ready");
        Ok(Self {
            node,
            server,
            listener,
            finished: Arc::new(finished),
        })
    }

    /// Sleeps until an actor notifies, a held-back insert finishes, or [`TICK`] passes.
    /// poll(2) on the listener's socket rather than iceoryx2's own waits, which switch the
    /// socket between blocking and not and set its timeout on every wake, or (its WaitSet)
    /// check each ready descriptor with fcntl: syscalls this loop has no need for.
    fn sleep(&self) -> rustix::io::Result<()> {
        // SAFETY: the descriptor is the listener's, which outlives this borrow.
        let socket =
            unsafe { BorrowedFd::borrow_raw(self.listener.file_descriptor().native_handle()) };
        let mut fds = [
            PollFd::new(&socket, PollFlags::IN),
            PollFd::new(&*self.finished, PollFlags::IN),
        ];
        let tick = Timespec::try_from(TICK).expect("TICK fits a timespec");
        match poll(&mut fds, Some(&tick)) {
            // A signal (SIGCONT after a stop, one of tokio's) cut the sleep short: look for work.
            Ok(_) | Err(Errno::INTR) => {}
            Err(e) => return Err(e),
        }
        if !fds[1].revents().is_empty() {
            // Resets the counter; the finished inserts' acks are in the channel.
            let _ = rustix::io::read(&*self.finished, &mut [0u8; 8]);
        }
        Ok(())
    }

    fn serve(
        &self,
        replay: &Arc<Replay>,
        config: &ShmConfig,
        runtime: &Handle,
        shutdown: &CancellationToken,
    ) {
        let mut session = Session::new(self, replay, config, runtime, shutdown);
        while !shutdown.is_cancelled() {
            if let Err(e) = self.sleep() {
                tracing::error!(error = %e, "shared-memory listener cannot wait for events; stopping it");
                return;
            }
            // Take the notifications before the requests: one sent after this wakes the next sleep.
            if let Err(e) = self.listener.try_wait(|_| {}) {
                tracing::error!(error = ?e, "shared-memory listener cannot take its events; stopping it");
                return;
            }
            session.take_requests();
            session.answer_finished();
            session.release_taken();
            session.reclaim_dead_actors();
        }
        let (abandoned, not_taken) = session.drain(Instant::now() + DRAIN);
        tracing::info!(abandoned, not_taken, "shared-memory listener stopped");
    }
}

/// The listener loop's state between wakes.
struct Session<'a> {
    endpoint: &'a Endpoint,
    replay: &'a Arc<Replay>,
    config: &'a ShmConfig,
    runtime: &'a Handle,
    shutdown: &'a CancellationToken,
    /// Where held-back inserts send their acks; `finished` receives them.
    report: Report,
    finished: std::sync::mpsc::Receiver<(u64, pb::InsertAckBatch)>,
    /// Requests whose inserts the rate limiter holds back, by key.
    waiting: HashMap<u64, Request>,
    /// Requests answered whose actors have not yet taken the answer.
    answered: Vec<Request>,
    next_key: u64,
    last_cleanup: Instant,
}

impl<'a> Session<'a> {
    fn new(
        endpoint: &'a Endpoint,
        replay: &'a Arc<Replay>,
        config: &'a ShmConfig,
        runtime: &'a Handle,
        shutdown: &'a CancellationToken,
    ) -> Self {
        let (acks, finished) = std::sync::mpsc::channel();
        Self {
            endpoint,
            replay,
            config,
            runtime,
            shutdown,
            report: Report {
                acks,
                wake: endpoint.finished.clone(),
            },
            finished,
            waiting: HashMap::new(),
            answered: Vec::new(),
            next_key: 0,
            last_cleanup: Instant::now(),
        }
    }

    /// Handles every request queued now, in rounds: all that are queued are taken first,
    /// then handled each actor's first before anyone's second. iceoryx2's `receive` looks
    /// at the clients from the first on every call, so taking and handling one at a time
    /// lets an actor that is answered early send again and be served again before those
    /// further down are served once: under load, the last actors would starve.
    fn take_requests(&mut self) {
        loop {
            let mut round = Vec::new();
            loop {
                match self.endpoint.server.receive() {
                    Ok(Some(request)) => round.push(request),
                    Ok(None) => break,
                    Err(e) => {
                        tracing::warn!(error = ?e, "cannot receive a shared-memory request");
                        break;
                    }
                }
            }
            if round.is_empty() {
                return;
            }
            for request in interleaved(round, |r| r.origin()) {
                self.handle(request);
            }
        }
    }

    /// Decodes one request and starts its inserts; answers it at once unless the rate
    /// limiter holds them back.
    fn handle(&mut self, request: Request) {
        let replay = self.replay;
        replay.shm.requests.fetch_add(1, Ordering::Relaxed);
        let header = *request.user_header();
        let episodes = match decode(&header, request.payload(), self.config.max_episode_bytes) {
            Ok(episodes) => episodes,
            Err(error) => {
                replay.shm.malformed.fetch_add(1, Ordering::Relaxed);
                tracing::debug!(%error, sequence = header.sequence, "malformed shared-memory request");
                self.respond(request, &refusals(&header, &error));
                return;
            }
        };
        replay
            .shm
            .episodes
            .fetch_add(episodes.len() as u64, Ordering::Relaxed);
        let key = self.next_key;
        self.next_key += 1;
        match start_inserts(
            replay,
            episodes,
            self.runtime,
            self.shutdown,
            key,
            &self.report,
        ) {
            Poll::Ready(acks) => self.respond(request, &acks),
            Poll::Pending => {
                self.waiting.insert(key, request);
            }
        }
    }

    /// Answers the requests whose held-back inserts have finished.
    fn answer_finished(&mut self) {
        while let Ok(done) = self.finished.try_recv() {
            self.answer(done);
        }
    }

    /// Answers a request whose inserts are done.
    fn answer(&mut self, (key, acks): (u64, pb::InsertAckBatch)) {
        if let Some(request) = self.waiting.remove(&key) {
            self.respond(request, &acks);
        }
    }

    /// Sends `acks` as the response to `request`, which is held until its actor has taken
    /// the answer: a server that went away first would take the answer with it.
    fn respond(&mut self, request: Request, acks: &pb::InsertAckBatch) {
        if respond(&request, acks, self.replay) {
            self.answered.push(request);
        }
    }

    /// Lets go of the requests whose actors have taken their answers (or are gone).
    fn release_taken(&mut self) {
        self.answered.retain(|r| r.is_connected());
    }

    /// After shutdown: answers the held-back requests as their inserts end (the rate limiter
    /// gives the held ones up at once, the admitted ones are being stored), then waits for
    /// the actors to take the answers, until `deadline`; the count of requests left
    /// unanswered, and of answers not taken.
    fn drain(&mut self, deadline: Instant) -> (usize, usize) {
        while !self.waiting.is_empty() {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.finished.recv_timeout(left) {
                Ok(done) => self.answer(done),
                Err(_) => break,
            }
        }
        self.release_taken();
        while !self.answered.is_empty() && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(1));
            self.release_taken();
        }
        (self.waiting.len(), self.answered.len())
    }

    /// Every [`DEAD_ACTOR_SCAN`]: reclaims what killed actors left behind.
    fn reclaim_dead_actors(&mut self) {
        if self.last_cleanup.elapsed() < DEAD_ACTOR_SCAN {
            return;
        }
        self.last_cleanup = Instant::now();
        let cleaned = self.endpoint.node.try_cleanup_dead_nodes();
        if cleaned.cleanups > 0 {
            self.replay
                .shm
                .dead_actors
                .fetch_add(cleaned.cleanups, Ordering::Relaxed);
            tracing::warn!(
                nodes = cleaned.cleanups,
                "an actor died without closing; reclaimed its shared memory"
            );
        }
    }
}

/// `items` reordered so that each key's first comes before any key's second, and so on,
/// each key's items keeping their order.
fn interleaved<T, K: std::hash::Hash + Eq>(items: Vec<T>, key: impl Fn(&T) -> K) -> Vec<T> {
    let mut seen: HashMap<K, usize> = HashMap::new();
    let mut ranked: Vec<(usize, T)> = items
        .into_iter()
        .map(|item| {
            let rank = seen.entry(key(&item)).or_insert(0);
            *rank += 1;
            (*rank, item)
        })
        .collect();
    // Stable, so equal ranks keep the order they arrived in.
    ranked.sort_by_key(|(rank, _)| *rank);
    ranked.into_iter().map(|(_, item)| item).collect()
}

/// How inserts the rate limiter held back hand their acks to the listener.
#[derive(Clone)]
struct Report {
    /// The acks, with the key of the request they answer.
    acks: std::sync::mpsc::Sender<(u64, pb::InsertAckBatch)>,
    /// The listener's eventfd, written after each send so that it wakes.
    wake: Arc<OwnedFd>,
}

impl Report {
    fn send(&self, key: u64, acks: pb::InsertAckBatch) {
        if self.acks.send((key, acks)).is_ok() {
            let _ = rustix::io::write(&*self.wake, &1u64.to_ne_bytes());
        }
    }
}

/// Runs a request's inserts, in order, as far as they go without waiting: their acks when
/// they are done at once (the usual case), else Pending after handing the rest to the
/// runtime, which reports the acks when the rate limiter lets them through and they are
/// logged. Shutdown gives up the episodes from the first one the limiter holds back: each
/// is answered [`given_up`], so that its actor resends those alone, never the ones before
/// them, which are stored.
fn start_inserts(
    replay: &Arc<Replay>,
    episodes: Vec<Decoded>,
    runtime: &Handle,
    shutdown: &CancellationToken,
    key: u64,
    report: &Report,
) -> Poll<pb::InsertAckBatch> {
    let replay = replay.clone();
    let shutdown = shutdown.clone();
    let mut inserts = Box::pin(async move {
        let mut acks = Vec::with_capacity(episodes.len());
        let mut stopped = false;
        for episode in episodes {
            acks.push(match episode {
                Err((sequence, error)) => replay.refuse(sequence, error),
                Ok(episode) if stopped => given_up(episode.sequence),
                Ok(episode) => {
                    let sequence = episode.sequence;
                    let ack = replay.insert_unless(episode, shutdown.cancelled()).await;
                    stopped = ack.is_none();
                    ack.unwrap_or_else(|| given_up(sequence))
                }
            });
        }
        pb::InsertAckBatch { acks }
    });
    let _context = runtime.enter();
    let now = inserts
        .as_mut()
        .poll(&mut Context::from_waker(Waker::noop()));
    if now.is_pending() {
        let report = report.clone();
        runtime.spawn(async move { report.send(key, inserts.await) });
    }
    now
}

/// The ack of an episode not stored because the server stopped first.
fn given_up(sequence: u64) -> pb::InsertAck {
    pb::InsertAck {
        sequence,
        error_code: GIVEN_UP as i32,
        error: "not stored: the replay server stopped first; send it again".to_owned(),
        ..Default::default()
    }
}

/// The answer to a request that does not decode: `error` for each episode its header
/// announces (one when the count itself is out of range).
fn refusals(header: &EpisodeHeader, error: &str) -> pb::InsertAckBatch {
    let count = header.episode_count().unwrap_or(1);
    let acks = (0..count as u64)
        .map(|i| refusal(header.sequence.wrapping_add(i), error.to_owned()))
        .collect();
    pb::InsertAckBatch { acks }
}

/// Sends `acks` as the response to `request`; false, counted, when the actor is gone.
fn respond(request: &Request, acks: &pb::InsertAckBatch, replay: &Replay) -> bool {
    let bytes = acks.encode_to_vec();
    let sent = request
        .loan_slice_uninit(bytes.len())
        .map_err(|e| format!("{e:?}"))
        .and_then(|r| {
            r.write_from_slice(&bytes)
                .send()
                .map_err(|e| format!("{e:?}"))
        });
    if let Err(e) = sent {
        replay.shm.undelivered_acks.fetch_add(1, Ordering::Relaxed);
        let sequence = acks.acks.first().map_or(0, |a| a.sequence);
        tracing::warn!(error = %e, sequence, "cannot deliver a shared-memory ack (actor gone?)");
        return false;
    }
    true
}

/// One episode of a request: itself, or its sequence and why it is refused on its own.
pub type Decoded = Result<pb::Episode, (u64, String)>;

/// The episodes a request carries, an episode larger than the limit refused alone, or why
/// the request as a whole is malformed (naming the field).
pub fn decode(
    header: &EpisodeHeader,
    payload: &[u8],
    max_episode_bytes: usize,
) -> Result<Vec<Decoded>, String> {
    if header.format != FORMAT {
        return Err(format!(
            "header.format: {} is not this server's format {FORMAT}; update the actor or the server",
            header.format
        ));
    }
    let count = header.episode_count()?;
    if header.payload_len as usize != payload.len() {
        return Err(format!(
            "header.payload_len: {} but the payload has {} bytes",
            header.payload_len,
            payload.len()
        ));
    }
    if payload.len() > max_episode_bytes.saturating_mul(count) {
        return Err(format!(
            "payload: {} bytes for {count} episodes exceed --max-message-bytes {max_episode_bytes} each",
            payload.len()
        ));
    }
    // One copy of the whole request, which the episodes' byte fields then share, instead of
    // an allocation and a copy for each field of each episode.
    let batch = pb::EpisodeBatch::decode(prost::bytes::Bytes::copy_from_slice(payload))
        .map_err(|e| format!("payload: not an encoded ker.v1.EpisodeBatch ({e})"))?;
    if batch.episodes.len() != count {
        return Err(format!(
            "header.episodes: {count} but the payload holds {}",
            batch.episodes.len()
        ));
    }
    for (i, episode) in batch.episodes.iter().enumerate() {
        let expected = header.sequence.wrapping_add(i as u64);
        if episode.sequence != expected {
            return Err(format!(
                "episodes[{i}].sequence: {} but the header's sequence makes it {expected}",
                episode.sequence
            ));
        }
    }
    let sized = |episode: pb::Episode| match episode.encoded_len() {
        bytes if bytes > max_episode_bytes => Err((
            episode.sequence,
            format!("episode: {bytes} bytes exceed --max-message-bytes {max_episode_bytes}"),
        )),
        _ => Ok(episode),
    };
    Ok(batch.episodes.into_iter().map(sized).collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::shm_payload::MAX_EPISODES_PER_REQUEST;

    fn batch(sequences: &[u64]) -> (Vec<pb::Episode>, Vec<u8>) {
        let episodes: Vec<_> = sequences
            .iter()
            .map(|&sequence| pb::Episode {
                env_id: "FetchPush-v4".into(),
                sequence,
                ..Default::default()
            })
            .collect();
        let bytes = pb::EpisodeBatch {
            episodes: episodes.clone(),
        }
        .encode_to_vec();
        (episodes, bytes)
    }

    fn header(payload: &[u8], sequence: u64, episodes: u32) -> EpisodeHeader {
        EpisodeHeader {
            format: FORMAT,
            payload_len: payload.len() as u32,
            sequence,
            episodes,
        }
    }

    fn decoded(episodes: Vec<pb::Episode>) -> Vec<Decoded> {
        episodes.into_iter().map(Ok).collect()
    }

    #[test]
    fn decode_names_what_is_wrong() {
        let (episodes, bytes) = batch(&[7]);
        assert_eq!(
            decode(&header(&bytes, 7, 1), &bytes, 1 << 20).unwrap(),
            decoded(episodes)
        );
        let wrong_format = EpisodeHeader {
            format: FORMAT + 1,
            ..header(&bytes, 7, 1)
        };
        assert!(
            decode(&wrong_format, &bytes, 1 << 20)
                .unwrap_err()
                .starts_with("header.format")
        );
        let short = &bytes[..bytes.len() - 1];
        assert!(
            decode(&header(&bytes, 7, 1), short, 1 << 20)
                .unwrap_err()
                .starts_with("header.payload_len")
        );
        assert!(
            decode(&header(short, 7, 1), short, 1 << 20)
                .unwrap_err()
                .starts_with("payload: not an encoded")
        );
        assert!(
            decode(&header(&bytes, 7, 1), &bytes, 4)
                .unwrap_err()
                .contains("bytes for 1 episodes exceed --max-message-bytes")
        );
        assert!(
            decode(&header(&bytes, 8, 1), &bytes, 1 << 20)
                .unwrap_err()
                .starts_with("episodes[0].sequence")
        );
        for count in [0, MAX_EPISODES_PER_REQUEST + 1] {
            assert!(
                decode(&header(&bytes, 7, count), &bytes, 1 << 20)
                    .unwrap_err()
                    .starts_with("header.episodes: ")
            );
        }
    }

    #[test]
    fn a_batch_decodes_in_order_with_consecutive_sequences() {
        let (episodes, bytes) = batch(&[3, 4, 5]);
        assert_eq!(
            decode(&header(&bytes, 3, 3), &bytes, 1 << 20).unwrap(),
            decoded(episodes.clone())
        );
        assert!(
            decode(&header(&bytes, 3, 2), &bytes, 1 << 20)
                .unwrap_err()
                .contains("the payload holds 3")
        );
        let (_, gap) = batch(&[3, 5]);
        assert!(
            decode(&header(&gap, 3, 2), &gap, 1 << 20)
                .unwrap_err()
                .starts_with("episodes[1].sequence: 5")
        );
    }

    #[test]
    fn an_episode_over_the_size_limit_is_refused_alone() {
        let (mut episodes, _) = batch(&[3, 4, 5]);
        episodes[1].actor_id = "x".repeat(200);
        let bytes = pb::EpisodeBatch {
            episodes: episodes.clone(),
        }
        .encode_to_vec();
        let limit = episodes[1].encoded_len() - 1;
        // Within the request's total (3 × limit), but the middle episode alone is over the limit.
        assert!(bytes.len() <= 3 * limit && episodes[1].encoded_len() > limit);
        let got = decode(&header(&bytes, 3, 3), &bytes, limit).unwrap();
        assert_eq!(got[0], Ok(episodes[0].clone()));
        assert_eq!(got[2], Ok(episodes[2].clone()));
        let (sequence, error) = got[1].clone().unwrap_err();
        assert!(
            sequence == 4
                && error.starts_with("episode: ")
                && error.contains("--max-message-bytes"),
            "{error}"
        );
    }

    #[test]
    fn interleaving_serves_each_first_before_any_second() {
        let queued = vec![("a", 1), ("a", 2), ("a", 3), ("b", 1), ("c", 1), ("c", 2)];
        assert_eq!(
            interleaved(queued, |&(actor, _)| actor),
            vec![("a", 1), ("b", 1), ("c", 1), ("a", 2), ("c", 2), ("a", 3)]
        );
    }

    /// One request of three episodes, of which the rate limiter admits only the first: a
    /// stop while the second waits answers the second and the third given up, by their own
    /// sequences, and the first stored, through the report the listener wakes on.
    #[test]
    fn a_stop_gives_up_the_held_back_episodes_and_keeps_the_stored_one() {
        use crate::rate_limiter::{InsertPolicy, RateLimiterConfig};
        use crate::server::ReplayConfig;
        use rand::SeedableRng;
        use std::time::Duration;

        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .enable_all()
            .build()
            .unwrap();
        // Below min_size the first is admitted; then 10 × 50 owed to the learner is past
        // the tolerance of 100, so the second waits.
        let replay = Arc::new(
            Replay::new(ReplayConfig {
                rate_limit: RateLimiterConfig {
                    min_size: 10,
                    samples_per_insert: 10.0,
                    tolerance: 100.0,
                    insert_policy: InsertPolicy::Wait,
                },
                seed: Some(1),
                ..Default::default()
            })
            .unwrap(),
        );
        let push = crate::task::TaskTable::builtin()
            .find("FetchPush-v4")
            .unwrap();
        let mut rng = rand::rngs::SmallRng::seed_from_u64(1);
        let episodes = (1..=3)
            .map(|sequence| {
                Ok(pb::Episode {
                    sequence,
                    ..crate::synthetic::episode(push, 50, &mut rng)
                })
            })
            .collect();
        let (acks, reported) = std::sync::mpsc::channel();
        let report = Report {
            acks,
            wake: Arc::new(eventfd(0, EventfdFlags::NONBLOCK).unwrap()),
        };
        let shutdown = CancellationToken::new();
        let started = start_inserts(&replay, episodes, runtime.handle(), &shutdown, 7, &report);
        assert!(
            started.is_pending(),
            "the second episode waits for the learner"
        );
        assert!(reported.recv_timeout(Duration::from_millis(200)).is_err());

        shutdown.cancel();
        let (key, batch) = reported.recv_timeout(Duration::from_secs(10)).unwrap();
        assert_eq!(key, 7);
        let answers: Vec<_> = batch
            .acks
            .iter()
            .map(|a| (a.sequence, a.error_code))
            .collect();
        let given_up = GIVEN_UP as i32;
        assert_eq!(answers, [(1, 0), (2, given_up), (3, given_up)]);
        assert!(batch.acks[0].error.is_empty(), "{}", batch.acks[0].error);
        assert!(
            batch.acks[1..]
                .iter()
                .all(|a| a.error.contains("send it again"))
        );
    }

    #[test]
    fn refusals_answer_every_announced_episode() {
        let sequences = |h: &EpisodeHeader| {
            refusals(h, "x")
                .acks
                .iter()
                .map(|a| a.sequence)
                .collect::<Vec<_>>()
        };
        assert_eq!(sequences(&header(&[], 9, 3)), [9, 10, 11]);
        assert_eq!(sequences(&header(&[], 9, 0)), [9]);
        assert_eq!(
            sequences(&header(&[], 9, MAX_EPISODES_PER_REQUEST + 1)),
            [9]
        );
        assert!(
            refusals(&header(&[], 9, 2), "why")
                .acks
                .iter()
                .all(|a| a.error == "why" && a.error_code != 0)
        );
    }
}
