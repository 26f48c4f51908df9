//! The replay server's core, independent of the transport: one table per task, each with
//! its rate limiter and stats, and the insert, sample, stats and read operations that the
//! gRPC service (and any other transport) call.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, OnceLock, RwLock};
use std::time::{Duration, Instant};

use ker_proto::v1 as pb;
use rand::SeedableRng;
use rand::rngs::SmallRng;
use tonic::Code;

use crate::episode::{EpisodeData, ValidEpisode, validate};
use crate::error::{EpisodeError, RequestError};
use crate::kaleidoscope::{KerConfig, augment};
use crate::metrics::{self, TableMetrics};
use crate::rate_limiter::{RateLimiter, RateLimiterConfig, Waited};
use crate::reflection::{Isometry, Transform};
use crate::sampler::{SamplerConfig, build_batch};
use crate::stats::{ShmCounters, TableStats};
use crate::table::{Dims, EpisodeIds, Table};
use crate::task::{Task, TaskTable};
use crate::wal::{SyncPolicy, Wal};

/// Everything the server is configured with; the binary's flags map onto it one to one.
#[derive(Debug, Clone, PartialEq)]
pub struct ReplayConfig {
    /// Transitions each table holds, KER copies included (DDPG+HER: 1e6).
    pub capacity: u64,
    /// Longest episode accepted.
    pub max_episode_steps: usize,
    /// Largest batch (before GER) a client may ask for.
    pub max_batch_size: u32,
    pub ker: KerConfig,
    pub sampler: SamplerConfig,
    pub rate_limit: RateLimiterConfig,
    /// How long a sample waits for the rate limiter when the request does not say.
    pub sample_timeout: Duration,
    /// Seeds augmentation and unseeded sampling, for reproducible runs; None: from entropy.
    pub seed: Option<u64>,
    /// The tasks episodes may be of (`--tasks FILE`; the built-in Fetch-v4 table).
    pub tasks: &'static TaskTable,
}

impl Default for ReplayConfig {
    fn default() -> Self {
        Self {
            capacity: 1_000_000,
            max_episode_steps: 1000,
            max_batch_size: 65_536,
            ker: KerConfig::default(),
            sampler: SamplerConfig::default(),
            rate_limit: RateLimiterConfig::default(),
            sample_timeout: Duration::from_secs(30),
            seed: None,
            tasks: TaskTable::builtin(),
        }
    }
}

/// Why a configuration cannot work.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ConfigError {
    #[error(
        "--capacity {capacity} cannot hold one real episode of {steps} steps with its {trajectories} KER trajectories; raise it to at least {needed}"
    )]
    CapacityTooSmall {
        capacity: u64,
        steps: usize,
        trajectories: usize,
        needed: u64,
    },
    #[error("--min-size must be at least 1 (sampling needs something stored)")]
    MinSizeZero,
    #[error("--her-future-p {0} must be within [0, 1]")]
    FutureP(f64),
    #[error("--ger-radius {0} must be finite and non-negative")]
    GerRadius(f64),
    #[error("--spi-tolerance {0} must be positive when --samples-per-insert is set")]
    Tolerance(f64),
    #[error("--samples-per-insert {0} must be finite and not negative (0: no ratio)")]
    SamplesPerInsert(f64),
    #[error("--max-episode-steps must be at least 1 (0 refuses every episode)")]
    MaxEpisodeStepsZero,
    #[error("--max-batch-size must be at least 1")]
    MaxBatchSizeZero,
    #[error("--ger-copies {0} is more than {MAX_GER_COPIES} (the paper's is 4)")]
    GerCopies(usize),
    #[error("--sample-timeout-ms {0} is more than ten years")]
    SampleTimeout(u128),
    #[error(
        "--capacity {capacity} needs {needed_gib:.1} GiB per table for {env_id}'s transitions, more than this machine's {memory_gib:.1} GiB of memory and swap; lower it"
    )]
    CapacityTooLarge {
        capacity: u64,
        env_id: String,
        needed_gib: f64,
        memory_gib: f64,
    },
}

/// A sample request's batch (before GER) when it does not say.
pub const DEFAULT_BATCH: u32 = 256;

/// The most GER goals per sampled transition a server takes: far above any setting that
/// helps, and far below one whose batches would overflow their row counts.
pub const MAX_GER_COPIES: usize = 1024;

/// Bytes of memory and swap the kernel reports (Linux's /proc/meminfo), None elsewhere or
/// when it cannot be read: a table's ring is reserved whole, and a reservation past them
/// fails and ends the process.
fn memory_and_swap_bytes() -> Option<u64> {
    let info = std::fs::read_to_string("/proc/meminfo").ok()?;
    let kib = |key: &str| {
        info.lines()
            .find_map(|l| l.strip_prefix(key))
            .and_then(|rest| {
                rest.trim()
                    .trim_end_matches("kB")
                    .trim()
                    .parse::<u64>()
                    .ok()
            })
    };
    Some((kib("MemTotal:")? + kib("SwapTotal:").unwrap_or(0)) * 1024)
}

impl ReplayConfig {
    pub fn check(&self) -> Result<(), ConfigError> {
        if self.max_episode_steps == 0 {
            return Err(ConfigError::MaxEpisodeStepsZero);
        }
        let trajectories = self.ker.trajectories();
        let needed = (trajectories as u64).saturating_mul(self.max_episode_steps as u64);
        if self.capacity < needed {
            return Err(ConfigError::CapacityTooSmall {
                capacity: self.capacity,
                steps: self.max_episode_steps,
                trajectories,
                needed,
            });
        }
        if let Some(memory) = memory_and_swap_bytes() {
            for task in self.tasks.iter() {
                // A ring row: its floats and its success flag.
                let row = 4 * Dims::of(task).width() as u64 + 1;
                let bytes = self.capacity.saturating_mul(row);
                if bytes > memory {
                    let gib = |b: u64| b as f64 / f64::from(1u32 << 30);
                    return Err(ConfigError::CapacityTooLarge {
                        capacity: self.capacity,
                        env_id: task.env_id.clone(),
                        needed_gib: gib(bytes),
                        memory_gib: gib(memory),
                    });
                }
            }
        }
        if self.max_batch_size == 0 {
            return Err(ConfigError::MaxBatchSizeZero);
        }
        if self.sampler.ger_copies > MAX_GER_COPIES {
            return Err(ConfigError::GerCopies(self.sampler.ger_copies));
        }
        if self.sample_timeout.as_secs_f64() > ker_runtime::process::MAX_INTERVAL_S {
            return Err(ConfigError::SampleTimeout(self.sample_timeout.as_millis()));
        }
        if self.rate_limit.min_size == 0 {
            return Err(ConfigError::MinSizeZero);
        }
        if !(0.0..=1.0).contains(&self.sampler.future_p) {
            return Err(ConfigError::FutureP(self.sampler.future_p));
        }
        if let Some(r) = self.sampler.ger_radius
            && !(r.is_finite() && r >= 0.0)
        {
            return Err(ConfigError::GerRadius(r));
        }
        let spi = self.rate_limit.samples_per_insert;
        if !(spi.is_finite() && spi >= 0.0) {
            return Err(ConfigError::SamplesPerInsert(spi));
        }
        if self.rate_limit.samples_per_insert > 0.0
            && self.rate_limit.tolerance.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater)
        {
            return Err(ConfigError::Tolerance(self.rate_limit.tolerance));
        }
        Ok(())
    }
}

/// One task's store with its rate limiter and stats.
#[derive(Debug)]
pub struct EnvTable {
    pub task: &'static Task,
    /// The task's [`crate::task::Symmetry::rebuild_digest`], written beside its copies and
    /// checked when they are rebuilt; None without a symmetry.
    pub ker_digest: Option<u32>,
    pub table: Table,
    pub limiter: RateLimiter,
    pub stats: TableStats,
    pub metrics: TableMetrics,
}

/// Why a checkpoint's or the log's episode cannot be put back; each names the episode.
#[derive(Debug, thiserror::Error)]
pub enum RestoreError {
    #[error("episode {id}: unknown transform")]
    UnknownTransform { id: u64 },
    #[error("episode {id}: {source}")]
    Invalid { id: u64, source: EpisodeError },
    #[error("episode {id}: no data, and its source {source_id} is not the real episode before it")]
    NoSource { id: u64, source_id: u64 },
    #[error("episode {id}: a KER copy, but {env_id} has no symmetry in this server's task table")]
    NoSymmetry { id: u64, env_id: String },
    #[error(
        "episode {id}: a KER copy made with another symmetry of {env_id} (its layout, action \
         vectors or pivot differ in this server's task table), which would rebuild it wrong"
    )]
    SymmetryChanged { id: u64, env_id: String },
}

impl RestoreError {
    /// Whether the record is whole but this server's settings (its task table, its
    /// `--max-episode-steps`) refuse what the server that wrote it accepted.
    pub fn is_settings(&self) -> bool {
        matches!(
            self,
            Self::Invalid { .. } | Self::NoSymmetry { .. } | Self::SymmetryChanged { .. }
        )
    }
}

impl EnvTable {
    /// Puts back one trajectory of a checkpoint. A KER copy stored without its data is
    /// rebuilt from `last_real`, the real episode restored just before it, which this
    /// updates when `stored` is real, with the symmetry `ker_digest` its table's record
    /// gives. The error names the episode and what is wrong.
    pub fn restore_record(
        &self,
        stored: pb::StoredEpisode,
        tasks: &'static TaskTable,
        max_steps: usize,
        last_real: &mut Option<(u64, EpisodeData)>,
        ker_digest: Option<u32>,
    ) -> Result<(), RestoreError> {
        let id = stored.id;
        let transform = Transform::from_proto(stored.transform, stored.angle)
            .ok_or(RestoreError::UnknownTransform { id })?;
        let data = match stored.episode {
            Some(episode) => {
                let valid = validate(episode, tasks, max_steps)
                    .map_err(|source| RestoreError::Invalid { id, source })?;
                if stored.source_id == id {
                    *last_real = Some((id, valid.data.clone()));
                }
                valid.data
            }
            None => match last_real {
                Some((real_id, real))
                    if *real_id == stored.source_id && transform != Transform::Identity =>
                {
                    self.rebuild(id, transform, real, ker_digest)?
                }
                _ => {
                    return Err(RestoreError::NoSource {
                        id,
                        source_id: stored.source_id,
                    });
                }
            },
        };
        // Evictions while restoring were counted when they first happened.
        self.table.restore(id, stored.source_id, transform, data);
        Ok(())
    }

    /// Puts back a logged real episode under `id` and its KER copies after it, rebuilt from
    /// their logged transforms by the maths that made them (with the symmetry `ker_digest`
    /// the record gives), and counts it as inserted.
    pub fn restore_logged(
        &self,
        id: u64,
        real: EpisodeData,
        copies: &[pb::WalCopy],
        ker_digest: Option<u32>,
    ) -> Result<(), RestoreError> {
        let copies = copies
            .iter()
            .map(|c| {
                let transform = Transform::from_proto(c.transform, c.angle)
                    .ok_or(RestoreError::UnknownTransform { id })?;
                Ok((transform, self.rebuild(id, transform, &real, ker_digest)?))
            })
            .collect::<Result<Vec<_>, RestoreError>>()?;
        let mut evicted = self.table.restore(id, id, Transform::Identity, real);
        for (i, (transform, data)) in copies.into_iter().enumerate() {
            evicted += self.table.restore(id + 1 + i as u64, id, transform, data);
        }
        let c = &self.stats.counters;
        c.inserted_episodes.fetch_add(1, Ordering::Relaxed);
        c.evicted_episodes.fetch_add(evicted, Ordering::Relaxed);
        Ok(())
    }

    /// A KER copy made again from its real episode by the transform that made it, under
    /// the symmetry whose [`crate::task::Symmetry::rebuild_digest`] is `made_with` (None:
    /// the record does not say).
    fn rebuild(
        &self,
        id: u64,
        transform: Transform,
        real: &EpisodeData,
        made_with: Option<u32>,
    ) -> Result<EpisodeData, RestoreError> {
        let env_id = || self.task.env_id.clone();
        let symmetry = self
            .task
            .ker
            .as_ref()
            .ok_or_else(|| RestoreError::NoSymmetry {
                id,
                env_id: env_id(),
            })?;
        if made_with.is_some_and(|d| Some(d) != self.ker_digest) {
            return Err(RestoreError::SymmetryChanged {
                id,
                env_id: env_id(),
            });
        }
        Ok(Isometry::new(transform, symmetry).episode(symmetry, real))
    }

    fn stats_message(&self) -> pb::TableStats {
        let occ = self.table.occupancy();
        let lim = self.limiter.state();
        let cfg = self.limiter.config();
        let mut out = pb::TableStats {
            env_id: self.task.env_id.clone(),
            capacity_transitions: self.table.capacity(),
            real_episodes: occ.real_episodes,
            real_transitions: occ.real_transitions,
            augmented_episodes: occ.augmented_episodes,
            augmented_transitions: occ.augmented_transitions,
            target_samples_per_insert: cfg.samples_per_insert,
            tolerance: cfg.tolerance,
            inserts_waiting: lim.inserts_waiting,
            samples_waiting: lim.samples_waiting,
            memory_bytes: occ.bytes,
            ..Default::default()
        };
        self.stats.fill(lim.inserted, lim.sampled, &mut out);
        out
    }
}

/// The server's state, shared by every connection.
#[derive(Debug)]
pub struct Replay {
    config: ReplayConfig,
    tables: RwLock<BTreeMap<&'static str, Arc<EnvTable>>>,
    /// Episode ids, unique across tables.
    ids: Arc<EpisodeIds>,
    /// Each augmentation and unseeded sample takes the next stream of the seeded generator.
    rng_streams: AtomicU64,
    invalid_episodes: AtomicU64,
    /// Counted by the shared-memory transport, reported with the rest.
    pub shm: ShmCounters,
    /// With `--data-dir`: every stored real episode is logged here before its ack. Set once,
    /// after the restore, so that restoring does not log again.
    wal: OnceLock<Arc<Wal>>,
    /// Held while a checkpoint is written, so that two (the interval's and shutdown's) never
    /// interleave their log rotations and files.
    checkpointing: std::sync::Mutex<()>,
    started: Instant,
}

impl Replay {
    pub fn new(config: ReplayConfig) -> Result<Self, ConfigError> {
        config.check()?;
        Ok(Self {
            config,
            tables: RwLock::default(),
            ids: Arc::default(),
            rng_streams: AtomicU64::new(0),
            invalid_episodes: AtomicU64::new(0),
            shm: ShmCounters::default(),
            wal: OnceLock::new(),
            checkpointing: std::sync::Mutex::new(()),
            started: Instant::now(),
        })
    }

    pub fn config(&self) -> &ReplayConfig {
        &self.config
    }

    /// Logs every insert from now on to `wal` (once; a second log is ignored).
    pub fn log_to(&self, wal: Arc<Wal>) {
        let _ = self.wal.set(wal);
    }

    pub(crate) fn wal(&self) -> Option<&Arc<Wal>> {
        self.wal.get()
    }

    pub(crate) fn checkpointing(&self) -> std::sync::MutexGuard<'_, ()> {
        self.checkpointing.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Refuses and counts an episode found bad before [`Replay::insert`] could look at it
    /// (over shared memory: one larger than the limit, in a request with good ones).
    pub(crate) fn refuse(&self, sequence: u64, error: String) -> pb::InsertAck {
        self.refuse_counted(metrics::UNKNOWN_TABLE, 0, sequence, error)
    }

    /// Refuses an episode that claimed `env_id` and `transitions` steps, counted under
    /// that table when it is one of the server's tasks.
    fn refuse_counted(
        &self,
        env_id: &str,
        transitions: u64,
        sequence: u64,
        error: String,
    ) -> pb::InsertAck {
        self.invalid_episodes.fetch_add(1, Ordering::Relaxed);
        let table = match self.config.tasks.find(env_id) {
            Some(t) => t.env_id.as_str(),
            None => metrics::UNKNOWN_TABLE,
        };
        metrics::refused(table, transitions);
        tracing::debug!(%error, sequence, "episode refused");
        refusal(sequence, error)
    }

    /// Validates, rate-limits, augments and stores one episode; never fails as a call: a
    /// bad episode is answered by an ack that carries the error.
    pub async fn insert(&self, episode: pb::Episode) -> pb::InsertAck {
        match self.insert_unless(episode, std::future::pending()).await {
            Some(ack) => ack,
            None => unreachable!("a pending future never stops the insert"),
        }
    }

    /// [`Replay::insert`], given up (None, nothing stored) if `stop` resolves while the
    /// rate limiter holds the episode back. Once the limiter lets it in, it is stored,
    /// logged and answered whatever `stop` does: an insert dropped between its store and
    /// its ack would be stored, unacknowledged, and stored again when the actor resends it.
    pub async fn insert_unless(
        &self,
        episode: pb::Episode,
        stop: impl Future<Output = ()>,
    ) -> Option<pb::InsertAck> {
        let sequence = episode.sequence;
        let (env, valid) = match self.admit(episode) {
            Ok(admitted) => admitted,
            Err(answered) => return Some(answered),
        };
        let asked = Instant::now();
        let waited = tokio::select! {
            biased;
            waited = env.limiter.insert(valid.data.steps() as u64) => waited,
            () = stop => return None,
        };
        if waited == Waited::Yes {
            env.metrics.insert_wait.record(asked.elapsed());
        }
        let (mut ack, unlogged) = self.store(&env, valid, sequence);
        if let Some((wal, record)) = unlogged
            && let Err(e) = log(wal, record).await
        {
            tracing::error!(error = %e, episode_id = ack.episode_id, "episode stored but not logged; a crash would lose it");
            ack.error_code = Code::Unavailable as i32;
            ack.error = format!(
                "stored as episode {} but not made durable: {e}",
                ack.episode_id
            );
        }
        Some(ack)
    }

    /// Validates an episode and counts it in its table's stats. A training episode goes on
    /// to be stored; a bad one, or an eval episode (counted, never stored), is answered here.
    fn admit(&self, episode: pb::Episode) -> Result<(Arc<EnvTable>, ValidEpisode), pb::InsertAck> {
        let sequence = episode.sequence;
        let claimed = (episode.env_id.clone(), episode.successes.len() as u64);
        let valid = validate(episode, self.config.tasks, self.config.max_episode_steps)
            .map_err(|e| self.refuse_counted(&claimed.0, claimed.1, sequence, e.to_string()))?;
        let env = self.table(valid.task);
        let steps = valid.data.steps();
        let success = valid.data.successes[steps - 1];
        env.stats.record_episode(
            &valid.actor_id,
            steps,
            success,
            valid.eval,
            valid.policy_version,
        );
        if !valid.eval {
            return Ok((env, valid));
        }
        let c = &env.stats.counters;
        c.eval_episodes.fetch_add(1, Ordering::Relaxed);
        c.eval_successes
            .fetch_add(success as u64, Ordering::Relaxed);
        Err(pb::InsertAck {
            sequence,
            ..Default::default()
        })
    }

    /// Makes the KER copies and stores the episode with them (the rate limiter has let it
    /// in); its ack, and with a log the record still to be written to it.
    fn store(
        &self,
        env: &EnvTable,
        valid: ValidEpisode,
        sequence: u64,
    ) -> (pb::InsertAck, Option<(Arc<Wal>, pb::WalRecord)>) {
        let augmented = augment(
            valid.task.ker.as_ref(),
            &self.config.ker,
            &valid.data,
            &mut self.rng(None),
        );
        let stored = 1 + augmented.copies.len();
        let logged = self.wal.get().map(|wal| {
            let copies = augmented.copies.iter().map(|c| {
                let (transform, angle) = c.transform.to_proto();
                pb::WalCopy {
                    transform: transform as i32,
                    angle,
                }
            });
            (
                Arc::clone(wal),
                valid.data.clone(),
                copies.collect::<Vec<_>>(),
            )
        });
        let inserted = env.table.insert(valid.data, augmented.copies);
        env.metrics.copies_stored.increment(stored as u64 - 1);
        let c = &env.stats.counters;
        c.inserted_episodes.fetch_add(1, Ordering::Relaxed);
        c.copies_rejected
            .fetch_add(augmented.rejected as u64, Ordering::Relaxed);
        c.evicted_episodes
            .fetch_add(inserted.evicted, Ordering::Relaxed);
        let ack = pb::InsertAck {
            sequence,
            episode_id: inserted.id,
            copies_stored: stored as u32,
            copies_rejected: augmented.rejected as u32,
            ..Default::default()
        };
        let unlogged = logged.map(|(wal, data, copies)| {
            let counts = env.limiter.state();
            let record = pb::WalRecord {
                episode_id: inserted.id,
                episode: Some(data.into_proto(&env.task.env_id)),
                copies,
                sampled_transitions: counts.sampled,
                inserted_transitions: counts.inserted,
                ker_digest: env.ker_digest,
            };
            (wal, record)
        });
        (ack, unlogged)
    }

    /// Checks a sample request without waiting: the table it names and its batch size.
    pub fn check_sample(&self, request: &pb::SampleRequest) -> Result<(), RequestError> {
        self.plan(request).map(drop)
    }

    fn plan(
        &self,
        request: &pb::SampleRequest,
    ) -> Result<(Arc<EnvTable>, u32, Duration), RequestError> {
        let env = self.resolve(&request.env_id)?;
        // The default is held to the limit too: a server may be set below it.
        let batch = match request.batch_size {
            0 => DEFAULT_BATCH,
            b => b,
        };
        if batch > self.config.max_batch_size {
            return Err(RequestError::BatchTooLarge {
                requested: batch,
                max: self.config.max_batch_size,
            });
        }
        let timeout = match request.timeout_ms {
            0 => self.config.sample_timeout,
            ms => Duration::from_millis(ms as u64),
        };
        Ok((env, batch, timeout))
    }

    /// One HER + GER batch, after the rate limiter admits it.
    pub async fn sample(&self, request: &pb::SampleRequest) -> Result<pb::Batch, RequestError> {
        let (env, batch, timeout) = self.plan(request)?;
        let asked = tokio::time::Instant::now();
        let admitted = env.limiter.sample(batch as u64, asked + timeout).await;
        if !matches!(admitted, Ok(Waited::No)) {
            env.metrics.sample_wait.record(asked.elapsed());
        }
        admitted.map_err(|b| RequestError::Timeout {
            batch: batch as u64,
            waited_ms: timeout.as_millis() as u64,
            reason: b.0,
        })?;
        let mut rng = self.rng(Some(request.seed).filter(|&s| s != 0));
        let out = build_batch(
            env.task,
            &self.config.sampler,
            &env.table,
            batch as usize,
            &mut rng,
        )
        .ok_or(RequestError::NoTable)?;
        env.stats
            .counters
            .sampled_batches
            .fetch_add(1, Ordering::Relaxed);
        Ok(out)
    }

    pub fn stats(&self) -> pb::StatsResponse {
        let tables: Vec<pb::TableStats> = self
            .tables_now()
            .iter()
            .map(|t| t.stats_message())
            .collect();
        pb::StatsResponse {
            uptime_s: self.started.elapsed().as_secs_f64(),
            invalid_episodes: self.invalid_episodes.load(Ordering::Relaxed),
            memory_bytes: tables.iter().map(|t| t.memory_bytes).sum(),
            shm: Some(self.shm.message()),
            tables,
        }
    }

    /// Stored episodes with their origin, oldest first.
    pub fn read(
        &self,
        request: &pb::ReadEpisodesRequest,
    ) -> Result<Vec<pb::StoredEpisode>, RequestError> {
        let env = self.resolve(&request.env_id)?;
        let limit = if request.limit == 0 {
            usize::MAX
        } else {
            request.limit as usize
        };
        Ok(env
            .table
            .read(request.after_id, limit, request.real_only)
            .into_iter()
            .map(|(meta, data)| meta.to_stored(data, &env.task.env_id))
            .collect())
    }

    /// The table a request names: an empty name is fine when there is exactly one; a known
    /// task without a table gets an empty one (a learner may start before the actors).
    pub(crate) fn resolve(&self, env_id: &str) -> Result<Arc<EnvTable>, RequestError> {
        if env_id.is_empty() {
            let tables = self.tables_now();
            return match tables.len() {
                0 => Err(RequestError::NoTable),
                1 => Ok(Arc::clone(&tables[0])),
                n => Err(RequestError::AmbiguousEnv {
                    tables: n,
                    ids: tables
                        .iter()
                        .map(|t| t.task.env_id.as_str())
                        .collect::<Vec<_>>()
                        .join(", "),
                }),
            };
        }
        let tasks = self.config.tasks;
        let task = tasks.find(env_id).ok_or_else(|| RequestError::UnknownEnv {
            env_id: env_id.to_owned(),
            known: tasks.known_ids(),
        })?;
        Ok(self.table(task))
    }

    fn table(&self, task: &'static Task) -> Arc<EnvTable> {
        if let Some(t) = self
            .tables
            .read()
            .unwrap_or_else(|e| e.into_inner())
            .get(task.env_id.as_str())
        {
            return Arc::clone(t);
        }
        let mut tables = self.tables.write().unwrap_or_else(|e| e.into_inner());
        let entry = tables.entry(&task.env_id).or_insert_with(|| {
            tracing::info!(env_id = task.env_id, "new table");
            Arc::new(EnvTable {
                task,
                ker_digest: task.ker.as_ref().map(|s| s.rebuild_digest()),
                table: Table::new(
                    self.config.capacity,
                    task,
                    self.config.max_episode_steps,
                    Arc::clone(&self.ids),
                ),
                limiter: RateLimiter::new(self.config.rate_limit),
                stats: TableStats::new(),
                metrics: TableMetrics::new(&task.env_id),
            })
        });
        Arc::clone(entry)
    }

    pub(crate) fn episode_ids(&self) -> &EpisodeIds {
        &self.ids
    }

    pub(crate) fn tables_now(&self) -> Vec<Arc<EnvTable>> {
        self.tables
            .read()
            .unwrap_or_else(|e| e.into_inner())
            .values()
            .cloned()
            .collect()
    }

    /// A generator for one operation: from `seed` when given, else the next stream of the
    /// server's seed (or entropy).
    fn rng(&self, seed: Option<u64>) -> SmallRng {
        match (seed, self.config.seed) {
            (Some(s), _) => SmallRng::seed_from_u64(s),
            (None, Some(base)) => {
                let stream = self.rng_streams.fetch_add(1, Ordering::Relaxed);
                SmallRng::seed_from_u64(base ^ stream.wrapping_mul(0x9E37_79B9_7F4A_7C15))
            }
            // Seeded from the thread-local generator: no system call on the hot path.
            (None, None) => SmallRng::from_rng(&mut rand::rng()),
        }
    }
}

/// Appends `record` to the log and, under the `always` policy, waits until it is on disk.
async fn log(wal: Arc<Wal>, record: pb::WalRecord) -> Result<(), crate::error::PersistError> {
    let ticket = wal.append(&record)?;
    if wal.policy() != SyncPolicy::Always {
        return Ok(());
    }
    match tokio::task::spawn_blocking(move || wal.sync(ticket)).await {
        Ok(synced) => synced,
        Err(e) => Err(crate::error::PersistError::io(
            "fsync",
            std::path::Path::new("the write-ahead log"),
            std::io::Error::other(e),
        )),
    }
}

/// The ack of an episode refused as bad input (INVALID_ARGUMENT), `error` naming the field;
/// the same whichever transport brought it.
pub(crate) fn refusal(sequence: u64, error: String) -> pb::InsertAck {
    pb::InsertAck {
        sequence,
        error_code: Code::InvalidArgument as i32,
        error,
        ..Default::default()
    }
}
