//! A replay batch expanded into training rows: row (c, i) is transition i with goal copy c
//! (the HER goal for c = 0, GER goals after), as `proto/ker/v1/replay.proto` lays it out.

use ker_proto::floats::{FloatsError, from_bytes};
use ker_proto::v1 as pb;
use serde::{Deserialize, Serialize};

/// Sizes of the task, taken from the first batch.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Dims {
    pub obs: usize,
    pub goal: usize,
    pub action: usize,
}

#[derive(Debug, Clone, PartialEq)]
pub struct TrainBatch {
    pub rows: usize,
    /// The task's sizes as this batch states them: every batch of a run must agree with the
    /// first, whose sizes the networks were built for.
    pub dims: Dims,
    pub observations: Vec<f32>,
    pub next_observations: Vec<f32>,
    pub goals: Vec<f32>,
    pub actions: Vec<f32>,
    pub rewards: Vec<f32>,
    /// The task pays 0/1 rather than −1/0: the critic's targets are clipped to
    /// [0, clip_return] rather than [−clip_return, 0].
    pub positive_rewards: bool,
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum BatchError {
    #[error(transparent)]
    Floats(#[from] FloatsError),
    #[error("{field} is 0: a batch needs at least one row and every size positive")]
    Zero { field: &'static str },
    #[error("{field}: {actual} floats, expected {expected}")]
    Shape {
        field: &'static str,
        actual: usize,
        expected: usize,
    },
}

impl TrainBatch {
    pub fn from_proto(b: &pb::Batch) -> Result<Self, BatchError> {
        let (n, copies) = (b.size as usize, b.goal_copies as usize);
        let (d, g, a) = (
            b.obs_dim as usize,
            b.goal_dim as usize,
            b.action_dim as usize,
        );
        for (field, value) in [
            ("size", n),
            ("goal_copies", copies),
            ("obs_dim", d),
            ("goal_dim", g),
            ("action_dim", a),
        ] {
            if value == 0 {
                return Err(BatchError::Zero { field });
            }
        }
        let read =
            |field: &'static str, bytes: &[u8], expected: usize| -> Result<Vec<f32>, BatchError> {
                let v = from_bytes(field, bytes)?;
                if v.len() != expected {
                    return Err(BatchError::Shape {
                        field,
                        actual: v.len(),
                        expected,
                    });
                }
                Ok(v)
            };
        let obs = read("observations", &b.observations, n * d)?;
        let next = read("next_observations", &b.next_observations, n * d)?;
        let actions = read("actions", &b.actions, n * a)?;
        let goals = read("goals", &b.goals, copies * n * g)?;
        let rewards = read("rewards", &b.rewards, copies * n)?;
        let repeat = |v: Vec<f32>| if copies == 1 { v } else { v.repeat(copies) };
        Ok(Self {
            rows: copies * n,
            dims: Dims {
                obs: d,
                goal: g,
                action: a,
            },
            observations: repeat(obs),
            next_observations: repeat(next),
            goals,
            actions: repeat(actions),
            rewards,
            positive_rewards: b.reward_convention() == pb::RewardConvention::ZeroOne,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ker_proto::floats::to_bytes;

    #[test]
    fn goal_copies_repeat_the_transitions() {
        let b = pb::Batch {
            size: 2,
            goal_copies: 2,
            obs_dim: 1,
            goal_dim: 1,
            action_dim: 1,
            observations: to_bytes(vec![1.0, 2.0]),
            next_observations: to_bytes(vec![3.0, 4.0]),
            actions: to_bytes(vec![5.0, 6.0]),
            goals: to_bytes(vec![7.0, 8.0, 9.0, 10.0]),
            rewards: to_bytes(vec![0.0, -1.0, -1.0, 0.0]),
            ..Default::default()
        };
        let t = TrainBatch::from_proto(&b).unwrap();
        assert_eq!(t.rows, 4);
        assert_eq!(t.observations, vec![1.0, 2.0, 1.0, 2.0]);
        assert_eq!(t.goals, vec![7.0, 8.0, 9.0, 10.0]);
        assert_eq!(
            t.dims,
            Dims {
                obs: 1,
                goal: 1,
                action: 1
            }
        );
        let bad = pb::Batch {
            rewards: to_bytes(vec![0.0]),
            ..b.clone()
        };
        assert_eq!(
            TrainBatch::from_proto(&bad),
            Err(BatchError::Shape {
                field: "rewards",
                actual: 1,
                expected: 4
            })
        );
        let empty = pb::Batch {
            goal_copies: 0,
            ..b.clone()
        };
        assert_eq!(
            TrainBatch::from_proto(&empty),
            Err(BatchError::Zero {
                field: "goal_copies"
            })
        );
    }
}
