//! HER + GER at sample time (`docs/DESIGN.md` §4): draws and relabels one minibatch.

use ker_proto::floats::to_bytes;
use ker_proto::v1 as pb;
use rand::Rng;

use crate::kaleidoscope::{KerConfig, reflect_transition};
use crate::reflection::TransitionMut;
use crate::table::{Table, View, Widths};
use crate::task::{GoalAugment, RewardConvention, Symmetry, Task};

/// Relabelling settings. Defaults are the authors' (replay_k = 4, n_GER = 4, and the task's
/// GER radius, which is its success threshold unless its entry says otherwise).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SamplerConfig {
    /// Probability that HER replaces a transition's goal by a later achieved goal.
    pub future_p: f64,
    /// GER goals added per transition (none for tasks without GER).
    pub ger_copies: usize,
    /// GER offsets are uniform in the ball of this radius for every task; None: each task's
    /// own radius.
    pub ger_radius: Option<f64>,
    /// KER at sample time (`--ker-at sample`): each transition of a task with a symmetry is
    /// moved by one transform of this set. None: KER happens at insert, or not at all.
    pub ker: Option<KerConfig>,
}

impl Default for SamplerConfig {
    fn default() -> Self {
        Self {
            future_p: 0.8,
            ger_copies: 4,
            ger_radius: None,
            ker: None,
        }
    }
}

impl SamplerConfig {
    /// Goals per transition in a batch of this task.
    pub fn goal_copies(&self, task: &Task) -> usize {
        match task.goal_augment {
            GoalAugment::None => 1,
            _ => 1 + self.ger_copies,
        }
    }

    /// The GER radius for a task.
    pub fn ger_radius(&self, task: &Task) -> f64 {
        self.ger_radius.unwrap_or(task.ger_radius)
    }
}

/// The sparse reward of reaching `goal` when the achieved goal is `achieved`.
#[inline]
pub fn reward(task: &Task, achieved: &[f32], goal: &[f32]) -> f32 {
    let d2: f32 = achieved
        .iter()
        .zip(goal)
        .map(|(a, g)| (a - g) * (a - g))
        .sum();
    task.reward.reward(d2.sqrt() <= task.distance_threshold)
}

/// Bits of one coordinate of a cube point: three coordinates come from one 64-bit draw.
const BITS: u32 = 21;
/// 2^21: a coordinate is the midpoint of one of 2^21 equal cells of [-1, 1), held as the odd
/// integer 2k + 1 − 2^21 (the midpoint times 2^21), so that the ball test is exact integer
/// arithmetic and a rejected point never touches a float.
const ONE: i64 = 1 << BITS;

/// Draws a point of the cube [-1, 1)^n into `out` (n = `out.len()`), each coordinate times
/// 2^21; true when it lies in the unit ball. Each draw takes one 64-bit word per three
/// coordinates.
#[inline(always)]
fn cube_point(out: &mut [i32], rng: &mut impl Rng) -> bool {
    let (mut bits, mut left, mut norm) = (0u64, 0, 0i64);
    for c in out.iter_mut() {
        if left == 0 {
            (bits, left) = (rng.next_u64(), 64 / BITS);
        }
        let u = 2 * (bits & (ONE as u64 - 1)) as i64 + 1 - ONE;
        *c = u as i32;
        norm += u * u;
        (bits, left) = (bits >> BITS, left - 1);
    }
    norm <= ONE * ONE
}

/// A point uniform in the `out.len()`-dimensional ball of radius `r`, written into `out`
/// (rejection from the cube: for 3 dimensions the same law as `r·U^(1/3)` along a uniform
/// direction). Goals are a few floats wide, where rejection accepts often enough. Each
/// coordinate is one of 2^21 evenly spaced values, three from one 64-bit draw: a third
/// of the generator's work of a full-precision float each, far finer than any goal.
pub fn ball_offset(r: f64, out: &mut [f64], rng: &mut impl Rng) {
    let mut cells = vec![0; out.len()];
    while !cube_point(&mut cells, rng) {}
    let scale = r / ONE as f64;
    for (o, c) in out.iter_mut().zip(&cells) {
        *o = *c as f64 * scale;
    }
}

/// Fills `offsets` with points of the unit ball, `g` integers each, every coordinate times
/// 2^21 (as [`cube_point`] draws them): the random stream and the points of calling
/// [`ball_offset`] once a point.
///
/// Each candidate is written where the next kept point goes and kept by adding its verdict
/// to the count: no branch on a verdict that is a coin flip. Each round draws only as many
/// candidates as points are still missing, never one more than drawing point after point.
#[inline(always)]
fn fill_ball(g: usize, offsets: &mut [i32], rng: &mut impl Rng) {
    let wanted = offsets.len() / g;
    let mut kept = 0;
    while kept < wanted {
        for _ in 0..wanted - kept {
            kept += cube_point(&mut offsets[kept * g..(kept + 1) * g], rng) as usize;
        }
    }
}

/// Draws under one read lock at most this many transitions, so inserts are never held up
/// for a whole batch.
const CHUNK: usize = 64;

/// One drawn transition: its first row in the table, the row whose achieved goal HER puts
/// in (None: the episode's own goal), and the episode (an index into the view's).
#[derive(Clone, Copy)]
struct Pick {
    row: usize,
    goal_row: Option<usize>,
    episode: usize,
    t: usize,
}

/// Draws `size` transitions from `table` and relabels them; None when the table is empty.
///
/// Under the read lock, a chunk at a time, in four passes so that the chunk's random
/// reads of a table far larger than the caches are in flight together rather than one
/// after another: draw candidates and prefetch their episodes' metadata; accept each (or
/// redraw it), pick its HER goal (with probability `future_p` the achieved goal at a step
/// t' uniform in t+1 ..= T, else the episode's goal) and prefetch its rows; then, while
/// those loads are on their way, draw the chunk's GER offsets (arithmetic only), and last
/// copy the rows out. Without a lock: KER at sample time where configured (before GER, so
/// that GER jitters the moved goal), the GER goals and every reward.
pub fn build_batch(
    task: &Task,
    config: &SamplerConfig,
    table: &Table,
    size: usize,
    rng: &mut impl Rng,
) -> Option<pb::Batch> {
    match (task.obs_dim, task.goal_dim, task.action_dim) {
        (25, 3, 4) => batch(Widths::<25, 3, 4>::of(task), task, config, table, size, rng),
        (10, 3, 4) => batch(Widths::<10, 3, 4>::of(task), task, config, table, size, rng),
        _ => batch(Widths::<0, 0, 0>::of(task), task, config, table, size, rng),
    }
}

/// A batch's arrays as they are filled, one transition after another: the rows copied out
/// of the table, the goal each is relabelled with (GER's copies appended after the batch's
/// own), and where each transition came from.
struct Columns {
    observations: Vec<f32>,
    next_observations: Vec<f32>,
    achieved: Vec<f32>,
    next_achieved: Vec<f32>,
    actions: Vec<f32>,
    goals: Vec<f32>,
    her_relabelled: Vec<bool>,
    episode_ids: Vec<u64>,
    steps: Vec<u32>,
}

impl Columns {
    fn with_capacity(size: usize, (d, g, a): (usize, usize, usize), copies: usize) -> Self {
        Self {
            observations: Vec::with_capacity(size * d),
            next_observations: Vec::with_capacity(size * d),
            achieved: Vec::with_capacity(size * g),
            next_achieved: Vec::with_capacity(size * g),
            actions: Vec::with_capacity(size * a),
            goals: Vec::with_capacity(copies * size * g),
            her_relabelled: Vec::with_capacity(size),
            episode_ids: Vec::with_capacity(size),
            steps: Vec::with_capacity(size),
        }
    }

    fn len(&self) -> usize {
        self.episode_ids.len()
    }

    /// Copies a drawn transition's rows, and its goal, out of the table.
    #[inline(always)]
    fn push<const D: usize, const G: usize, const A: usize>(
        &mut self,
        view: &View<'_>,
        w: Widths<D, G, A>,
        p: &Pick,
    ) {
        let rows = view.transition(w, p.row);
        self.observations.extend_from_slice(rows.observation);
        self.achieved.extend_from_slice(rows.achieved_goal);
        self.actions.extend_from_slice(rows.action);
        self.next_observations
            .extend_from_slice(rows.next_observation);
        self.next_achieved
            .extend_from_slice(rows.next_achieved_goal);
        self.goals.extend_from_slice(match p.goal_row {
            Some(r) => view.achieved_goal_at(w, r),
            None => view.meta(p.episode).desired_goal.as_slice(),
        });
        self.her_relabelled.push(p.goal_row.is_some());
        self.episode_ids.push(view.meta(p.episode).id);
        self.steps.push(p.t as u32);
    }

    /// KER at sample time: each transition moved by one transform of the set, its goal
    /// with it (before GER appends its copies).
    fn reflect(
        &mut self,
        symmetry: &Symmetry,
        ker: &KerConfig,
        (d, g, a): (usize, usize, usize),
        rng: &mut impl Rng,
    ) {
        let mut scratch = Vec::with_capacity(d);
        for i in 0..self.len() {
            let rows = TransitionMut {
                observation: &mut self.observations[i * d..(i + 1) * d],
                next_observation: &mut self.next_observations[i * d..(i + 1) * d],
                achieved_goal: &mut self.achieved[i * g..(i + 1) * g],
                next_achieved_goal: &mut self.next_achieved[i * g..(i + 1) * g],
                action: &mut self.actions[i * a..(i + 1) * a],
                goal: &mut self.goals[i * g..(i + 1) * g],
            };
            reflect_transition(symmetry, ker, rows, &mut scratch, rng);
        }
    }

    /// Every goal copy's reward, copy by copy, so that each goal meets its achieved goal
    /// without a division per row; then the wire batch.
    fn into_batch(self, task: &Task, (d, g, a): (usize, usize, usize), copies: usize) -> pb::Batch {
        let size = self.len();
        let mut rewards = Vec::with_capacity(copies * size);
        for copy in self.goals.chunks_exact(size * g) {
            rewards.extend(
                copy.chunks_exact(g)
                    .zip(self.next_achieved.chunks_exact(g))
                    .map(|(goal, achieved)| reward(task, achieved, goal)),
            );
        }
        pb::Batch {
            env_id: task.env_id.clone(),
            size: size as u32,
            goal_copies: copies as u32,
            obs_dim: d as u32,
            goal_dim: g as u32,
            action_dim: a as u32,
            achieved_goals: to_bytes(self.achieved),
            reward_convention: match task.reward {
                RewardConvention::MinusOneZero => pb::RewardConvention::MinusOneZero,
                RewardConvention::ZeroOne => pb::RewardConvention::ZeroOne,
            } as i32,
            observations: to_bytes(self.observations),
            next_observations: to_bytes(self.next_observations),
            next_achieved_goals: to_bytes(self.next_achieved),
            actions: to_bytes(self.actions),
            goals: to_bytes(self.goals),
            rewards: to_bytes(rewards),
            her_relabelled: self.her_relabelled,
            episode_ids: self.episode_ids,
            steps: self.steps,
        }
    }
}

/// Draws `n` transitions into `picks`, in two passes so that their random reads are in
/// flight together: candidates with their episodes' metadata prefetched; then each accepted
/// (or redrawn), its HER goal picked and its rows prefetched.
#[inline(always)]
fn draw_chunk(
    view: &View<'_>,
    future_p: f64,
    n: usize,
    candidates: &mut Vec<(usize, usize)>,
    picks: &mut Vec<Pick>,
    rng: &mut impl Rng,
) {
    candidates.clear();
    for _ in 0..n {
        let (episode, t) = view.candidate(rng);
        view.prefetch_meta(episode);
        candidates.push((episode, t));
    }
    picks.clear();
    for &(episode, t) in candidates.iter() {
        let (episode, t) = if view.accepts(episode, t) {
            (episode, t)
        } else {
            view.draw(rng)
        };
        let ep = view.meta(episode);
        let future = (rng.random::<f64>() < future_p).then(|| rng.random_range(t + 1..=ep.steps));
        let pick = Pick {
            row: ep.start + t,
            goal_row: future.map(|f| ep.start + f),
            episode,
            t,
        };
        view.prefetch_rows(pick.row, pick.goal_row);
        picks.push(pick);
    }
}

#[inline(always)]
fn batch<const D: usize, const G: usize, const A: usize>(
    w: Widths<D, G, A>,
    task: &Task,
    config: &SamplerConfig,
    table: &Table,
    size: usize,
    rng: &mut impl Rng,
) -> Option<pb::Batch> {
    let dims @ (_, g, _) = (w.obs(), w.goal(), w.action());
    let copies = config.goal_copies(task);
    let mut columns = Columns::with_capacity(size, dims, copies);
    // GER copy c's offsets (c = 1 .. copies) are `offsets[(c - 1) * size * g ..][.. size * g]`.
    let mut offsets = vec![0i32; (copies - 1) * size * g];
    let mut candidates = Vec::with_capacity(CHUNK.min(size));
    let mut picks = Vec::with_capacity(CHUNK.min(size));
    while columns.len() < size {
        let view = table.view();
        if view.is_empty() {
            return None;
        }
        let done = columns.len();
        let n = CHUNK.min(size - done);
        draw_chunk(&view, config.future_p, n, &mut candidates, &mut picks, rng);
        // While the rows' loads are on their way: the chunk's GER offsets (arithmetic only).
        for copy in offsets.chunks_exact_mut(size * g) {
            fill_ball(g, &mut copy[done * g..(done + n) * g], rng);
        }
        for p in &picks {
            columns.push(&view, w, p);
        }
    }
    if let (Some(ker), Some(symmetry)) = (&config.ker, &task.ker) {
        columns.reflect(symmetry, ker, dims, rng);
    }
    let scale = config.ger_radius(task) / ONE as f64;
    for copy in offsets.chunks_exact(size * g) {
        jitter(w, task.goal_augment, scale, &mut columns.goals, size, copy);
    }
    Some(columns.into_batch(task, dims, copies))
}

/// Appends one GER copy to `goals`: the batch's own goals (its first `size`), each moved by
/// its offset of `offsets` (integer cells, times `scale`) as the task's mode says.
#[inline(always)]
fn jitter<const D: usize, const G: usize, const A: usize>(
    w: Widths<D, G, A>,
    mode: GoalAugment,
    scale: f64,
    goals: &mut Vec<f32>,
    size: usize,
    offsets: &[i32],
) {
    let g = w.goal();
    let moved = |goal: f32, offset: i32| goal + (offset as f64 * scale) as f32;
    let end = goals.len();
    goals.extend_from_within(..size * g);
    let copy = &mut goals[end..];
    match mode {
        GoalAugment::None => {}
        GoalAugment::Ball => {
            for (goal, &offset) in copy.iter_mut().zip(offsets) {
                *goal = moved(*goal, offset);
            }
        }
        GoalAugment::Planar { x, y } => {
            for (goal, offset) in copy.chunks_exact_mut(g).zip(offsets.chunks_exact(g)) {
                goal[0] = moved(goal[0], offset[0]).clamp(x.0, x.1);
                goal[1] = moved(goal[1], offset[1]).clamp(y.0, y.1);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use rand::rngs::SmallRng;
    use rand::{RngCore, SeedableRng};

    use super::*;
    use crate::task::TaskTable;

    /// A copy's offsets, drawn a stretch of goals at a time, take exactly the random numbers
    /// and give exactly the points of drawing one goal after another with `ball_offset`,
    /// and a copy moves each goal by its own offset.
    #[test]
    fn a_copy_is_jittered_as_goal_after_goal() {
        let task = TaskTable::builtin().find("FetchPush-v4").unwrap();
        let base: Vec<f32> = (0..3 * 300).map(|i| (i % 7) as f32 * 0.1).collect();
        let mut rng = SmallRng::seed_from_u64(9);
        let mut offsets = vec![0; base.len()];
        fill_ball(3, &mut offsets[..3 * 100], &mut rng);
        fill_ball(3, &mut offsets[3 * 100..], &mut rng);
        let after_copy = rng.next_u64();
        let mut goals = base.clone();
        jitter(
            Widths::<25, 3, 4>::of(task),
            task.goal_augment,
            0.05 / ONE as f64,
            &mut goals,
            300,
            &offsets,
        );

        let mut rng = SmallRng::seed_from_u64(9);
        let mut offset = [0.0; 3];
        let mut expected = base.clone();
        for goal in expected.chunks_exact_mut(3) {
            ball_offset(0.05, &mut offset, &mut rng);
            for (g, o) in goal.iter_mut().zip(offset) {
                *g += o as f32;
            }
        }
        assert_eq!(goals[..base.len()], base, "the batch's own goals moved");
        assert_eq!(goals[base.len()..], expected);
        assert_eq!(
            after_copy,
            rng.next_u64(),
            "the copy drew more than it used"
        );
    }
}
