//! Properties over random and adversarial episodes: validation either refuses an episode
//! naming a field or accepts it, and whatever it accepts goes through KER augmentation, the
//! table and the HER + GER sampler without a panic, with every stored and sampled value
//! finite and every shape as the task says.

use std::sync::Arc;

use ker_proto::v1 as pb;
use proptest::prelude::*;
use rand::SeedableRng;
use rand::rngs::SmallRng;
use replay::episode::validate;
use replay::kaleidoscope::{KerConfig, augment};
use replay::sampler::{SamplerConfig, build_batch};
use replay::table::{EpisodeIds, Table};
use replay::task::{ACTION_DIM, GOAL_DIM, TASKS};

const MAX_STEPS: usize = 12;

/// A float a hostile or broken actor might send: plausible positions, extremes, specials.
fn value() -> impl Strategy<Value = f32> {
    prop_oneof![
        6 => -2.0f32..2.0,
        1 => Just(f32::MAX),
        1 => Just(f32::MIN),
        1 => Just(f32::MIN_POSITIVE),
        1 => Just(-0.0f32),
        1 => prop::num::f32::ANY,
    ]
}

/// Arrays of the right length for `steps` (most of the time) or off by a few.
fn sized(len: usize) -> impl Strategy<Value = Vec<f32>> {
    prop_oneof![
        8 => prop::collection::vec(value(), len..=len),
        1 => prop::collection::vec(value(), len.saturating_sub(3)..=len + 3),
    ]
}

fn episode() -> impl Strategy<Value = pb::Episode> {
    (0..TASKS.len() + 1, 0..=MAX_STEPS + 2, any::<bool>()).prop_flat_map(|(task, steps, eval)| {
        let (env_id, obs_dim) = TASKS.get(task).map_or(("FetchNope-v9".to_owned(), 25), |t| (t.env_id.to_owned(), t.obs_dim));
        (
            sized((steps + 1) * obs_dim),
            sized((steps + 1) * GOAL_DIM),
            sized(GOAL_DIM),
            sized(steps * ACTION_DIM),
            prop::collection::vec(any::<bool>(), steps..=steps),
        )
            .prop_map(move |(observations, achieved_goals, desired_goal, actions, successes)| pb::Episode {
                env_id: env_id.clone(),
                observations,
                achieved_goals,
                desired_goal,
                actions,
                successes,
                eval,
                ..Default::default()
            })
    })
}

fn all_finite(values: &[f32]) -> bool {
    values.iter().all(|v| v.is_finite())
}

fn floats(bytes: &[u8]) -> Vec<f32> {
    bytes.chunks_exact(4).map(|c| f32::from_le_bytes(c.try_into().unwrap())).collect()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 1000, ..ProptestConfig::default() })]

    #[test]
    fn accepted_episodes_augment_store_and_sample_cleanly(episodes in prop::collection::vec(episode(), 1..6), seed in any::<u64>()) {
        let mut rng = SmallRng::seed_from_u64(seed);
        let ids = Arc::new(EpisodeIds::default());
        let mut tables: Vec<Option<Table>> = TASKS.iter().map(|_| None).collect();
        for ep in episodes {
            let valid = match validate(ep, MAX_STEPS) {
                Ok(v) => v,
                Err(e) => {
                    let message = e.to_string();
                    prop_assert!(message.contains(':'), "a refusal names the field: {message}");
                    continue;
                }
            };
            let task = valid.task;
            let augmented = augment(task, &KerConfig::default(), &valid.data, &mut rng);
            prop_assert_eq!(augmented.copies.len() + augmented.rejected, KerConfig::default().trajectories() - 1);
            for copy in &augmented.copies {
                prop_assert_eq!(copy.data.steps(), valid.data.steps());
                prop_assert_eq!(copy.data.observations.len(), valid.data.observations.len());
                prop_assert!(all_finite(&copy.data.observations) && all_finite(&copy.data.achieved_goals)
                    && all_finite(&copy.data.desired_goal) && all_finite(&copy.data.actions),
                    "a KER copy of a finite episode is finite ({:?})", copy.transform);
            }
            let slot = TASKS.iter().position(|t| t.env_id == task.env_id).unwrap();
            let table = tables[slot].get_or_insert_with(|| Table::new(2_000, task.obs_dim, MAX_STEPS, ids.clone()));
            table.insert(valid.data, augmented.copies);
            let batch = build_batch(task, &SamplerConfig::default(), table, 32, &mut rng).expect("a table with an episode samples");
            let rows = (batch.goal_copies * batch.size) as usize;
            prop_assert_eq!(floats(&batch.observations).len(), 32 * task.obs_dim);
            prop_assert_eq!(floats(&batch.goals).len(), rows * GOAL_DIM);
            let rewards = floats(&batch.rewards);
            prop_assert_eq!(rewards.len(), rows);
            prop_assert!(rewards.iter().all(|&r| r == 0.0 || r == -1.0), "rewards are 0 or -1");
            prop_assert!(all_finite(&floats(&batch.goals)), "GER goals of finite goals are finite");
        }
    }
}
