//! Synthetic episodes without a simulator, for tests, benchmarks and load scripts of the
//! replay server: Fetch-shaped ones with consistent layouts and goals for tasks with a
//! symmetry, and random walks in goal space for the rest.

use ker_proto::floats::to_bytes;
use ker_proto::v1 as pb;
use rand::{Rng, SeedableRng};

use crate::kaleidoscope::KerConfig;
use crate::rate_limiter::RateLimiterConfig;
use crate::server::ReplayConfig;
use crate::task::{SlotKind, Symmetry, Task};

/// The server the benchmarks measure: the defaults, except that nothing ever waits (the
/// rate limiter off: `samples_per_insert` 0, `min_size` 1), every synthetic KER copy is
/// kept (the workspace check off) and the seed is fixed (1).
pub fn bench_config() -> ReplayConfig {
    ReplayConfig {
        ker: KerConfig {
            workspace_check: false,
            ..KerConfig::default()
        },
        rate_limit: RateLimiterConfig::off(),
        seed: Some(1),
        ..Default::default()
    }
}

/// An episode of `steps` random steps on `task`: the gripper drifts, the object (for
/// object tasks) is pushed along with it when close, everything stays over the table's
/// middle, and success flags follow the goal. The two finger joints differ (the right one
/// is always 0.015 further open), so that a mirror's swap of them shows.
pub fn episode(task: &Task, steps: usize, rng: &mut impl Rng) -> pb::Episode {
    build(task, steps, false, rng)
}

/// Eight FetchPush episodes of 50 steps tagged `actor_id`, drawn from `seed`: what a load
/// script's synthetic actor cycles through (setting each one's sequence number).
pub fn actor_pool(actor_id: &str, seed: u64) -> Vec<pb::Episode> {
    let push = crate::task::TaskTable::builtin()
        .find("FetchPush-v4")
        .expect("FetchPush-v4 is built in");
    let mut rng = rand::rngs::SmallRng::seed_from_u64(seed);
    (0..8)
        .map(|_| pb::Episode {
            actor_id: actor_id.to_owned(),
            ..episode(push, 50, &mut rng)
        })
        .collect()
}

/// As [`episode`], but the object (for object tasks) moves with the gripper at every step,
/// as if carried, so the achieved goal differs from one step to the next on every task
/// (Reach's is the gripper, which always moves).
pub fn carried_episode(task: &Task, steps: usize, rng: &mut impl Rng) -> pb::Episode {
    build(task, steps, true, rng)
}

fn build(task: &Task, steps: usize, carried: bool, rng: &mut impl Rng) -> pb::Episode {
    let Some(symmetry) = &task.ker else {
        return walk(task, steps, rng);
    };
    fetch(task, symmetry, steps, carried, rng)
}

/// A task without a symmetry: the achieved goal (the first goal_dim floats of the
/// observation, the rest noise) walks from the origin by steps of the action's size.
fn walk(task: &Task, steps: usize, rng: &mut impl Rng) -> pb::Episode {
    let (d, g, a) = (task.obs_dim, task.goal_dim, task.action_dim);
    let goal: Vec<f32> = (0..g).map(|_| rng.random::<f32>() - 0.5).collect();
    let mut at = vec![0f32; g];
    let (mut observations, mut achieved_goals, mut actions) = (vec![], vec![], vec![]);
    let mut successes = vec![];
    for t in 0..=steps {
        observations.extend((0..d).map(|k| if k < g { at[k] } else { rng.random() }));
        achieved_goals.extend_from_slice(&at);
        if t > 0 {
            successes.push(distance(&at, &goal) <= task.distance_threshold);
        }
        if t < steps {
            let action: Vec<f32> = (0..a).map(|_| rng.random::<f32>() * 2.0 - 1.0).collect();
            for (k, x) in at.iter_mut().enumerate() {
                *x += 0.05 * action[k % a];
            }
            actions.extend(action);
        }
    }
    message(task, observations, achieved_goals, goal, actions, successes)
}

fn distance(a: &[f32], b: &[f32]) -> f32 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).powi(2))
        .sum::<f32>()
        .sqrt()
}

fn message(
    task: &Task,
    observations: Vec<f32>,
    achieved_goals: Vec<f32>,
    goal: Vec<f32>,
    actions: Vec<f32>,
    successes: Vec<bool>,
) -> pb::Episode {
    pb::Episode {
        env_id: task.env_id.clone(),
        observations: to_bytes(observations),
        achieved_goals: to_bytes(achieved_goals),
        desired_goal: to_bytes(goal),
        actions: to_bytes(actions),
        successes,
        actor_id: "synthetic".into(),
        ..Default::default()
    }
}

fn fetch(
    task: &Task,
    symmetry: &Symmetry,
    steps: usize,
    carried: bool,
    rng: &mut impl Rng,
) -> pb::Episode {
    let ws = symmetry.workspace;
    let mid = |(lo, hi): (f64, f64), r: &mut dyn FnMut() -> f64| lo + (hi - lo) * (0.3 + 0.4 * r());
    let mut u = || rng.random::<f64>();
    let mut grip = [mid(ws.x, &mut u), mid(ws.y, &mut u), 0.5];
    let mut object = [mid(ws.x, &mut u), mid(ws.y, &mut u), 0.425];
    let goal = [mid(ws.x, &mut u) as f32, mid(ws.y, &mut u) as f32, 0.425];
    let has_object = symmetry
        .layout
        .iter()
        .any(|s| s.kind == SlotKind::Orientation);
    let (mut observations, mut achieved_goals, mut actions) = (vec![], vec![], vec![]);
    let mut successes = vec![];
    for t in 0..=steps {
        let action: [f64; 4] = [0; 4].map(|_| u() * 2.0 - 1.0);
        let velp = [action[0] * 0.01, action[1] * 0.01, action[2] * 0.005];
        let mut obs = vec![0f32; task.obs_dim];
        for slot in &symmetry.layout {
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
                (SlotKind::Scalar, _) => vec![u()],
            };
            for (o, v) in obs[s..s + slot.width()].iter_mut().zip(values) {
                *o = v as f32;
            }
        }
        observations.extend(obs);
        let achieved = if has_object { object } else { grip };
        achieved_goals.extend(achieved.map(|v| v as f32));
        if t > 0 {
            let here = achieved.map(|v| v as f32);
            successes.push(distance(&here, &goal) <= task.distance_threshold);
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
    message(
        task,
        observations,
        achieved_goals,
        goal.to_vec(),
        actions,
        successes,
    )
}
