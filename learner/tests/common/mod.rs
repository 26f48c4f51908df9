//! What the learner's test files share: random batches of a small task, and the fixed
//! batches and comparisons of the tests against the numpy and PyTorch references.

// Each test file uses its own part of this module.
#![allow(dead_code)]

use std::path::PathBuf;

use learner::batch::{Dims, TrainBatch};
use learner::networks::LayerParams;
use rand::Rng;
use rand::rngs::SmallRng;

pub const DIMS: Dims = Dims {
    obs: 10,
    goal: 3,
    action: 4,
};

/// A batch where reaching is rewarded exactly when the goal is close to the first three
/// observation values.
pub fn batch(rng: &mut SmallRng, n: usize) -> TrainBatch {
    let mut f = |k: usize, scale: f32| {
        (0..k)
            .map(|_| (rng.random::<f32>() * 2.0 - 1.0) * scale)
            .collect::<Vec<f32>>()
    };
    let observations = f(n * DIMS.obs, 1.0);
    let goals = f(n * DIMS.goal, 1.0);
    let actions = f(n * DIMS.action, 1.0);
    let next_observations = f(n * DIMS.obs, 1.0);
    let rewards = (0..n)
        .map(|i| {
            let d: f32 = (0..3)
                .map(|k| (next_observations[i * DIMS.obs + k] - goals[i * 3 + k]).powi(2))
                .sum();
            if d.sqrt() < 0.5 { 0.0 } else { -1.0 }
        })
        .collect();
    TrainBatch {
        rows: n,
        dims: DIMS,
        observations,
        next_observations,
        goals,
        actions,
        rewards,
        positive_rewards: false,
    }
}

/// A network of a reference: (weight [inputs, outputs] row-major, bias) per layer.
pub type Net = &'static [(&'static [f64], &'static [f64])];
/// Observations, goals, actions, next observations and rewards of 4 transitions.
pub type RefBatch = [&'static [f64]; 5];

/// The references' two batches (printed by learner/tests/ddpg_reference.py).
pub const BATCH_1: RefBatch = [
    &[0.1, 0.5, 0.3, -0.2, -0.4, 0.1, 0.2, 0.6],
    &[0.5, -0.3, 0.2, 0.0],
    &[0.3, -0.6, -0.9, 0.2, 0.5, 0.5, 0.0, -0.1],
    &[0.2, 0.4, 0.1, -0.1, -0.5, 0.3, 0.4, 0.5],
    &[-1.0, 0.0, -1.0, -1.0],
];
pub const BATCH_2: RefBatch = [
    &[-0.2, 0.3, 0.5, 0.1, 0.0, -0.4, 0.3, 0.2],
    &[0.1, 0.4, -0.2, 0.3],
    &[-0.5, 0.4, 0.2, 0.8, -0.1, -0.7, 0.6, 0.0],
    &[-0.1, 0.2, 0.6, 0.0, 0.1, -0.5, 0.2, 0.4],
    &[0.0, -1.0, -1.0, 0.0],
];

/// The references' task sizes: 2 observation, 1 goal and 2 action values.
pub const REFERENCE_DIMS: Dims = Dims {
    obs: 2,
    goal: 1,
    action: 2,
};

pub fn reference_batch(b: &RefBatch) -> TrainBatch {
    let f = |i: usize| b[i].iter().map(|&v| v as f32).collect::<Vec<f32>>();
    TrainBatch {
        rows: b[4].len(),
        dims: REFERENCE_DIMS,
        observations: f(0),
        goals: f(1),
        actions: f(2),
        next_observations: f(3),
        rewards: f(4),
        positive_rewards: false,
    }
}

pub fn assert_close(got: f32, expect: f64, update: usize, name: &str) {
    assert!(
        (got as f64 - expect).abs() <= 1e-5 * expect.abs().max(1.0),
        "update {update}: {name} {got} where the reference has {expect}",
    );
}

pub fn assert_net(got: &[LayerParams], expect: Net, what: &str) {
    assert_eq!(got.len(), expect.len(), "{what}: layers");
    for (layer, (p, (w, b))) in got.iter().zip(expect).enumerate() {
        for (kind, got, expect) in [("weight", &p.weight, w), ("bias", &p.bias, b)] {
            assert_eq!(got.len(), expect.len(), "{what}, layer {layer}: {kind}s");
            for (i, (&g, &e)) in got.iter().zip(expect.iter()).enumerate() {
                assert!(
                    (g as f64 - e).abs() <= 1e-6 * e.abs().max(1.0),
                    "{what}, layer {layer} {kind} {i}: {g} where the reference has {e}"
                );
            }
        }
    }
}

/// Writes `target/NAME`, where actor/tests/test_parity.py reads it: a policy, inputs and
/// the learner's actions for them.
pub fn write_parity_vector(name: &str, vector: &serde_json::Value) {
    let path = PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .parent()
        .unwrap()
        .join(name);
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    std::fs::write(&path, serde_json::to_vec(vector).unwrap()).unwrap();
}
