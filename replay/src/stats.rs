//! Counters of one table, recent success rates, per-actor counts and throughput rates.

use std::collections::{BTreeMap, VecDeque};
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use ker_proto::v1 as pb;

/// Episodes over which the recent success rates are taken.
const RECENT: usize = 100;

/// Actors a table keeps counts for by id; episodes of any more are counted together under
/// [`OTHER_ACTORS`], so that clients inventing ids cannot grow the stats (and the
/// Prometheus labels made from them) without bound.
pub const MAX_ACTORS: usize = 4096;
pub const OTHER_ACTORS: &str = "(other actors)";
/// Rates are measured over about this window.
const RATE_WINDOW: Duration = Duration::from_secs(10);

/// Lock-free totals, bumped on the hot paths.
#[derive(Debug, Default)]
pub struct Counters {
    pub inserted_episodes: AtomicU64,
    pub copies_rejected: AtomicU64,
    pub evicted_episodes: AtomicU64,
    pub eval_episodes: AtomicU64,
    pub eval_successes: AtomicU64,
    pub sampled_batches: AtomicU64,
}

/// The shared-memory transport's counters (see [`crate::shm`]).
#[derive(Debug, Default)]
pub struct ShmCounters {
    service: std::sync::OnceLock<String>,
    pub requests: AtomicU64,
    pub episodes: AtomicU64,
    pub malformed: AtomicU64,
    pub undelivered_acks: AtomicU64,
    pub dead_actors: AtomicU64,
}

impl ShmCounters {
    /// Marks the transport as on, under this service name.
    pub fn set_service(&self, name: &str) {
        let _ = self.service.set(name.to_owned());
    }

    pub fn message(&self) -> pb::ShmStats {
        pb::ShmStats {
            service: self.service.get().cloned().unwrap_or_default(),
            requests: self.requests.load(Ordering::Relaxed),
            episodes: self.episodes.load(Ordering::Relaxed),
            malformed: self.malformed.load(Ordering::Relaxed),
            undelivered_acks: self.undelivered_acks.load(Ordering::Relaxed),
            dead_actors: self.dead_actors.load(Ordering::Relaxed),
        }
    }
}

#[derive(Debug, Default)]
struct Recent {
    train: VecDeque<bool>,
    eval: VecDeque<bool>,
    actors: BTreeMap<String, pb::ActorStats>,
    /// (when, inserted transitions, sampled transitions), oldest first.
    history: VecDeque<(Instant, u64, u64)>,
}

#[derive(Debug)]
pub struct TableStats {
    pub counters: Counters,
    recent: Mutex<Recent>,
}

impl TableStats {
    pub fn new() -> Self {
        let mut recent = Recent::default();
        recent.history.push_back((Instant::now(), 0, 0));
        Self {
            counters: Counters::default(),
            recent: Mutex::new(recent),
        }
    }

    /// The running totals, as the stats' checkpoint record (the recent windows and the
    /// per-actor counts describe the actors of this run only, and start afresh).
    pub fn checkpoint_record(&self) -> pb::TableStatsCheckpoint {
        let c = &self.counters;
        let load = |a: &AtomicU64| a.load(Ordering::Relaxed);
        pb::TableStatsCheckpoint {
            inserted_episodes: load(&c.inserted_episodes),
            copies_rejected: load(&c.copies_rejected),
            evicted_episodes: load(&c.evicted_episodes),
            eval_episodes: load(&c.eval_episodes),
            eval_successes: load(&c.eval_successes),
            sampled_batches: load(&c.sampled_batches),
        }
    }

    /// Restores the totals of the stats' checkpoint record.
    pub fn restore_record(&self, record: &pb::TableStatsCheckpoint) {
        let c = &self.counters;
        let store = |a: &AtomicU64, v: u64| a.store(v, Ordering::Relaxed);
        store(&c.inserted_episodes, record.inserted_episodes);
        store(&c.copies_rejected, record.copies_rejected);
        store(&c.evicted_episodes, record.evicted_episodes);
        store(&c.eval_episodes, record.eval_episodes);
        store(&c.eval_successes, record.eval_successes);
        store(&c.sampled_batches, record.sampled_batches);
    }

    /// Records an episode an actor sent (stored or eval): success at its last step.
    pub fn record_episode(
        &self,
        actor_id: &str,
        steps: usize,
        success: bool,
        eval: bool,
        policy_version: u64,
    ) {
        let mut r = self.lock();
        let window = if eval { &mut r.eval } else { &mut r.train };
        if window.len() == RECENT {
            window.pop_front();
        }
        window.push_back(success);
        let known = r.actors.contains_key(actor_id) || r.actors.len() < MAX_ACTORS;
        let actor_id = if known { actor_id } else { OTHER_ACTORS };
        let actor = r
            .actors
            .entry(actor_id.to_owned())
            .or_insert_with(|| pb::ActorStats {
                actor_id: actor_id.to_owned(),
                ..Default::default()
            });
        if eval {
            actor.eval_episodes += 1;
        } else {
            actor.episodes += 1;
            actor.transitions += steps as u64;
        }
        actor.last_policy_version = actor.last_policy_version.max(policy_version);
    }

    /// Fills the counter, rate and success fields of a `TableStats` message; the rate
    /// limiter owns the inserted and sampled transition counts.
    pub fn fill(
        &self,
        inserted_transitions: u64,
        sampled_transitions: u64,
        out: &mut pb::TableStats,
    ) {
        let c = &self.counters;
        let load = |a: &AtomicU64| a.load(Ordering::Relaxed);
        out.inserted_real_episodes = load(&c.inserted_episodes);
        out.inserted_real_transitions = inserted_transitions;
        out.copies_rejected = load(&c.copies_rejected);
        out.evicted_episodes = load(&c.evicted_episodes);
        out.eval_episodes = load(&c.eval_episodes);
        out.eval_successes = load(&c.eval_successes);
        out.sampled_batches = load(&c.sampled_batches);
        out.sampled_transitions = sampled_transitions;
        out.samples_per_insert = ratio(
            out.sampled_transitions as f64,
            out.inserted_real_transitions as f64,
        );

        let mut r = self.lock();
        let now = Instant::now();
        if r.history
            .back()
            .is_none_or(|last| now.duration_since(last.0) >= Duration::from_secs(1))
        {
            r.history
                .push_back((now, out.inserted_real_transitions, out.sampled_transitions));
        }
        while r.history.len() > 2 && now.duration_since(r.history[1].0) >= RATE_WINDOW {
            r.history.pop_front();
        }
        let (t0, i0, s0) = r.history[0];
        let dt = now.duration_since(t0).as_secs_f64();
        out.inserts_per_s = ratio((out.inserted_real_transitions - i0) as f64, dt);
        out.samples_per_s = ratio((out.sampled_transitions - s0) as f64, dt);
        let rate =
            |w: &VecDeque<bool>| ratio(w.iter().filter(|&&s| s).count() as f64, w.len() as f64);
        out.train_success_rate = if r.train.is_empty() {
            f64::NAN
        } else {
            rate(&r.train)
        };
        out.eval_success_rate = if r.eval.is_empty() {
            f64::NAN
        } else {
            rate(&r.eval)
        };
        out.recent_train_episodes = r.train.len() as u32;
        out.recent_eval_episodes = r.eval.len() as u32;
        out.actors = r.actors.values().cloned().collect();
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Recent> {
        self.recent.lock().unwrap_or_else(|e| e.into_inner())
    }
}

impl Default for TableStats {
    fn default() -> Self {
        Self::new()
    }
}

/// a / b, or 0 when b is 0.
fn ratio(a: f64, b: f64) -> f64 {
    if b > 0.0 { a / b } else { 0.0 }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn actors_past_the_limit_are_counted_together_and_known_ones_still_by_id() {
        let stats = TableStats::new();
        for i in 0..MAX_ACTORS + 10 {
            stats.record_episode(&format!("a{i}"), 50, false, false, 1);
        }
        stats.record_episode("a0", 50, false, false, 2);
        let mut out = pb::TableStats::default();
        stats.fill(0, 0, &mut out);
        assert_eq!(out.actors.len(), MAX_ACTORS + 1);
        let by_id = |id: &str| {
            out.actors
                .iter()
                .find(|a| a.actor_id == id)
                .unwrap()
                .clone()
        };
        assert_eq!(by_id(OTHER_ACTORS).episodes, 10);
        assert_eq!(
            (by_id("a0").episodes, by_id("a0").last_policy_version),
            (2, 2)
        );
    }
}
