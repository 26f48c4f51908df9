//! Properties over random and adversarial episodes: validation either refuses an episode
//! naming a field or accepts it, and whatever it accepts goes through KER augmentation, the
//! table and the HER + GER sampler without a panic, with every stored and sampled value
//! finite and every shape as the task says.

use std::sync::Arc;

use ker_proto::floats::{edit, from_bytes, to_bytes};
use ker_proto::v1 as pb;
use proptest::prelude::*;
use proptest::strategy::ValueTree;
use prost::bytes::Bytes;
use rand::SeedableRng;
use rand::rngs::SmallRng;
use replay::episode::validate;
use replay::kaleidoscope::{KerConfig, augment};
use replay::sampler::{SamplerConfig, build_batch};
use replay::table::{EpisodeIds, Table};
use replay::task::{Task, TaskTable};

/// The built-in Fetch tasks and the point mazes of `replay/tasks/point-maze.toml` (no
/// symmetry, 2-wide goals and actions, 0/1 rewards), so that both paths are generated.
fn tasks() -> &'static TaskTable {
    static TABLE: std::sync::LazyLock<&'static TaskTable> = std::sync::LazyLock::new(|| {
        TaskTable::parse(
            &format!(
                "{}{}",
                TaskTable::builtin_toml(),
                include_str!("../tasks/point-maze.toml")
            ),
            "properties",
        )
        .expect("a good table")
        .leak()
    });
    *TABLE
}

fn task_list() -> Vec<&'static Task> {
    tasks().iter().collect()
}

const MAX_STEPS: usize = 12;

/// What a broken or hostile actor might do to an otherwise well-formed episode.
#[derive(Debug, Clone)]
enum Damage {
    None,
    /// Puts this value at this (wrapped) index of one of the four float arrays.
    Value {
        array: usize,
        index: usize,
        value: f32,
    },
    /// Adds or drops values at the end of one array.
    Resize {
        array: usize,
        by: i8,
    },
    /// Cuts 1 to 3 bytes off one array, so it is no whole number of floats.
    Ragged {
        array: usize,
        cut: usize,
    },
    /// Names a task the server does not know.
    UnknownEnv,
}

fn damage() -> impl Strategy<Value = Damage> {
    let special = prop_oneof![
        Just(f32::NAN),
        Just(f32::INFINITY),
        Just(f32::MAX),
        Just(f32::MIN),
        Just(1e6f32),
        Just(-1.000_001e6f32),
        Just(f32::MIN_POSITIVE),
        Just(-0.0f32),
        prop::num::f32::ANY,
    ];
    prop_oneof![
        6 => Just(Damage::None),
        3 => (0..4usize, any::<usize>(), special).prop_map(|(array, index, value)| Damage::Value { array, index, value }),
        1 => (0..4usize, -3i8..=3).prop_map(|(array, by)| Damage::Resize { array, by }),
        1 => (0..4usize, 1..=3usize).prop_map(|(array, cut)| Damage::Ragged { array, cut }),
        1 => Just(Damage::UnknownEnv),
    ]
}

fn array(e: &mut pb::Episode, i: usize) -> &mut Bytes {
    match i {
        0 => &mut e.observations,
        1 => &mut e.achieved_goals,
        2 => &mut e.desired_goal,
        _ => &mut e.actions,
    }
}

/// A well-formed episode of a random task with positions near the table, then damaged.
fn episode() -> impl Strategy<Value = pb::Episode> {
    (
        0..task_list().len(),
        1..=MAX_STEPS + 2,
        any::<bool>(),
        damage(),
    )
        .prop_flat_map(|(task, steps, eval, damage)| {
            let task = task_list()[task];
            let near = |n: usize| prop::collection::vec(-2.0f32..2.0, n..=n);
            (
                near((steps + 1) * task.obs_dim),
                near((steps + 1) * task.goal_dim),
                near(task.goal_dim),
                prop::collection::vec(
                    -1.0f32..1.0,
                    steps * task.action_dim..=steps * task.action_dim,
                ),
                prop::collection::vec(any::<bool>(), steps..=steps),
            )
                .prop_map(
                    move |(observations, achieved_goals, desired_goal, actions, successes)| {
                        let mut e = pb::Episode {
                            env_id: task.env_id.to_owned(),
                            observations: to_bytes(observations),
                            achieved_goals: to_bytes(achieved_goals),
                            desired_goal: to_bytes(desired_goal),
                            actions: to_bytes(actions),
                            successes,
                            eval,
                            ..Default::default()
                        };
                        match damage.clone() {
                            Damage::None => {}
                            Damage::Value {
                                array: a,
                                index,
                                value,
                            } => edit("damaged", array(&mut e, a), |v| {
                                let i = index % v.len();
                                v[i] = value;
                            })
                            .expect("whole floats"),
                            Damage::Resize { array: a, by } => {
                                edit("damaged", array(&mut e, a), |v| {
                                    let len = (v.len() as i64 + by as i64).max(0) as usize;
                                    v.resize(len, 0.5);
                                })
                                .expect("whole floats")
                            }
                            Damage::Ragged { array: a, cut } => {
                                let bytes = array(&mut e, a);
                                bytes.truncate(bytes.len().saturating_sub(cut));
                            }
                            Damage::UnknownEnv => e.env_id = "FetchNope-v9".into(),
                        }
                        e
                    },
                )
        })
}

fn all_finite(values: &[f32]) -> bool {
    values.iter().all(|v| v.is_finite())
}

fn floats(bytes: &[u8]) -> Vec<f32> {
    from_bytes("batch", bytes).unwrap()
}

#[test]
fn most_generated_episodes_are_accepted_so_the_pipeline_is_exercised() {
    let mut runner = proptest::test_runner::TestRunner::deterministic();
    let strategy = episode();
    let accepted = (0..400)
        .filter(|_| {
            validate(
                strategy.new_tree(&mut runner).unwrap().current(),
                tasks(),
                MAX_STEPS,
            )
            .is_ok()
        })
        .count();
    assert!(
        (150..=390).contains(&accepted),
        "{accepted} of 400 accepted: both paths must be common"
    );
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 1000, ..ProptestConfig::default() })]

    #[test]
    fn accepted_episodes_augment_store_and_sample_cleanly(episodes in prop::collection::vec(episode(), 1..6), seed in any::<u64>()) {
        let mut rng = SmallRng::seed_from_u64(seed);
        let ids = Arc::new(EpisodeIds::default());
        let mut tables: Vec<Option<Table>> = task_list().iter().map(|_| None).collect();
        for ep in episodes {
            let valid = match validate(ep, tasks(), MAX_STEPS) {
                Ok(v) => v,
                Err(e) => {
                    let message = e.to_string();
                    prop_assert!(message.contains(':'), "a refusal names the field: {message}");
                    continue;
                }
            };
            let task = valid.task;
            let augmented = augment(task.ker.as_ref(), &KerConfig::default(), &valid.data, &mut rng);
            let copies = if task.ker.is_some() { KerConfig::default().trajectories() - 1 } else { 0 };
            prop_assert_eq!(augmented.copies.len() + augmented.rejected, copies);
            for copy in &augmented.copies {
                prop_assert_eq!(copy.data.steps(), valid.data.steps());
                prop_assert_eq!(copy.data.observations.len(), valid.data.observations.len());
                prop_assert!(all_finite(&copy.data.observations) && all_finite(&copy.data.achieved_goals)
                    && all_finite(&copy.data.desired_goal) && all_finite(&copy.data.actions),
                    "a KER copy of a finite episode is finite ({:?})", copy.transform);
            }
            let slot = task_list().iter().position(|t| t.env_id == task.env_id).unwrap();
            let table = tables[slot].get_or_insert_with(|| Table::new(2_000, task, MAX_STEPS, ids.clone()));
            table.insert(valid.data, augmented.copies);
            let batch = build_batch(task, &SamplerConfig::default(), table, 32, &mut rng).expect("a table with an episode samples");
            let rows = (batch.goal_copies * batch.size) as usize;
            prop_assert_eq!(floats(&batch.observations).len(), 32 * task.obs_dim);
            prop_assert_eq!(floats(&batch.goals).len(), rows * task.goal_dim);
            prop_assert_eq!(floats(&batch.achieved_goals).len(), 32 * task.goal_dim);
            let rewards = floats(&batch.rewards);
            prop_assert_eq!(rewards.len(), rows);
            let (hit, miss) = (task.reward.reward(true), task.reward.reward(false));
            prop_assert!(rewards.iter().all(|&r| r == hit || r == miss), "rewards are {hit} or {miss}");
            prop_assert!(all_finite(&floats(&batch.goals)), "GER goals of finite goals are finite");
        }
    }
}
