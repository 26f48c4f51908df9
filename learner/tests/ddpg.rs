//! The training step learns, checkpoints restore exactly, and the policy the actors get
//! computes what burn computes (the numpy side of that check is actor/tests/test_parity.py).

use std::path::PathBuf;

use burn::prelude::Device;
use ker_proto::floats::to_bytes;
use ker_proto::v1 as pb;
use learner::batch::TrainBatch;
use learner::checkpoint::{self, Checkpoint};
use learner::config::DdpgConfig;
use learner::ddpg::{Ddpg, Dims};
use learner::networks::Mlp;
use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};

const DIMS: Dims = Dims {
    obs: 10,
    goal: 3,
    action: 4,
};

/// A batch where reaching is rewarded exactly when the goal is close to the first three
/// observation values.
fn batch(rng: &mut SmallRng, n: usize) -> TrainBatch {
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
        observations,
        next_observations,
        goals,
        actions,
        rewards,
    }
}

fn small() -> DdpgConfig {
    DdpgConfig {
        hidden: 32,
        layers: 2,
        target_every: 5,
        ..DdpgConfig::default()
    }
}

/// A small learner after `updates` updates on random batches, and the batches' generator.
fn trained(seed: u64, updates: usize) -> (Ddpg, SmallRng) {
    let mut rng = SmallRng::seed_from_u64(seed);
    let mut d = Ddpg::new(small(), DIMS, &Device::flex());
    for _ in 0..updates {
        d.update(&batch(&mut rng, 64));
    }
    (d, rng)
}

#[test]
fn the_critic_fits_a_fixed_batch() {
    let mut rng = SmallRng::seed_from_u64(1);
    let b = batch(&mut rng, 128);
    let mut d = Ddpg::new(small(), DIMS, &Device::flex());
    let first = d.update(&b).critic_loss;
    let mut last = first;
    for _ in 0..150 {
        last = d.update(&b).critic_loss;
    }
    assert!(last < first * 0.5, "critic loss {first} -> {last}");
    assert_eq!(d.updates, 151);
}

#[test]
fn a_checkpoint_restores_networks_normalisers_and_optimisers() {
    let (mut d, mut rng) = trained(2, 7);
    let (actor_optim, critic_optim) = d.optimizer_bytes().unwrap();
    let ck = Checkpoint {
        format: checkpoint::FORMAT,
        env_id: "FetchReach-v4".into(),
        policy_version: 3,
        elapsed_s: 12.5,
        state: d.state(),
        actor_optim,
        critic_optim,
    };
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("ckpt-test");
    let _ = std::fs::remove_dir_all(&dir);
    checkpoint::save(&dir, &ck).unwrap();
    checkpoint::save(&dir, &ck).unwrap();
    let back = checkpoint::load_latest(&dir)
        .unwrap()
        .expect("a checkpoint");
    for (name, same) in [
        (
            "meta",
            (
                back.format,
                &back.env_id,
                back.policy_version,
                back.elapsed_s,
            ) == (ck.format, &ck.env_id, ck.policy_version, ck.elapsed_s),
        ),
        (
            "networks",
            back.state.actor == ck.state.actor && back.state.critic == ck.state.critic,
        ),
        (
            "targets",
            back.state.target_actor == ck.state.target_actor
                && back.state.target_critic == ck.state.target_critic,
        ),
        (
            "normalisers",
            back.state.obs_norm == ck.state.obs_norm && back.state.goal_norm == ck.state.goal_norm,
        ),
        (
            "optimisers",
            back.actor_optim == ck.actor_optim && back.critic_optim == ck.critic_optim,
        ),
        (
            "config",
            back.state.config == ck.state.config && back.state.updates == ck.state.updates,
        ),
    ] {
        assert!(same, "the checkpoint's {name} did not come back");
    }
    let mut restored = Ddpg::restore(
        back.state,
        back.actor_optim,
        back.critic_optim,
        &Device::flex(),
    )
    .unwrap();
    let probe = batch(&mut rng, 16);
    assert_eq!(
        d.act(&probe.observations, &probe.goals),
        restored.act(&probe.observations, &probe.goals)
    );
    // The next update is the same: Adam's moments came back too.
    let next = batch(&mut rng, 64);
    assert_eq!(d.update(&next), restored.update(&next));
    assert_eq!(
        d.act(&probe.observations, &probe.goals),
        restored.act(&probe.observations, &probe.goals)
    );
    assert!(
        checkpoint::load_latest(&dir.join("none"))
            .unwrap()
            .is_none()
    );
}

/// As in baselines, both gradients come from the parameters before the update: however far
/// the critic's own step moves it, the actor's step is the same.
#[test]
fn the_actor_steps_on_the_critic_before_its_update() {
    let (mut d, mut rng) = trained(3, 3);
    let (actor_optim, critic_optim) = d.optimizer_bytes().unwrap();
    let mut state = d.state();
    state.config.critic_lr = 1e3;
    let mut wild = Ddpg::restore(state, actor_optim, critic_optim, &Device::flex()).unwrap();
    let next = batch(&mut rng, 64);
    d.update(&next);
    wild.update(&next);
    let (tame, wild) = (d.state(), wild.state());
    assert_ne!(tame.critic, wild.critic, "the critics' steps should differ");
    for (a, b) in tame.actor.iter().zip(&wild.actor) {
        for (x, y) in a
            .weight
            .iter()
            .chain(&a.bias)
            .zip(b.weight.iter().chain(&b.bias))
        {
            assert!(
                (x - y).abs() <= 1e-6,
                "the actor's step depended on the critic's: {x} vs {y}"
            );
        }
    }
}

#[test]
fn a_wire_batch_trains_through_the_same_path() {
    let b = pb::Batch {
        size: 2,
        goal_copies: 1,
        obs_dim: 10,
        goal_dim: 3,
        action_dim: 4,
        observations: to_bytes(vec![0.1; 20]),
        next_observations: to_bytes(vec![0.2; 20]),
        actions: to_bytes(vec![0.5; 8]),
        goals: to_bytes(vec![0.3; 6]),
        rewards: to_bytes(vec![-1.0, 0.0]),
        ..Default::default()
    };
    let mut d = Ddpg::new(small(), DIMS, &Device::flex());
    let s = d.update(&TrainBatch::from_proto(&b).unwrap());
    assert!(s.critic_loss.is_finite() && s.actor_loss.is_finite());
}

/// Biases start at zero, as TensorFlow's dense layers in baselines; weights are
/// Glorot-uniform, U(±√(6 / (inputs + outputs))).
#[test]
fn networks_start_with_zero_biases_and_glorot_weights() {
    let device = Device::flex();
    let mlp = Mlp::new(28, 256, 3, 4, &device);
    let params = mlp.export();
    assert_eq!(params.len(), 4);
    for (layer, (p, l)) in params.iter().zip(&mlp.layers).enumerate() {
        assert!(
            p.bias.iter().all(|&b| b == 0.0),
            "layer {layer}: biases {:?}",
            &p.bias[..4]
        );
        let [inputs, outputs] = l.weight.val().dims();
        let bound = (6.0 / (inputs + outputs) as f32).sqrt();
        let largest = p.weight.iter().fold(0.0f32, |m, w| m.max(w.abs()));
        assert!(
            largest <= bound && largest > 0.9 * bound,
            "layer {layer}: weights up to {largest}, Glorot's bound {bound}"
        );
        let mean_square = p.weight.iter().map(|w| w * w).sum::<f32>() / p.weight.len() as f32;
        assert!(
            (mean_square / (bound * bound / 3.0) - 1.0).abs() < 0.2,
            "layer {layer}: the weights' mean square {mean_square} is not bound²/3"
        );
    }
}

/// Writes burn's actions for known inputs next to the policy message the actors would
/// receive; the Python test runs numpy's forward pass on the same file.
#[test]
fn writes_the_policy_parity_vector() {
    let mut rng = SmallRng::seed_from_u64(3);
    let mut d = Ddpg::new(DdpgConfig::default(), DIMS, &Device::flex());
    for _ in 0..3 {
        d.update(&batch(&mut rng, 256));
    }
    let probe = batch(&mut rng, 32);
    let actions = d.act(&probe.observations, &probe.goals);
    assert!(actions.iter().all(|a| a.abs() <= 1.0));
    let vector = serde_json::json!({
        "policy": d.policy(9, "FetchReach-v4"),
        "obs_dim": DIMS.obs,
        "goal_dim": DIMS.goal,
        "observations": probe.observations,
        "goals": probe.goals,
        "actions": actions,
    });
    let path = parity_path();
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    std::fs::write(&path, serde_json::to_vec(&vector).unwrap()).unwrap();
}

/// `target/policy-parity.json`, where actor/tests/test_parity.py reads it.
fn parity_path() -> PathBuf {
    PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .parent()
        .unwrap()
        .join("policy-parity.json")
}
