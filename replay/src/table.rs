//! The store of one task: a ring of rows in structure-of-arrays layout, counted in
//! transitions, evicting whole episodes oldest first.
//!
//! An episode of T steps takes T+1 consecutive rows: row t holds observation t, achieved
//! goal t, action t and the success flag after step t (the last row has no action). Rows
//! live in one flat array per field, so gathering a transition is a few independent reads
//! at computed offsets, with no pointer chasing and no reference counting.
//!
//! Locking: an insert holds the write lock only to copy rows in and evict; augmentation
//! happens before. A sampler holds the read lock for a chunk of draws at a time
//! ([`Table::view`]), never for a whole batch.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, RwLock, RwLockReadGuard, RwLockWriteGuard};

use ker_proto::v1 as pb;
use rand::Rng;

use crate::episode::EpisodeData;
use crate::kaleidoscope::KerCopy;
use crate::reflection::Transform;
use crate::task::{MAX_GOAL_DIM, Task};

/// Where one stored trajectory lives and what it is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpisodeMeta {
    pub id: u64,
    /// The real episode it was made from (its own id for a real one).
    pub source_id: u64,
    pub transform: Transform,
    /// First row.
    pub start: usize,
    pub steps: usize,
    pub desired_goal: Goal,
}

/// A desired goal kept inline in its episode's metadata, so that the metadata stays `Copy`
/// and drawing a transition allocates nothing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Goal {
    len: usize,
    values: [f32; MAX_GOAL_DIM],
}

impl Goal {
    /// `values` is at most [`MAX_GOAL_DIM`] wide (the task table's check).
    pub fn new(values: &[f32]) -> Self {
        let mut out = [0.0; MAX_GOAL_DIM];
        out[..values.len()].copy_from_slice(values);
        Self {
            len: values.len(),
            values: out,
        }
    }

    pub fn as_slice(&self) -> &[f32] {
        &self.values[..self.len]
    }
}

impl EpisodeMeta {
    /// The trajectory as the wire (ReadEpisodes) and checkpoints carry it.
    pub fn to_stored(&self, data: EpisodeData, env_id: &str) -> pb::StoredEpisode {
        let (transform, angle) = self.transform.to_proto();
        pb::StoredEpisode {
            id: self.id,
            source_id: self.source_id,
            transform: transform as i32,
            angle,
            episode: Some(data.into_proto(env_id)),
        }
    }
}

impl EpisodeMeta {
    pub fn is_real(&self) -> bool {
        self.transform == Transform::Identity
    }

    fn rows(&self) -> usize {
        self.steps + 1
    }
}

/// What a table holds now.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct Occupancy {
    pub real_episodes: u64,
    pub real_transitions: u64,
    pub augmented_episodes: u64,
    pub augmented_transitions: u64,
    /// Bytes of the row arrays allocated so far (they grow to the ring's size, then stay).
    pub bytes: u64,
}

impl Occupancy {
    pub fn transitions(&self) -> u64 {
        self.real_transitions + self.augmented_transitions
    }

    fn count(&mut self, ep: &EpisodeMeta, add: bool) {
        let (episodes, transitions) = if ep.is_real() {
            (&mut self.real_episodes, &mut self.real_transitions)
        } else {
            (
                &mut self.augmented_episodes,
                &mut self.augmented_transitions,
            )
        };
        if add {
            *episodes += 1;
            *transitions += ep.steps as u64;
        } else {
            *episodes -= 1;
            *transitions -= ep.steps as u64;
        }
    }
}

#[derive(Debug, Default)]
struct Inner {
    observations: Vec<f32>,
    achieved_goals: Vec<f32>,
    actions: Vec<f32>,
    successes: Vec<bool>,
    /// Oldest first; their rows follow each other around the ring.
    episodes: VecDeque<EpisodeMeta>,
    /// The next row to write.
    head: usize,
    occupancy: Occupancy,
    /// The longest episode ever stored, the bound for rejection sampling by length.
    longest: usize,
}

/// FIFO episode store with a capacity in transitions (KER copies count).
#[derive(Debug)]
pub struct Table {
    capacity: u64,
    dims: Dims,
    /// Rows of the ring: the capacity plus one row per 50-step episode plus one longest
    /// episode of slack for the wrap. Shorter episodes use more rows per transition and
    /// are evicted by rows before the transition capacity is reached.
    ring_rows: usize,
    /// Shared by all tables of a server so that episode ids are unique across them; drawn
    /// under this table's write lock so that ids ascend in storage order.
    ids: Arc<EpisodeIds>,
    inner: RwLock<Inner>,
}

/// The widths of a row's fields: the task's observation, goal and action.
#[derive(Debug, Clone, Copy)]
struct Dims {
    obs: usize,
    goal: usize,
    action: usize,
}

/// The source of episode ids; the first is 1, since 0 means "not stored" on the wire.
#[derive(Debug)]
pub struct EpisodeIds(AtomicU64);

impl Default for EpisodeIds {
    fn default() -> Self {
        Self(AtomicU64::new(1))
    }
}

impl EpisodeIds {
    /// Reserves `n` consecutive ids and returns the first.
    fn take(&self, n: u64) -> u64 {
        self.0.fetch_add(n, Ordering::Relaxed)
    }

    /// The id the next insert gets.
    pub fn peek_next(&self) -> u64 {
        self.0.load(Ordering::Relaxed)
    }

    /// After a restore: ids go on from `next` (never backwards).
    pub fn restore_next(&self, next: u64) {
        self.0.fetch_max(next, Ordering::Relaxed);
    }
}

/// Where an inserted episode went.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Inserted {
    /// The id of the real episode.
    pub id: u64,
    pub evicted: u64,
}

/// A read-locked view of a table, for gathering transitions.
pub struct View<'a> {
    inner: RwLockReadGuard<'a, Inner>,
    dims: Dims,
}

impl View<'_> {
    pub fn is_empty(&self) -> bool {
        self.inner.episodes.is_empty()
    }

    /// A transition uniform over all stored transitions: an episode uniformly, accepted
    /// with probability steps / longest, then a step uniformly in it. The view must not be
    /// empty.
    pub fn draw(&self, rng: &mut impl Rng) -> (EpisodeMeta, usize) {
        let eps = &self.inner.episodes;
        loop {
            let ep = eps[rng.random_range(0..eps.len())];
            let t = rng.random_range(0..self.inner.longest);
            if t < ep.steps {
                return (ep, t);
            }
        }
    }

    /// Observation `t` of an episode, for t in 0..=steps.
    pub fn observation(&self, ep: &EpisodeMeta, t: usize) -> &[f32] {
        let row = ep.start + t;
        let d = self.dims.obs;
        &self.inner.observations[row * d..(row + 1) * d]
    }

    pub fn achieved_goal(&self, ep: &EpisodeMeta, t: usize) -> &[f32] {
        let row = ep.start + t;
        &self.inner.achieved_goals[row * self.dims.goal..(row + 1) * self.dims.goal]
    }

    /// Action `t`, for t in 0..steps.
    pub fn action(&self, ep: &EpisodeMeta, t: usize) -> &[f32] {
        let row = ep.start + t;
        &self.inner.actions[row * self.dims.action..(row + 1) * self.dims.action]
    }

    /// The whole trajectory, copied out.
    pub fn episode(&self, ep: &EpisodeMeta) -> EpisodeData {
        let rows = ep.start..ep.start + ep.rows();
        let Dims {
            obs: d,
            goal: g,
            action: a,
        } = self.dims;
        EpisodeData {
            observations: self.inner.observations[rows.start * d..rows.end * d].to_vec(),
            achieved_goals: self.inner.achieved_goals[rows.start * g..rows.end * g].to_vec(),
            desired_goal: ep.desired_goal.as_slice().to_vec(),
            actions: self.inner.actions[rows.start * a..(rows.end - 1) * a].to_vec(),
            successes: self.inner.successes[rows.start + 1..rows.end].to_vec(),
        }
    }
}

impl Table {
    /// A table for `task`'s episodes; `max_steps` bounds the episodes it will be given (the
    /// server's limit).
    pub fn new(capacity: u64, task: &Task, max_steps: usize, ids: Arc<EpisodeIds>) -> Self {
        let capacity_rows = capacity as usize;
        let ring_rows = capacity_rows + capacity_rows.div_ceil(50) + max_steps + 1;
        Self {
            capacity,
            dims: Dims {
                obs: task.obs_dim,
                goal: task.goal_dim,
                action: task.action_dim,
            },
            ring_rows,
            ids,
            inner: RwLock::default(),
        }
    }

    pub fn capacity(&self) -> u64 {
        self.capacity
    }

    /// Appends a real episode and its copies together under fresh ids, then evicts the
    /// oldest episodes until the table is within capacity again.
    pub fn insert(&self, real: EpisodeData, copies: Vec<KerCopy>) -> Inserted {
        let mut inner = self.exclusive();
        let id = self.ids.take(1 + copies.len() as u64);
        let group = std::iter::once((Transform::Identity, real))
            .chain(copies.into_iter().map(|c| (c.transform, c.data)));
        let mut evicted = 0;
        for (offset, (transform, data)) in group.enumerate() {
            let meta = EpisodeMeta {
                id: id + offset as u64,
                source_id: id,
                transform,
                start: 0,
                steps: data.steps(),
                desired_goal: Goal::new(&data.desired_goal),
            };
            evicted += self.append(&mut inner, meta, &data);
        }
        Inserted { id, evicted }
    }

    /// Puts back one trajectory from a checkpoint, with its id and origin; trajectories
    /// come oldest first, as they were stored.
    pub fn restore(&self, id: u64, source_id: u64, transform: Transform, data: EpisodeData) {
        let mut inner = self.exclusive();
        let meta = EpisodeMeta {
            id,
            source_id,
            transform,
            start: 0,
            steps: data.steps(),
            desired_goal: Goal::new(&data.desired_goal),
        };
        self.append(&mut inner, meta, &data);
    }

    /// Writes one trajectory at the head (wrapping to row 0 when it does not fit before the
    /// ring's end), evicting whatever it overwrites and whatever exceeds the capacity.
    fn append(&self, inner: &mut Inner, mut meta: EpisodeMeta, data: &EpisodeData) -> u64 {
        let rows = meta.rows();
        let old_head = inner.head;
        let wrap = old_head + rows > self.ring_rows;
        let start = if wrap { 0 } else { old_head };
        let mut evicted = 0;
        while let Some(front) = inner.episodes.front().copied() {
            let overlaps = front.start < start + rows && front.start + front.rows() > start;
            let skipped = wrap && front.start >= old_head;
            let over = inner.occupancy.transitions() + meta.steps as u64 > self.capacity;
            if !(overlaps || skipped || over) {
                break;
            }
            inner.episodes.pop_front();
            inner.occupancy.count(&front, false);
            evicted += 1;
        }
        let Dims {
            obs: d,
            goal: g,
            action: a,
        } = self.dims;
        let end = start + rows;
        if inner.successes.len() < end {
            // Grow geometrically, but never past the ring's size.
            let rows = end.max(2 * inner.successes.len()).min(self.ring_rows);
            grow(&mut inner.observations, rows * d, end * d);
            grow(&mut inner.achieved_goals, rows * g, end * g);
            grow(&mut inner.actions, rows * a, end * a);
            grow(&mut inner.successes, rows, end);
            inner.occupancy.bytes = (4
                * (inner.observations.capacity()
                    + inner.achieved_goals.capacity()
                    + inner.actions.capacity())
                + inner.successes.capacity()) as u64;
        }
        inner.observations[start * d..end * d].copy_from_slice(&data.observations);
        inner.achieved_goals[start * g..end * g].copy_from_slice(&data.achieved_goals);
        inner.actions[start * a..(end - 1) * a].copy_from_slice(&data.actions);
        inner.successes[start] = false;
        inner.successes[start + 1..end].copy_from_slice(&data.successes);
        meta.start = start;
        inner.head = end;
        inner.longest = inner.longest.max(meta.steps);
        inner.occupancy.count(&meta, true);
        inner.episodes.push_back(meta);
        evicted
    }

    /// Holds the read lock for one chunk of work; keep it short.
    pub fn view(&self) -> View<'_> {
        View {
            inner: self.shared(),
            dims: self.dims,
        }
    }

    /// Stored episodes with an id above `after_id`, oldest first, copied out.
    pub fn read(
        &self,
        after_id: u64,
        limit: usize,
        real_only: bool,
    ) -> Vec<(EpisodeMeta, EpisodeData)> {
        let view = self.view();
        let eps = &view.inner.episodes;
        let first = eps.partition_point(|e| e.id <= after_id);
        eps.range(first..)
            .filter(|e| !real_only || e.is_real())
            .take(limit)
            .map(|e| (*e, view.episode(e)))
            .collect()
    }

    pub fn occupancy(&self) -> Occupancy {
        self.shared().occupancy
    }

    // Every mutation above completes before anything can panic, so a poisoned lock still
    // guards consistent data.
    fn shared(&self) -> RwLockReadGuard<'_, Inner> {
        self.inner.read().unwrap_or_else(|e| e.into_inner())
    }

    fn exclusive(&self) -> RwLockWriteGuard<'_, Inner> {
        self.inner.write().unwrap_or_else(|e| e.into_inner())
    }
}

/// Makes room for `capacity` values (exactly) and fills up to `len` with defaults.
fn grow<T: Default + Clone>(v: &mut Vec<T>, capacity: usize, len: usize) {
    if v.capacity() < capacity {
        v.reserve_exact(capacity - v.len());
    }
    v.resize(len, T::default());
}
