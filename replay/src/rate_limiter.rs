//! Holds the ratio of sampled to inserted transitions, like Reverb's MinSize +
//! SampleToInsertRatio limiters.
//!
//! Counts are real transitions inserted (`I`, copies not counted) and transitions sampled
//! (`S`, before GER). With target ratio r and tolerance τ (in sampled transitions):
//! - a sample may start when `I ≥ min_size` and `S − r·I < τ` (the learner is less than τ
//!   ahead);
//! - with [`InsertPolicy::Wait`], an insert may start when `I < min_size` or `r·I − S < τ`
//!   (the actors are less than τ ahead).
//!
//! Both are checked before the operation is counted, so when one side is blocked the other
//! is admitted: no state blocks both, whatever the batch and episode sizes.

use ker_proto::v1 as pb;
use std::sync::Mutex;

use tokio::sync::Notify;
use tokio::time::Instant;

/// What an actor that is ahead of the learner meets.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum InsertPolicy {
    /// Waits until the learner has caught up: holds the ratio (reproduces the paper's curves).
    Wait,
    /// Is stored at once: actors never block; only the learner is limited.
    Admit,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RateLimiterConfig {
    /// Real transitions inserted before the first sample.
    pub min_size: u64,
    /// Target sampled transitions per inserted real transition; 0 disables the ratio.
    pub samples_per_insert: f64,
    /// How far either side may run ahead, in sampled transitions.
    pub tolerance: f64,
    pub insert_policy: InsertPolicy,
}

impl RateLimiterConfig {
    /// No ratio, and sampling from the first real transition: nothing ever waits (for
    /// tests, benchmarks and load scripts that drive inserts and samples themselves).
    pub fn off() -> Self {
        Self {
            min_size: 1,
            samples_per_insert: 0.0,
            ..Self::default()
        }
    }
}

impl Default for RateLimiterConfig {
    /// The paper's ratio: 40 batches of 256 per 50-step episode (`docs/DESIGN.md` §5);
    /// a tolerance of 10 such episodes.
    fn default() -> Self {
        Self {
            min_size: 100,
            samples_per_insert: 204.8,
            tolerance: 102_400.0,
            insert_policy: InsertPolicy::Wait,
        }
    }
}

/// Counts and waiters, for Stats.
#[derive(Debug, Default, Clone, Copy, PartialEq)]
pub struct RateLimiterState {
    pub inserted: u64,
    pub sampled: u64,
    pub inserts_waiting: u32,
    pub samples_waiting: u32,
}

/// Whether an admission had to wait (what the wait-time metrics record).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Waited {
    No,
    Yes,
}

/// Why a wait ended without admission.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct Blocked(pub String);

#[derive(Debug)]
pub struct RateLimiter {
    config: RateLimiterConfig,
    state: Mutex<RateLimiterState>,
    /// Woken on every count change, so waiters re-check.
    changed: Notify,
}

#[derive(Clone, Copy)]
enum Side {
    Insert,
    Sample,
}

impl Side {
    fn waiters(self, s: &mut RateLimiterState) -> &mut u32 {
        match self {
            Side::Insert => &mut s.inserts_waiting,
            Side::Sample => &mut s.samples_waiting,
        }
    }
}

/// Counts a waiter for Stats while it waits, also when its future is dropped (a client
/// that went away).
struct Waiting<'a> {
    limiter: &'a RateLimiter,
    side: Side,
}

impl Drop for Waiting<'_> {
    fn drop(&mut self) {
        let mut s = self.limiter.lock();
        let w = self.side.waiters(&mut s);
        *w = w.saturating_sub(1);
    }
}

impl RateLimiter {
    pub fn new(config: RateLimiterConfig) -> Self {
        Self {
            config,
            state: Mutex::default(),
            changed: Notify::new(),
        }
    }

    pub fn config(&self) -> &RateLimiterConfig {
        &self.config
    }

    pub fn state(&self) -> RateLimiterState {
        *self.lock()
    }

    /// The counts, as the limiter's checkpoint record.
    pub fn checkpoint_record(&self) -> pb::RateLimiterCheckpoint {
        let s = self.state();
        pb::RateLimiterCheckpoint {
            inserted_transitions: s.inserted,
            sampled_transitions: s.sampled,
        }
    }

    /// Moves the counts on to those a log record held, where they are larger (records
    /// replayed out of order never move them back).
    pub fn advance_to(&self, inserted: u64, sampled: u64) {
        let s = self.state();
        self.restore(s.inserted.max(inserted), s.sampled.max(sampled));
    }

    /// Restores the counts of the limiter's checkpoint record.
    pub fn restore_record(&self, record: &pb::RateLimiterCheckpoint) {
        self.restore(record.inserted_transitions, record.sampled_transitions);
    }

    /// Sets the counts a checkpoint held, and wakes any waiter to re-check.
    pub fn restore(&self, inserted: u64, sampled: u64) {
        {
            let mut s = self.lock();
            s.inserted = inserted;
            s.sampled = sampled;
        }
        self.changed.notify_waiters();
    }

    /// Waits (without a deadline) until `transitions` real transitions may be inserted,
    /// and counts them.
    pub async fn insert(&self, transitions: u64) -> Waited {
        let admitted = self.acquire(Side::Insert, transitions, None).await;
        debug_assert!(admitted.is_ok(), "inserts have no deadline");
        admitted.unwrap_or(Waited::Yes)
    }

    /// Waits until a batch of `transitions` may be sampled, at most until `deadline`, and
    /// counts it.
    pub async fn sample(&self, transitions: u64, deadline: Instant) -> Result<Waited, Blocked> {
        self.acquire(Side::Sample, transitions, Some(deadline))
            .await
    }

    fn can_insert(&self, s: &RateLimiterState) -> bool {
        let c = &self.config;
        c.insert_policy == InsertPolicy::Admit
            || c.samples_per_insert <= 0.0
            || s.inserted < c.min_size
            || c.samples_per_insert * s.inserted as f64 - (s.sampled as f64) < c.tolerance
    }

    fn can_sample(&self, s: &RateLimiterState) -> Result<(), Blocked> {
        let c = &self.config;
        if s.inserted < c.min_size {
            return Err(Blocked(format!(
                "{} of the {} real transitions needed before sampling",
                s.inserted, c.min_size
            )));
        }
        if c.samples_per_insert > 0.0
            && s.sampled as f64 - c.samples_per_insert * s.inserted as f64 >= c.tolerance
        {
            return Err(Blocked(format!(
                "{} transitions sampled for {} inserted is {:.1} per insert, the limit is {} + {} ahead",
                s.sampled,
                s.inserted,
                s.sampled as f64 / s.inserted as f64,
                c.samples_per_insert,
                c.tolerance
            )));
        }
        Ok(())
    }

    async fn acquire(
        &self,
        side: Side,
        n: u64,
        deadline: Option<Instant>,
    ) -> Result<Waited, Blocked> {
        let mut waiting: Option<Waiting<'_>> = None;
        loop {
            let notified = self.changed.notified();
            tokio::pin!(notified);
            notified.as_mut().enable();
            let reason = {
                let mut s = self.lock();
                let verdict = match side {
                    Side::Insert if self.can_insert(&s) => Ok(()),
                    Side::Insert => Err(Blocked("the learner is behind".into())),
                    Side::Sample => self.can_sample(&s),
                };
                match verdict {
                    Ok(()) => {
                        match side {
                            Side::Insert => s.inserted += n,
                            Side::Sample => s.sampled += n,
                        }
                        drop(s);
                        self.changed.notify_waiters();
                        return Ok(if waiting.is_some() {
                            Waited::Yes
                        } else {
                            Waited::No
                        });
                    }
                    Err(reason) => {
                        if waiting.is_none() {
                            *side.waiters(&mut s) += 1;
                            waiting = Some(Waiting {
                                limiter: self,
                                side,
                            });
                        }
                        reason
                    }
                }
            };
            match deadline {
                None => notified.await,
                Some(d) => tokio::time::timeout_at(d, notified)
                    .await
                    .map_err(|_| reason)?,
            }
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, RateLimiterState> {
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }
}
