//! The replay server's Prometheus metrics (`replay serve --metrics-listen ADDR`; the endpoint
//! is `ker_runtime::metrics`).
//!
//! Two kinds, so that no count is kept twice:
//! - what the Stats RPC reports (inserts, copies rejected, samples, table sizes, waiters,
//!   per-actor counts, shared memory) is copied from the server's Stats response into the
//!   recorder every [`REFRESH`] by [`spawn_refresh`]: a scrape sees what `replay stats`
//!   printed at most that long ago;
//! - what only this module measures is recorded where it happens: refusals
//!   ([`refused`]), KER copies stored and rate-limiter waits ([`TableMetrics`]), the
//!   write-ahead log's bytes and fsync latency ([`wal_appended`], [`wal_synced`]).
//!
//! Every per-table metric carries `table="<env id>"`. `docs/operations.md`, "Prometheus metrics",
//! lists the names.

use std::time::Duration;

use ker_proto::v1 as pb;
use metrics::{Counter, Histogram, counter, gauge, histogram};
use tokio_util::sync::CancellationToken;

/// How often the Stats-derived metrics are copied into the recorder.
pub const REFRESH: Duration = Duration::from_secs(1);

/// The label of a refusal whose env id is not one of the server's tasks (kept out of the
/// label values, which would otherwise grow with every bad request).
pub const UNKNOWN_TABLE: &str = "unknown";

/// One table's handles to the metrics recorded on its hot paths.
#[derive(Debug)]
pub struct TableMetrics {
    /// KER copies stored beside real episodes (the real one not counted).
    pub copies_stored: Counter,
    /// How long an insert waited for the learner, recorded only when it waited.
    pub insert_wait: Histogram,
    /// How long a sample waited for the actors (or timed out), only when it waited.
    pub sample_wait: Histogram,
}

impl TableMetrics {
    pub fn new(env_id: &str) -> Self {
        let table = env_id.to_owned();
        Self {
            copies_stored: counter!("ker_replay_ker_copies_stored_total", "table" => table.clone()),
            insert_wait: histogram!("ker_replay_rate_limiter_wait_seconds", "table" => table.clone(), "side" => "insert"),
            sample_wait: histogram!("ker_replay_rate_limiter_wait_seconds", "table" => table, "side" => "sample"),
        }
    }
}

/// Counts one refused episode of `transitions` steps; `table` is [`UNKNOWN_TABLE`] when
/// the episode named no task of this server.
pub fn refused(table: &str, transitions: u64) {
    counter!("ker_replay_episodes_refused_total", "table" => table.to_owned()).increment(1);
    counter!("ker_replay_transitions_refused_total", "table" => table.to_owned())
        .increment(transitions);
}

/// Counts bytes handed to the write-ahead log.
pub fn wal_appended(bytes: u64) {
    counter!("ker_replay_wal_bytes_total").increment(bytes);
}

/// Records one fsync of the write-ahead log.
pub fn wal_synced(took: Duration) {
    histogram!("ker_replay_wal_fsync_seconds").record(took.as_secs_f64());
}

/// Copies the Stats RPC's figures, as `stats` reads them, into the recorder every
/// [`REFRESH`] until `stop`. It takes the reading, not the server, so that this module
/// depends on nothing the server holds.
pub fn spawn_refresh(
    stats: impl Fn() -> pb::StatsResponse + Send + 'static,
    stop: CancellationToken,
) {
    tokio::spawn(async move {
        let mut ticks = tokio::time::interval(REFRESH);
        loop {
            tokio::select! {
                _ = ticks.tick() => publish(&stats()),
                _ = stop.cancelled() => return,
            }
        }
    });
}

/// Sets every Stats-derived metric from one Stats response.
pub fn publish(stats: &pb::StatsResponse) {
    gauge!("ker_replay_uptime_seconds").set(stats.uptime_s);
    counter!("ker_replay_invalid_episodes_total").absolute(stats.invalid_episodes);
    for t in &stats.tables {
        publish_table(t);
    }
    if let Some(shm) = &stats.shm {
        counter!("ker_replay_shm_requests_total").absolute(shm.requests);
        counter!("ker_replay_shm_episodes_total").absolute(shm.episodes);
        counter!("ker_replay_shm_malformed_total").absolute(shm.malformed);
        counter!("ker_replay_shm_undelivered_acks_total").absolute(shm.undelivered_acks);
        counter!("ker_replay_shm_dead_actors_total").absolute(shm.dead_actors);
    }
}

fn publish_table(t: &pb::TableStats) {
    let table = || ("table", t.env_id.clone());
    let totals = [
        (
            "ker_replay_episodes_inserted_total",
            t.inserted_real_episodes,
        ),
        (
            "ker_replay_transitions_inserted_total",
            t.inserted_real_transitions,
        ),
        ("ker_replay_ker_copies_rejected_total", t.copies_rejected),
        ("ker_replay_episodes_evicted_total", t.evicted_episodes),
        ("ker_replay_eval_episodes_total", t.eval_episodes),
        ("ker_replay_eval_successes_total", t.eval_successes),
        ("ker_replay_sampled_batches_total", t.sampled_batches),
        (
            "ker_replay_sampled_transitions_total",
            t.sampled_transitions,
        ),
    ];
    for (name, value) in totals {
        counter!(name, &[table()]).absolute(value);
    }
    for (kind, episodes, transitions) in [
        ("real", t.real_episodes, t.real_transitions),
        ("augmented", t.augmented_episodes, t.augmented_transitions),
    ] {
        let labels = [table(), ("kind", kind.to_owned())];
        gauge!("ker_replay_table_episodes", &labels).set(episodes as f64);
        gauge!("ker_replay_table_transitions", &labels).set(transitions as f64);
    }
    let gauges = [
        (
            "ker_replay_table_capacity_transitions",
            t.capacity_transitions as f64,
        ),
        ("ker_replay_table_memory_bytes", t.memory_bytes as f64),
        ("ker_replay_samples_per_insert", t.samples_per_insert),
        (
            "ker_replay_target_samples_per_insert",
            t.target_samples_per_insert,
        ),
        ("ker_replay_inserts_per_second", t.inserts_per_s),
        ("ker_replay_samples_per_second", t.samples_per_s),
        // NaN until an episode of that kind came.
        ("ker_replay_train_success_rate", t.train_success_rate),
        ("ker_replay_eval_success_rate", t.eval_success_rate),
    ];
    for (name, value) in gauges {
        gauge!(name, &[table()]).set(value);
    }
    for (side, waiting) in [("insert", t.inserts_waiting), ("sample", t.samples_waiting)] {
        gauge!(
            "ker_replay_rate_limiter_waiting",
            &[table(), ("side", side.to_owned())]
        )
        .set(waiting as f64);
    }
    for a in &t.actors {
        let labels = [table(), ("actor", a.actor_id.clone())];
        counter!("ker_replay_actor_episodes_total", &labels).absolute(a.episodes);
        counter!("ker_replay_actor_transitions_total", &labels).absolute(a.transitions);
        counter!("ker_replay_actor_eval_episodes_total", &labels).absolute(a.eval_episodes);
    }
}
