//! The store of one task: episodes in insertion order, counted in transitions, evicted FIFO
//! as whole episodes.
//!
//! Each episode is an immutable `Arc` holding its own arrays (structure of arrays), so a
//! sampler clones the few `Arc`s it drew under a short read lock and builds its batch with no
//! lock held, and an insert holds the write lock only to push pointers and evict.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, RwLock, RwLockReadGuard, RwLockWriteGuard};

use rand::Rng;

use crate::episode::EpisodeData;
use crate::kaleidoscope::KerCopy;
use crate::reflection::Transform;

/// One stored trajectory, real or augmented.
#[derive(Debug)]
pub struct StoredEpisode {
    pub id: u64,
    /// The real episode it was made from (its own id for a real one).
    pub source_id: u64,
    pub transform: Transform,
    pub data: EpisodeData,
}

impl StoredEpisode {
    pub fn is_real(&self) -> bool {
        self.transform == Transform::Identity
    }
}

/// What a table holds now.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct Occupancy {
    pub real_episodes: u64,
    pub real_transitions: u64,
    pub augmented_episodes: u64,
    pub augmented_transitions: u64,
    pub bytes: u64,
}

impl Occupancy {
    pub fn transitions(&self) -> u64 {
        self.real_transitions + self.augmented_transitions
    }

    fn add(&mut self, ep: &StoredEpisode, sign: i64) {
        let steps = ep.data.steps() as u64;
        let (episodes, transitions) = if ep.is_real() {
            (&mut self.real_episodes, &mut self.real_transitions)
        } else {
            (&mut self.augmented_episodes, &mut self.augmented_transitions)
        };
        let bytes = ep.data.heap_bytes() as u64;
        if sign > 0 {
            *episodes += 1;
            *transitions += steps;
            self.bytes += bytes;
        } else {
            *episodes -= 1;
            *transitions -= steps;
            self.bytes -= bytes;
        }
    }
}

#[derive(Debug, Default)]
struct Inner {
    episodes: VecDeque<Arc<StoredEpisode>>,
    occupancy: Occupancy,
    /// The longest episode ever stored, the bound for rejection sampling by length.
    longest: usize,
}

/// FIFO episode store with a capacity in transitions (KER copies count).
#[derive(Debug)]
pub struct Table {
    capacity: u64,
    /// Shared by all tables of a server so that episode ids are unique across them; drawn
    /// under this table's write lock so that ids ascend in storage order.
    ids: Arc<AtomicU64>,
    inner: RwLock<Inner>,
}

/// Where an inserted episode went.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Inserted {
    /// The id of the real episode.
    pub id: u64,
    pub evicted: u64,
}

impl Table {
    pub fn new(capacity: u64, ids: Arc<AtomicU64>) -> Self {
        Self { capacity, ids, inner: RwLock::default() }
    }

    pub fn capacity(&self) -> u64 {
        self.capacity
    }

    /// Appends a real episode and its copies together under fresh ids, then evicts the
    /// oldest episodes until the table is within capacity again.
    pub fn insert(&self, real: EpisodeData, copies: Vec<KerCopy>) -> Inserted {
        let mut inner = self.exclusive();
        let id = self.ids.fetch_add(1 + copies.len() as u64, Ordering::Relaxed);
        let group = std::iter::once((Transform::Identity, real)).chain(copies.into_iter().map(|c| (c.transform, c.data)));
        for (offset, (transform, data)) in group.enumerate() {
            let ep = Arc::new(StoredEpisode { id: id + offset as u64, source_id: id, transform, data });
            inner.longest = inner.longest.max(ep.data.steps());
            inner.occupancy.add(&ep, 1);
            inner.episodes.push_back(ep);
        }
        let mut evicted = 0;
        while inner.occupancy.transitions() > self.capacity {
            let Some(old) = inner.episodes.pop_front() else { break };
            inner.occupancy.add(&old, -1);
            evicted += 1;
        }
        Inserted { id, evicted }
    }

    /// Draws `n` transitions uniformly over all stored transitions: an episode uniformly,
    /// accepted with probability steps / longest, then a step uniformly in it. None when the
    /// table is empty.
    pub fn draw(&self, n: usize, rng: &mut impl Rng) -> Option<Vec<(Arc<StoredEpisode>, usize)>> {
        let inner = self.shared();
        let len = inner.episodes.len();
        if len == 0 {
            return None;
        }
        let mut out = Vec::with_capacity(n);
        while out.len() < n {
            let ep = &inner.episodes[rng.random_range(0..len)];
            let t = rng.random_range(0..inner.longest);
            if t < ep.data.steps() {
                out.push((Arc::clone(ep), t));
            }
        }
        Some(out)
    }

    /// Stored episodes with an id above `after_id`, oldest first.
    pub fn read(&self, after_id: u64, limit: usize, real_only: bool) -> Vec<Arc<StoredEpisode>> {
        let inner = self.shared();
        let start = inner.episodes.partition_point(|e| e.id <= after_id);
        inner.episodes.range(start..).filter(|e| !real_only || e.is_real()).take(limit).cloned().collect()
    }

    pub fn occupancy(&self) -> Occupancy {
        self.shared().occupancy
    }

    // A panic while holding the lock leaves the data consistent (every mutation above is
    // completed before anything can panic), so poisoning is ignored.
    fn shared(&self) -> RwLockReadGuard<'_, Inner> {
        self.inner.read().unwrap_or_else(|e| e.into_inner())
    }

    fn exclusive(&self) -> RwLockWriteGuard<'_, Inner> {
        self.inner.write().unwrap_or_else(|e| e.into_inner())
    }
}
