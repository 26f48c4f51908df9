//! Episodes as the server keeps them, and the validation that turns a wire `Episode` into
//! one or says which field is wrong.

use ker_proto::v1 as pb;

use crate::error::EpisodeError;
use crate::task::{self, ACTION_DIM, GOAL_DIM, Task};

/// One trajectory of `steps` transitions, arrays row-major (structure of arrays).
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeData {
    /// (steps + 1) × obs_dim.
    pub observations: Vec<f32>,
    /// (steps + 1) × 3.
    pub achieved_goals: Vec<f32>,
    pub desired_goal: [f32; GOAL_DIM],
    /// steps × 4.
    pub actions: Vec<f32>,
    /// steps: the env's success flag after each step.
    pub successes: Vec<bool>,
}

impl EpisodeData {
    pub fn steps(&self) -> usize {
        self.successes.len()
    }

    pub fn achieved_goal(&self, t: usize) -> &[f32] {
        &self.achieved_goals[t * GOAL_DIM..(t + 1) * GOAL_DIM]
    }

    pub fn into_proto(self, env_id: &str) -> pb::Episode {
        pb::Episode {
            env_id: env_id.to_owned(),
            observations: self.observations,
            achieved_goals: self.achieved_goals,
            desired_goal: self.desired_goal.to_vec(),
            actions: self.actions,
            successes: self.successes,
            ..Default::default()
        }
    }
}

/// A real episode that passed validation, with who sent it.
#[derive(Debug, Clone)]
pub struct ValidEpisode {
    pub task: &'static Task,
    pub data: EpisodeData,
    pub actor_id: String,
    pub policy_version: u64,
    pub eval: bool,
}

/// No Fetch quantity (metres, metres per step, radians, actions in [-1, 1]) comes near this;
/// a larger value is a broken actor, and its KER reflection could overflow f32 to infinity.
pub const MAX_ABS_VALUE: f32 = 1e6;

/// Checks every field of a wire episode against the task table; takes the arrays without
/// copying them.
pub fn validate(ep: pb::Episode, max_steps: usize) -> Result<ValidEpisode, EpisodeError> {
    let task = task::find(&ep.env_id).ok_or_else(|| EpisodeError::UnknownEnv {
        env_id: ep.env_id.clone(),
        known: task::known_ids(),
    })?;
    if ep.actions.is_empty() {
        return Err(EpisodeError::Empty);
    }
    let steps = ep.actions.len() / ACTION_DIM;
    check_len("actions", ep.actions.len(), steps * ACTION_DIM, "T x 4")?;
    if steps > max_steps {
        return Err(EpisodeError::TooLong { steps, max: max_steps });
    }
    check_len("successes", ep.successes.len(), steps, "T")?;
    check_len("observations", ep.observations.len(), (steps + 1) * task.obs_dim, "(T+1) x obs_dim")?;
    check_len("achieved_goals", ep.achieved_goals.len(), (steps + 1) * GOAL_DIM, "(T+1) x 3")?;
    check_len("desired_goal", ep.desired_goal.len(), GOAL_DIM, "3")?;
    for (field, values) in [
        ("observations", &ep.observations),
        ("achieved_goals", &ep.achieved_goals),
        ("desired_goal", &ep.desired_goal),
        ("actions", &ep.actions),
    ] {
        if let Some(index) = values.iter().position(|v| !v.is_finite()) {
            return Err(EpisodeError::NonFinite { field, index, value: values[index] });
        }
        if let Some(index) = values.iter().position(|v| v.abs() > MAX_ABS_VALUE) {
            return Err(EpisodeError::TooLarge { field, index, value: values[index], max: MAX_ABS_VALUE });
        }
    }
    let mut desired_goal = [0.0; GOAL_DIM];
    desired_goal.copy_from_slice(&ep.desired_goal);
    Ok(ValidEpisode {
        task,
        data: EpisodeData {
            observations: ep.observations,
            achieved_goals: ep.achieved_goals,
            desired_goal,
            actions: ep.actions,
            successes: ep.successes,
        },
        actor_id: ep.actor_id,
        policy_version: ep.policy_version,
        eval: ep.eval,
    })
}

fn check_len(field: &'static str, actual: usize, expected: usize, shape: &'static str) -> Result<(), EpisodeError> {
    if actual == expected {
        Ok(())
    } else {
        Err(EpisodeError::Shape { field, actual, expected, shape })
    }
}
