//! Fetch-shaped synthetic episodes: consistent layouts and goals without MuJoCo, for tests,
//! benchmarks and load scripts of the replay server.

use ker_proto::floats::to_bytes;
use ker_proto::v1 as pb;
use rand::Rng;

use crate::task::{GOAL_DIM, SlotKind, Task};

/// An episode of `steps` random steps on `task`: the gripper drifts, the object (for
/// object tasks) is pushed along with it when close, everything stays over the table's
/// middle, and success flags follow the goal. The two finger joints differ (the right one
/// is always 0.015 further open), so that a mirror's swap of them shows.
pub fn episode(task: &Task, steps: usize, rng: &mut impl Rng) -> pb::Episode {
    build(task, steps, false, rng)
}

/// As [`episode`], but the object (for object tasks) moves with the gripper at every step,
/// as if carried, so the achieved goal differs from one step to the next on every task
/// (Reach's is the gripper, which always moves).
pub fn carried_episode(task: &Task, steps: usize, rng: &mut impl Rng) -> pb::Episode {
    build(task, steps, true, rng)
}

fn build(task: &Task, steps: usize, carried: bool, rng: &mut impl Rng) -> pb::Episode {
    let ws = task.workspace;
    let mid = |(lo, hi): (f64, f64), r: &mut dyn FnMut() -> f64| lo + (hi - lo) * (0.3 + 0.4 * r());
    let mut u = || rng.random::<f64>();
    let mut grip = [mid(ws.x, &mut u), mid(ws.y, &mut u), 0.5];
    let mut object = [mid(ws.x, &mut u), mid(ws.y, &mut u), 0.425];
    let goal = [mid(ws.x, &mut u) as f32, mid(ws.y, &mut u) as f32, 0.425];
    let has_object = task.layout.iter().any(|s| s.kind == SlotKind::Orientation);
    let (mut observations, mut achieved_goals, mut actions) = (vec![], vec![], vec![]);
    let mut successes = vec![];
    for t in 0..=steps {
        let action: [f64; 4] = [0; 4].map(|_| u() * 2.0 - 1.0);
        let velp = [action[0] * 0.01, action[1] * 0.01, action[2] * 0.005];
        let mut obs = vec![0f32; task.obs_dim];
        for slot in task.layout {
            let s = slot.start;
            let values: Vec<f64> = match (slot.kind, s) {
                (SlotKind::Point, 0) => grip.to_vec(),
                (SlotKind::Point, _) => object.to_vec(),
                (SlotKind::Vector, 6) => (0..3).map(|k| object[k] - grip[k]).collect(),
                (SlotKind::Vector, _) => velp.to_vec(),
                (SlotKind::Orientation, _) => vec![0.01 * u(), 0.01 * u(), 3.0 * u() - 1.5],
                (SlotKind::Pseudovector, _) => vec![0.01 * u(), 0.01 * u(), 0.05 * u()],
                (SlotKind::FingerPair, _) => {
                    let left = 0.02 + 0.01 * u();
                    vec![left, left + 0.015]
                }
            };
            for (o, v) in obs[s..s + slot.width()].iter_mut().zip(values) {
                *o = v as f32;
            }
        }
        observations.extend(obs);
        let achieved = if has_object { object } else { grip };
        achieved_goals.extend(achieved.map(|v| v as f32));
        if t > 0 {
            let d: f32 = (0..GOAL_DIM)
                .map(|k| (achieved[k] as f32 - goal[k]).powi(2))
                .sum::<f32>()
                .sqrt();
            successes.push(d <= task.distance_threshold);
        }
        if t < steps {
            actions.extend(action.map(|v| v as f32));
            for k in 0..3 {
                grip[k] += velp[k];
            }
            let close = (0..2).map(|k| (object[k] - grip[k]).powi(2)).sum::<f64>() < 0.0025;
            if has_object && (carried || close) {
                object[0] += velp[0];
                object[1] += velp[1];
            }
        }
    }
    pb::Episode {
        env_id: task.env_id.to_owned(),
        observations: to_bytes(observations),
        achieved_goals: to_bytes(achieved_goals),
        desired_goal: to_bytes(goal.to_vec()),
        actions: to_bytes(actions),
        successes,
        actor_id: "synthetic".into(),
        ..Default::default()
    }
}
