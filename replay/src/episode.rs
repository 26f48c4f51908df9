//! Episodes as the server keeps them, and the validation that turns a wire `Episode` into
//! one or says which field is wrong.

use ker_proto::floats::{from_bytes, to_bytes};
use ker_proto::v1 as pb;

use crate::error::EpisodeError;
use crate::task::{Task, TaskTable};

/// One trajectory of `steps` transitions, arrays row-major (structure of arrays).
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeData {
    /// (steps + 1) × obs_dim.
    pub observations: Vec<f32>,
    /// (steps + 1) × goal_dim.
    pub achieved_goals: Vec<f32>,
    /// goal_dim.
    pub desired_goal: Vec<f32>,
    /// steps × action_dim.
    pub actions: Vec<f32>,
    /// steps: the env's success flag after each step.
    pub successes: Vec<bool>,
}

impl EpisodeData {
    pub fn steps(&self) -> usize {
        self.successes.len()
    }

    pub fn achieved_goal(&self, t: usize) -> &[f32] {
        let g = self.desired_goal.len();
        &self.achieved_goals[t * g..(t + 1) * g]
    }

    pub fn into_proto(self, env_id: &str) -> pb::Episode {
        pb::Episode {
            env_id: env_id.to_owned(),
            observations: to_bytes(self.observations),
            achieved_goals: to_bytes(self.achieved_goals),
            desired_goal: to_bytes(self.desired_goal),
            actions: to_bytes(self.actions),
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

/// No physical quantity of a goal task (metres, metres per step, radians, actions in
/// [-1, 1]) comes near this; a larger value is a broken actor, and its KER reflection could
/// overflow f32 to infinity.
pub const MAX_ABS_VALUE: f32 = 1e6;

/// Longest actor id taken: ids are kept per actor in the stats and are Prometheus labels.
pub const MAX_ACTOR_ID_BYTES: usize = 128;

/// Checks every field of a wire episode against the task table; the float arrays are
/// copied once, out of the message's bytes.
pub fn validate(
    ep: pb::Episode,
    tasks: &'static TaskTable,
    max_steps: usize,
) -> Result<ValidEpisode, EpisodeError> {
    let task = tasks
        .find(&ep.env_id)
        .ok_or_else(|| EpisodeError::UnknownEnv {
            env_id: ep.env_id.clone(),
            known: tasks.known_ids(),
        })?;
    if ep.actor_id.len() > MAX_ACTOR_ID_BYTES {
        return Err(EpisodeError::ActorIdTooLong {
            bytes: ep.actor_id.len(),
            max: MAX_ACTOR_ID_BYTES,
        });
    }
    let (goal_dim, action_dim) = (task.goal_dim, task.action_dim);
    let actions = from_bytes("actions", &ep.actions)?;
    if actions.is_empty() {
        return Err(EpisodeError::Empty);
    }
    let steps = actions.len() / action_dim;
    check_len(
        "actions",
        actions.len(),
        steps * action_dim,
        "T x action_dim",
    )?;
    if steps > max_steps {
        return Err(EpisodeError::TooLong {
            steps,
            max: max_steps,
        });
    }
    check_len("successes", ep.successes.len(), steps, "T")?;
    let observations = from_bytes("observations", &ep.observations)?;
    check_len(
        "observations",
        observations.len(),
        (steps + 1) * task.obs_dim,
        "(T+1) x obs_dim",
    )?;
    let achieved_goals = from_bytes("achieved_goals", &ep.achieved_goals)?;
    check_len(
        "achieved_goals",
        achieved_goals.len(),
        (steps + 1) * goal_dim,
        "(T+1) x goal_dim",
    )?;
    let desired_goal = from_bytes("desired_goal", &ep.desired_goal)?;
    check_len("desired_goal", desired_goal.len(), goal_dim, "goal_dim")?;
    for (field, values) in [
        ("observations", &observations),
        ("achieved_goals", &achieved_goals),
        ("desired_goal", &desired_goal),
        ("actions", &actions),
    ] {
        check_values(field, values)?;
    }
    Ok(ValidEpisode {
        task,
        data: EpisodeData {
            observations,
            achieved_goals,
            desired_goal,
            actions,
            successes: ep.successes,
        },
        actor_id: ep.actor_id,
        policy_version: ep.policy_version,
        eval: ep.eval,
    })
}

/// Refuses a NaN, an infinity or a value beyond [`MAX_ABS_VALUE`], naming the first one.
fn check_values(field: &'static str, values: &[f32]) -> Result<(), EpisodeError> {
    // One branch-free pass (NaN fails `<=`), which the compiler vectorises; the slow search
    // for the culprit runs only on the episodes it refuses.
    if values
        .iter()
        .fold(true, |ok, v| ok & (v.abs() <= MAX_ABS_VALUE))
    {
        return Ok(());
    }
    let index = values
        .iter()
        .position(|v| v.is_nan() || v.abs() > MAX_ABS_VALUE)
        .expect("the fold found one");
    let value = values[index];
    Err(if value.is_finite() {
        EpisodeError::TooLarge {
            field,
            index,
            value,
            max: MAX_ABS_VALUE,
        }
    } else {
        EpisodeError::NonFinite {
            field,
            index,
            value,
        }
    })
}

fn check_len(
    field: &'static str,
    actual: usize,
    expected: usize,
    shape: &'static str,
) -> Result<(), EpisodeError> {
    if actual == expected {
        Ok(())
    } else {
        Err(EpisodeError::Shape {
            field,
            actual,
            expected,
            shape,
        })
    }
}
