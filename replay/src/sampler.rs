//! HER + GER at sample time (`shared/DESIGN.md` §4): builds one minibatch from transitions
//! the table drew, with no lock held.

use std::sync::Arc;

use ker_proto::v1 as pb;
use rand::Rng;

use crate::table::StoredEpisode;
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
        Self { future_p: 0.8, ger_copies: 4, ger_radius: 0.05 }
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
    let d2: f32 = achieved.iter().zip(goal).map(|(a, g)| (a - g) * (a - g)).sum();
    if d2.sqrt() > task.distance_threshold { -1.0 } else { 0.0 }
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

/// The HER goal of transition `t`: with probability `future_p` the achieved goal at a step
/// t' uniform in t+1 ..= T, else the episode's own goal.
fn her_goal<'a>(ep: &'a StoredEpisode, t: usize, future_p: f64, rng: &mut impl Rng) -> (&'a [f32], bool) {
    if rng.random::<f64>() < future_p {
        let future = rng.random_range(t + 1..=ep.data.steps());
        (ep.data.achieved_goal(future), true)
    } else {
        (&ep.data.desired_goal, false)
    }
}

/// Builds the wire batch for the drawn `(episode, step)` pairs.
pub fn build_batch(
    task: &Task,
    config: &SamplerConfig,
    drawn: &[(Arc<StoredEpisode>, usize)],
    rng: &mut impl Rng,
) -> pb::Batch {
    let b = drawn.len();
    let d = task.obs_dim;
    let copies = config.goal_copies(task);
    let mut batch = pb::Batch {
        env_id: task.env_id.to_owned(),
        size: b as u32,
        goal_copies: copies as u32,
        obs_dim: d as u32,
        goal_dim: GOAL_DIM as u32,
        action_dim: ACTION_DIM as u32,
        observations: Vec::with_capacity(b * d),
        next_observations: Vec::with_capacity(b * d),
        next_achieved_goals: Vec::with_capacity(b * GOAL_DIM),
        actions: Vec::with_capacity(b * ACTION_DIM),
        goals: vec![0.0; copies * b * GOAL_DIM],
        rewards: vec![0.0; copies * b],
        her_relabelled: Vec::with_capacity(b),
    };
    for (i, (ep, t)) in drawn.iter().enumerate() {
        let t = *t;
        let data = &ep.data;
        batch.observations.extend_from_slice(&data.observations[t * d..(t + 1) * d]);
        batch.next_observations.extend_from_slice(&data.observations[(t + 1) * d..(t + 2) * d]);
        let next_ag = data.achieved_goal(t + 1);
        batch.next_achieved_goals.extend_from_slice(next_ag);
        batch.actions.extend_from_slice(&data.actions[t * ACTION_DIM..(t + 1) * ACTION_DIM]);
        let (goal, relabelled) = her_goal(ep, t, config.future_p, rng);
        batch.her_relabelled.push(relabelled);
        for c in 0..copies {
            let row = c * b + i;
            let out = &mut batch.goals[row * GOAL_DIM..(row + 1) * GOAL_DIM];
            out.copy_from_slice(goal);
            if c > 0 {
                jitter(task, config.ger_radius, out, rng);
            }
            batch.rewards[row] = reward(task, next_ag, out);
        }
    }
    batch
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
