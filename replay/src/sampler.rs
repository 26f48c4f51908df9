//! HER + GER at sample time (`docs/DESIGN.md` §4): draws and relabels one minibatch.

use ker_proto::floats::to_bytes;
use ker_proto::v1 as pb;
use rand::Rng;

use crate::table::Table;
use crate::task::{ACTION_DIM, GOAL_DIM, GoalAugment, Task};

/// Relabelling settings. Defaults are the authors' (replay_k = 4, n_GER = 4, radius equal
/// to the success threshold).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SamplerConfig {
    /// Probability that HER replaces a transition's goal by a later achieved goal.
    pub future_p: f64,
    /// GER goals added per transition (none for tasks without GER).
    pub ger_copies: usize,
    /// GER offsets are uniform in the ball of this radius (metres).
    pub ger_radius: f64,
}

impl Default for SamplerConfig {
    fn default() -> Self {
        Self {
            future_p: 0.8,
            ger_copies: 4,
            ger_radius: 0.05,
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
}

/// The sparse reward of reaching `goal` when the achieved goal is `achieved`.
pub fn reward(task: &Task, achieved: &[f32], goal: &[f32]) -> f32 {
    let d2: f32 = achieved
        .iter()
        .zip(goal)
        .map(|(a, g)| (a - g) * (a - g))
        .sum();
    if d2.sqrt() > task.distance_threshold {
        -1.0
    } else {
        0.0
    }
}

/// A point uniform in the ball of radius `r` (rejection from the cube: the same law as
/// `r·U^(1/3)` along a uniform direction).
pub fn ball_offset(r: f64, rng: &mut impl Rng) -> [f64; 3] {
    loop {
        let v: [f64; 3] = [0; 3].map(|_| rng.random::<f64>() * 2.0 - 1.0);
        if v.iter().map(|c| c * c).sum::<f64>() <= 1.0 {
            return v.map(|c| c * r);
        }
    }
}

/// Draws under one read lock at most this many transitions, so inserts are never held up
/// for a whole batch.
const CHUNK: usize = 64;

/// Draws `size` transitions from `table` and relabels them; None when the table is empty.
///
/// Under the read lock, a chunk at a time: the transition's rows and its HER goal (with
/// probability `future_p` the achieved goal at a step t' uniform in t+1 ..= T, else the
/// episode's goal). Without a lock: the GER goals and every reward.
pub fn build_batch(
    task: &Task,
    config: &SamplerConfig,
    table: &Table,
    size: usize,
    rng: &mut impl Rng,
) -> Option<pb::Batch> {
    let d = task.obs_dim;
    let copies = config.goal_copies(task);
    let mut observations = Vec::with_capacity(size * d);
    let mut next_observations = Vec::with_capacity(size * d);
    let mut next_achieved = Vec::with_capacity(size * GOAL_DIM);
    let mut actions = Vec::with_capacity(size * ACTION_DIM);
    let mut goals = vec![0.0f32; copies * size * GOAL_DIM];
    let mut her_relabelled = Vec::with_capacity(size);
    let mut episode_ids = Vec::with_capacity(size);
    let mut steps = Vec::with_capacity(size);
    while episode_ids.len() < size {
        let view = table.view();
        if view.is_empty() {
            return None;
        }
        for _ in 0..CHUNK.min(size - episode_ids.len()) {
            let i = episode_ids.len();
            let (ep, t) = view.draw(rng);
            observations.extend_from_slice(view.observation(&ep, t));
            next_observations.extend_from_slice(view.observation(&ep, t + 1));
            next_achieved.extend_from_slice(view.achieved_goal(&ep, t + 1));
            actions.extend_from_slice(view.action(&ep, t));
            let relabel = rng.random::<f64>() < config.future_p;
            let goal = if relabel {
                view.achieved_goal(&ep, rng.random_range(t + 1..=ep.steps))
            } else {
                &ep.desired_goal
            };
            goals[i * GOAL_DIM..(i + 1) * GOAL_DIM].copy_from_slice(goal);
            her_relabelled.push(relabel);
            episode_ids.push(ep.id);
            steps.push(t as u32);
        }
    }
    let (her_goals, ger_goals) = goals.split_at_mut(size * GOAL_DIM);
    for copy in ger_goals.chunks_exact_mut(size * GOAL_DIM) {
        copy.copy_from_slice(her_goals);
        for goal in copy.chunks_exact_mut(GOAL_DIM) {
            jitter(task, config.ger_radius, goal, rng);
        }
    }
    let rewards: Vec<f32> = goals
        .chunks_exact(GOAL_DIM)
        .enumerate()
        .map(|(row, goal)| {
            reward(
                task,
                &next_achieved[(row % size) * GOAL_DIM..(row % size + 1) * GOAL_DIM],
                goal,
            )
        })
        .collect();
    Some(pb::Batch {
        env_id: task.env_id.to_owned(),
        size: size as u32,
        goal_copies: copies as u32,
        obs_dim: d as u32,
        goal_dim: GOAL_DIM as u32,
        action_dim: ACTION_DIM as u32,
        observations: to_bytes(observations),
        next_observations: to_bytes(next_observations),
        next_achieved_goals: to_bytes(next_achieved),
        actions: to_bytes(actions),
        goals: to_bytes(goals),
        rewards: to_bytes(rewards),
        her_relabelled,
        episode_ids,
        steps,
    })
}

/// Moves a goal by a GER offset, as the task's mode says.
fn jitter(task: &Task, radius: f64, goal: &mut [f32], rng: &mut impl Rng) {
    let offset = ball_offset(radius, rng);
    match task.goal_augment {
        GoalAugment::None => {}
        GoalAugment::Ball => {
            for (g, o) in goal.iter_mut().zip(offset) {
                *g += o as f32;
            }
        }
        GoalAugment::Planar { x, y } => {
            goal[0] = (goal[0] + offset[0] as f32).clamp(x.0, x.1);
            goal[1] = (goal[1] + offset[1] as f32).clamp(y.0, y.1);
        }
    }
}
