//! The store of one task: a ring of rows in structure-of-arrays layout, counted in
//! transitions, evicting whole episodes oldest first.
//!
//! An episode of T steps takes T+1 consecutive rows: row t holds observation t, achieved
//! goal t and action t side by side (the last row's action is zeros), and the success flag
//! after step t in an array of its own. The rows live in one flat array, so a transition
//! (rows t and t+1) is one contiguous read at a computed offset: for Fetch's 25 + 3 + 4
//! floats, two rows are four cache lines, with no pointer chasing and no reference
//! counting.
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
    /// Bytes of the row arrays written so far (the ring is reserved whole; pages never
    /// written cost no memory): they grow to the ring's size, then stay.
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
    /// Row r is `rows[r * width..(r + 1) * width]`: observation, achieved goal, action.
    rows: Vec<f32>,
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

/// The widths of a row's fields: the task's observation, goal and action. The sampler
/// compiles Fetch's as constants (`Widths<25, 3, 4>`), so that its row copies are a few
/// vector moves rather than `memcpy` calls and its goal and reward loops unroll; a 0 means
/// the width is read at run time ([`Dims`], any task).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Widths<const D: usize, const G: usize, const A: usize> {
    obs: usize,
    goal: usize,
    action: usize,
}

/// Widths read at run time, as the table keeps them.
pub(crate) type Dims = Widths<0, 0, 0>;

impl<const D: usize, const G: usize, const A: usize> Widths<D, G, A> {
    pub(crate) fn of(task: &Task) -> Self {
        Self {
            obs: task.obs_dim,
            goal: task.goal_dim,
            action: task.action_dim,
        }
    }

    pub(crate) fn obs(self) -> usize {
        if D == 0 { self.obs } else { D }
    }

    pub(crate) fn goal(self) -> usize {
        if G == 0 { self.goal } else { G }
    }

    pub(crate) fn action(self) -> usize {
        if A == 0 { self.action } else { A }
    }

    /// Floats in one row.
    pub(crate) fn width(self) -> usize {
        self.obs() + self.goal() + self.action()
    }
}

/// The stored fields of one transition, borrowed from the table's rows.
pub(crate) struct StoredTransition<'a> {
    pub observation: &'a [f32],
    pub achieved_goal: &'a [f32],
    pub action: &'a [f32],
    pub next_observation: &'a [f32],
    pub next_achieved_goal: &'a [f32],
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

    /// A candidate transition, as (episode index, step): an episode uniformly, then a step
    /// uniformly below the longest episode's length. [`View::accepts`] keeps it or not, so
    /// that accepted draws are uniform over all stored transitions; drawing touches no
    /// stored data, so many can be drawn and their episodes prefetched before any is
    /// checked. The view must not be empty.
    pub fn candidate(&self, rng: &mut impl Rng) -> (usize, usize) {
        (
            rng.random_range(0..self.inner.episodes.len()),
            rng.random_range(0..self.inner.longest),
        )
    }

    /// Whether episode `index` has a step `t` (accepted with probability steps / longest).
    pub fn accepts(&self, index: usize, t: usize) -> bool {
        t < self.inner.episodes[index].steps
    }

    /// A transition uniform over all stored transitions, as (episode index, step). The
    /// view must not be empty.
    pub fn draw(&self, rng: &mut impl Rng) -> (usize, usize) {
        loop {
            let (i, t) = self.candidate(rng);
            if self.accepts(i, t) {
                return (i, t);
            }
        }
    }

    /// The episode at an index [`View::draw`] gave.
    pub fn meta(&self, index: usize) -> &EpisodeMeta {
        &self.inner.episodes[index]
    }

    /// Asks the CPU to start loading episode `index`'s metadata. Only a hint, as
    /// [`View::prefetch_rows`].
    pub fn prefetch_meta(&self, index: usize) {
        prefetch(std::slice::from_ref(&self.inner.episodes[index]));
    }

    /// Asks the CPU to start loading rows `row` and `row + 1` (a transition; the row numbers
    /// are [`EpisodeMeta::start`] plus a step) and, where given, the achieved goal of row
    /// `goal_row`, so that reading them later finds them cached. Only a hint: it reads
    /// nothing and changes nothing.
    pub fn prefetch_rows(&self, row: usize, goal_row: Option<usize>) {
        let w = self.dims.width();
        prefetch(&self.inner.rows[row * w..(row + 2) * w]);
        if let Some(r) = goal_row {
            let goal = r * w + self.dims.obs;
            prefetch(&self.inner.rows[goal..goal + self.dims.goal]);
        }
    }

    /// The transition at rows `row` and `row + 1` (an episode's [`EpisodeMeta::start`] plus
    /// a step), split at widths `w`, which must be the table's.
    #[inline(always)]
    pub(crate) fn transition<const D: usize, const G: usize, const A: usize>(
        &self,
        w: Widths<D, G, A>,
        row: usize,
    ) -> StoredTransition<'_> {
        let (d, g, width) = (w.obs(), w.goal(), w.width());
        let rows = &self.inner.rows[row * width..(row + 2) * width];
        StoredTransition {
            observation: &rows[..d],
            achieved_goal: &rows[d..d + g],
            action: &rows[d + g..width],
            next_observation: &rows[width..width + d],
            next_achieved_goal: &rows[width + d..width + d + g],
        }
    }

    /// The achieved goal of row `row`, at widths `w`, which must be the table's.
    #[inline(always)]
    pub(crate) fn achieved_goal_at<const D: usize, const G: usize, const A: usize>(
        &self,
        w: Widths<D, G, A>,
        row: usize,
    ) -> &[f32] {
        let at = row * w.width() + w.obs();
        &self.inner.rows[at..at + w.goal()]
    }

    /// Observation `t` of an episode, for t in 0..=steps.
    pub fn observation(&self, ep: &EpisodeMeta, t: usize) -> &[f32] {
        let at = (ep.start + t) * self.dims.width();
        &self.inner.rows[at..at + self.dims.obs]
    }

    pub fn achieved_goal(&self, ep: &EpisodeMeta, t: usize) -> &[f32] {
        let at = (ep.start + t) * self.dims.width() + self.dims.obs;
        &self.inner.rows[at..at + self.dims.goal]
    }

    /// Action `t`, for t in 0..steps.
    pub fn action(&self, ep: &EpisodeMeta, t: usize) -> &[f32] {
        let at = (ep.start + t) * self.dims.width() + self.dims.obs + self.dims.goal;
        &self.inner.rows[at..at + self.dims.action]
    }

    /// The whole trajectory, copied out.
    pub fn episode(&self, ep: &EpisodeMeta) -> EpisodeData {
        let rows = ep.rows();
        let mut data = EpisodeData {
            observations: Vec::with_capacity(rows * self.dims.obs),
            achieved_goals: Vec::with_capacity(rows * self.dims.goal),
            desired_goal: ep.desired_goal.as_slice().to_vec(),
            actions: Vec::with_capacity(ep.steps * self.dims.action),
            successes: self.inner.successes[ep.start + 1..ep.start + rows].to_vec(),
        };
        for t in 0..rows {
            data.observations.extend_from_slice(self.observation(ep, t));
            data.achieved_goals
                .extend_from_slice(self.achieved_goal(ep, t));
            if t < ep.steps {
                data.actions.extend_from_slice(self.action(ep, t));
            }
        }
        data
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
            dims: Dims::of(task),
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

    /// Puts back one trajectory from a checkpoint or the log, with its id and origin;
    /// trajectories come oldest first, as they were stored. Returns the episodes evicted.
    pub fn restore(&self, id: u64, source_id: u64, transform: Transform, data: EpisodeData) -> u64 {
        let mut inner = self.exclusive();
        let meta = EpisodeMeta {
            id,
            source_id,
            transform,
            start: 0,
            steps: data.steps(),
            desired_goal: Goal::new(&data.desired_goal),
        };
        self.append(&mut inner, meta, &data)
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
        let w = self.dims.width();
        let end = start + rows;
        if inner.successes.len() < end {
            // The whole ring is reserved at the first insert: pages never written cost no
            // memory, and an allocation that never moves keeps its huge pages whole (a
            // growing one is remapped to addresses of another alignment, which splits
            // them, and then most random row reads also miss the TLB).
            grow(&mut inner.rows, self.ring_rows * w, end * w);
            grow(&mut inner.successes, self.ring_rows, end);
            inner.occupancy.bytes = (4 * inner.rows.len() + inner.successes.len()) as u64;
        }
        for (t, row) in inner.rows[start * w..end * w]
            .chunks_exact_mut(w)
            .enumerate()
        {
            let (obs, rest) = row.split_at_mut(d);
            let (goal, action) = rest.split_at_mut(g);
            obs.copy_from_slice(&data.observations[t * d..(t + 1) * d]);
            goal.copy_from_slice(&data.achieved_goals[t * g..(t + 1) * g]);
            match data.actions.get(t * a..(t + 1) * a) {
                Some(taken) => action.copy_from_slice(taken),
                None => action.fill(0.0),
            }
        }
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

/// Makes room for `capacity` values (exactly) and fills up to `len` with defaults. The room
/// is asked to be backed by huge pages where the kernel allows them: samples read rows at
/// random across the whole ring, and with 4 KiB pages nearly every read would also miss
/// the TLB.
fn grow<T: Default + Clone>(v: &mut Vec<T>, capacity: usize, len: usize) {
    if v.capacity() < capacity {
        v.reserve_exact(capacity - v.len());
        advise_huge_pages(v);
    }
    v.resize(len, T::default());
}

/// Only advice: where transparent huge pages are off, or the call fails, rows stay on
/// ordinary pages and nothing else changes.
fn advise_huge_pages<T>(v: &mut Vec<T>) {
    #[cfg(target_os = "linux")]
    {
        const PAGE: usize = 4096;
        let start = v.as_mut_ptr().cast::<u8>();
        // From the page the allocation starts in: advice that covers the allocator's whole
        // mapping leaves it one mapping, which a later reallocation can move (mremap)
        // instead of copying.
        let before = start as usize % PAGE;
        let bytes = v.capacity() * std::mem::size_of::<T>();
        // SAFETY: the range is the vector's allocation and the start of its first page;
        // MADV_HUGEPAGE changes how the kernel backs memory, never its contents.
        let _ = unsafe {
            rustix::mm::madvise(
                start.wrapping_sub(before).cast(),
                bytes + before,
                rustix::mm::Advice::LinuxHugepage,
            )
        };
    }
    #[cfg(not(target_os = "linux"))]
    let _ = v;
}

/// Prefetches every cache line `values` touches into all cache levels.
fn prefetch<T>(values: &[T]) {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{_MM_HINT_T0, _mm_prefetch};
        const LINE: usize = 64;
        let start = values.as_ptr().cast::<i8>();
        let misalign = start as usize % LINE;
        let lines = (misalign + std::mem::size_of_val(values)).div_ceil(LINE);
        for line in 0..lines {
            // A prefetch is only a hint: it never faults, so an address in the same cache
            // line as the slice but outside it is harmless.
            let address = start.wrapping_sub(misalign).wrapping_add(line * LINE);
            // SAFETY: prefetching reads no memory the program can observe.
            unsafe { _mm_prefetch::<_MM_HINT_T0>(address) };
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = values;
}
