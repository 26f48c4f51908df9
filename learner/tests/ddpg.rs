//! The training step learns and computes the update's numbers (target clip, action L2
//! term, Adam, polyak) as a numpy reference does, checkpoints restore exactly, and the
//! policy the actors get computes what burn computes (the numpy side of that check is
//! actor/tests/test_parity.py).

use std::path::PathBuf;

use burn::prelude::Device;
use ker_proto::floats::to_bytes;
use ker_proto::v1 as pb;
use learner::agent::Agent;
use learner::batch::TrainBatch;
use learner::checkpoint::{self, Checkpoint};
use learner::config::LearnerConfig;
use learner::ddpg::{Ddpg, UpdateStats};
use learner::networks::Mlp;
use rand::SeedableRng;
use rand::rngs::SmallRng;

mod common;
use common::{
    BATCH_1, BATCH_2, DIMS, Net, REFERENCE_DIMS, assert_close, assert_net, batch, reference_batch,
    write_parity_vector,
};

fn small() -> LearnerConfig {
    LearnerConfig {
        hidden: 32,
        layers: 2,
        target_every: 5,
        ..LearnerConfig::default()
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
fn the_critic_fits_a_fixed_batch_onto_its_rewards_when_gamma_is_zero() {
    // With γ = 0 the target is the reward itself (0 or −1), whatever the target networks
    // say: the critic must regress onto the batch's rewards. A critic that learns from the
    // wrong target, the wrong sign of its gradient or not at all cannot get there.
    let mut rng = SmallRng::seed_from_u64(1);
    let b = batch(&mut rng, 128);
    let rewards = b.rewards.iter().sum::<f32>() / 128.0;
    assert!(
        -1.0 < rewards && rewards < 0.0,
        "both rewards occur: {rewards}"
    );
    let config = LearnerConfig {
        gamma: 0.0,
        ..small()
    };
    let mut d = Ddpg::new(config, DIMS, &Device::flex());
    let first = d.update(&b);
    assert_eq!(first.target_q_mean, rewards, "the target is the reward");
    let mut last = first;
    // Enough steps for the fit to get there from any of the networks' draws, which are not
    // seeded here.
    for _ in 0..1000 {
        last = d.update(&b);
    }
    // The rewards' own variance is what a constant fit leaves; the fit goes far below it.
    let variance = b.rewards.iter().map(|r| (r - rewards).powi(2)).sum::<f32>() / 128.0;
    assert!(
        last.critic_loss < 0.1 * variance,
        "critic loss {} -> {} against the rewards' variance {variance}",
        first.critic_loss,
        last.critic_loss
    );
    assert!(
        (last.q_mean - rewards).abs() < 0.05,
        "{} vs {rewards}",
        last.q_mean
    );
    assert_eq!(d.updates, 1001);
}

#[test]
fn zero_one_rewards_clip_the_targets_to_the_positive_range() {
    // Every step pays 1 (a 0/1 task at its goal): Q climbs toward 1 / (1 − γ) only when the
    // batch says its rewards are 0/1; clipped to [−50, 0] it could not rise above 0.
    let q_after = |positive_rewards: bool| {
        let mut rng = SmallRng::seed_from_u64(4);
        let b = TrainBatch {
            rewards: vec![1.0; 64],
            positive_rewards,
            ..batch(&mut rng, 64)
        };
        let mut d = Ddpg::new(small(), DIMS, &Device::flex());
        (0..200).map(|_| d.update(&b).q_mean).last().unwrap()
    };
    let (positive, negative) = (q_after(true), q_after(false));
    assert!(positive > 1.5, "0/1 rewards: Q {positive}");
    assert!(negative < 0.5, "−1/0 clipping: Q {negative}");
    let wire = pb::Batch {
        size: 1,
        goal_copies: 1,
        obs_dim: 1,
        goal_dim: 1,
        action_dim: 1,
        observations: to_bytes(vec![0.0]),
        next_observations: to_bytes(vec![0.0]),
        actions: to_bytes(vec![0.0]),
        goals: to_bytes(vec![0.0]),
        rewards: to_bytes(vec![1.0]),
        reward_convention: pb::RewardConvention::ZeroOne as i32,
        ..Default::default()
    };
    assert!(TrainBatch::from_proto(&wire).unwrap().positive_rewards);
    let fetch = pb::Batch {
        reward_convention: pb::RewardConvention::MinusOneZero as i32,
        ..wire
    };
    assert!(!TrainBatch::from_proto(&fetch).unwrap().positive_rewards);
}

#[test]
fn a_checkpoint_restores_networks_normalisers_and_optimisers() {
    let (mut d, mut rng) = trained(2, 7);
    let ck = Checkpoint {
        env_id: "FetchReach-v4".into(),
        policy_version: 3,
        elapsed_s: 12.5,
        state: d.snapshot().unwrap(),
    };
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("ckpt-test");
    let _ = std::fs::remove_dir_all(&dir);
    let first = checkpoint::save(&dir, &ck).unwrap();
    // A second of the same update count never takes the first's place before it is whole:
    // it lands beside it, sorts after it, and is the latest.
    let second = checkpoint::save(&dir, &ck).unwrap();
    assert!(first.exists() && second != first, "{second:?}");
    let loaded = checkpoint::load_latest(&dir)
        .unwrap()
        .expect("a checkpoint");
    assert!(loaded.skipped.is_empty());
    assert_eq!(loaded.path, second);
    let back = loaded.checkpoint;
    for (name, same) in [
        (
            "meta",
            (&back.env_id, back.policy_version, back.elapsed_s)
                == (&ck.env_id, ck.policy_version, ck.elapsed_s),
        ),
        (
            "networks and targets",
            back.state.networks == ck.state.networks,
        ),
        (
            "normalisers",
            back.state.obs_norm == ck.state.obs_norm && back.state.goal_norm == ck.state.goal_norm,
        ),
        ("optimisers", back.state.optimizers == ck.state.optimizers),
        (
            "config",
            back.state.config == ck.state.config && back.state.updates == ck.state.updates,
        ),
    ] {
        assert!(same, "the checkpoint's {name} did not come back");
    }
    let mut restored = Ddpg::restore(back.state, &Device::flex()).unwrap();
    assert_eq!(restored.updates(), d.updates());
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

/// Every byte of a checkpoint is covered by a digest: a flipped byte in the newest one's
/// files (or its manifest) falls back to the one before it, saying which was passed over;
/// with both damaged, the resume is refused naming each.
#[test]
fn a_damaged_checkpoint_falls_back_to_the_one_before_or_is_refused() {
    let (d, _) = trained(2, 3);
    let mut ck = Checkpoint {
        env_id: "FetchReach-v4".into(),
        policy_version: 1,
        elapsed_s: 1.0,
        state: d.snapshot().unwrap(),
    };
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("ckpt-damaged");
    let older = {
        let _ = std::fs::remove_dir_all(&dir);
        checkpoint::save(&dir, &ck).unwrap()
    };
    ck.state.updates += 1;
    ck.policy_version = 2;
    let newer = checkpoint::save(&dir, &ck).unwrap();
    let files = [
        "state.safetensors",
        "actor_optim.bin",
        "critic_optim.bin",
        "MANIFEST.json",
    ];
    for file in files {
        let path = newer.join(file);
        let good = std::fs::read(&path).unwrap();
        for at in [0, good.len() / 3, good.len() / 2, good.len() - 1] {
            let mut bad = good.clone();
            bad[at] ^= 0x10;
            std::fs::write(&path, &bad).unwrap();
            let loaded = checkpoint::load_latest(&dir)
                .unwrap()
                .expect("the older one");
            assert_eq!(loaded.path, older, "{file} byte {at}");
            assert_eq!(loaded.checkpoint.policy_version, 1, "{file} byte {at}");
            assert_eq!(loaded.skipped.len(), 1, "{file} byte {at}");
            assert_eq!(loaded.skipped[0].0, newer);
        }
        std::fs::write(&path, &good).unwrap();
    }
    assert_eq!(checkpoint::load_latest(&dir).unwrap().unwrap().path, newer);

    // Both damaged: refused, each named.
    for folder in [&older, &newer] {
        let path = folder.join("state.safetensors");
        let mut bad = std::fs::read(&path).unwrap();
        bad[40] ^= 1;
        std::fs::write(&path, &bad).unwrap();
    }
    let e = checkpoint::load_latest(&dir).unwrap_err().to_string();
    for folder in [&older, &newer] {
        assert!(e.contains(&folder.display().to_string()), "{e}");
    }
    assert!(
        e.contains("SHA-256") && e.contains("fresh --run-dir"),
        "{e}"
    );

    // Passed over for good: set aside, the next save keeps the good one.
    let loaded = {
        let path = older.join("state.safetensors");
        let mut fixed = std::fs::read(&path).unwrap();
        fixed[40] ^= 1;
        std::fs::write(&path, &fixed).unwrap();
        checkpoint::load_latest(&dir).unwrap().unwrap()
    };
    checkpoint::set_aside(&loaded.skipped).unwrap();
    assert!(!newer.exists());
    ck.state.updates += 1;
    checkpoint::save(&dir, &ck).unwrap();
    assert!(older.exists(), "the good checkpoint is among the two kept");
    let _ = std::fs::remove_dir_all(&dir);
}

/// A damaged state is refused with the part named, never a panic later in training.
#[test]
fn a_state_that_does_not_fit_is_refused() {
    let (d, _) = trained(5, 1);
    let restore = |state| {
        Ddpg::restore(state, &Device::flex())
            .err()
            .map(|e| e.to_string())
    };
    let mut short = d.snapshot().unwrap();
    let mut json = serde_json::to_value(&short.obs_norm).unwrap();
    json["sumsq"] = serde_json::json!([1.0]);
    short.obs_norm = serde_json::from_value(json).unwrap();
    let e = restore(short).expect("a short normaliser is refused");
    assert!(
        e.contains("observation normaliser") && e.contains("10 wide"),
        "{e}"
    );
    for (network, says) in [
        ("critic", "the critic's"),
        ("target_actor", "the target actor's"),
    ] {
        let mut state = d.snapshot().unwrap();
        state.networks.get_mut(network).unwrap()[1].bias.pop();
        let e = restore(state).expect("a short layer is refused");
        assert!(e.contains(&format!("{says} parameters")), "{e}");
    }
    let mut state = d.snapshot().unwrap();
    state.optimizers.remove("critic");
    let e = restore(state).expect("a missing optimiser is refused");
    assert_eq!(e, "the state has no critic optimiser");
}

/// As in baselines, both gradients come from the parameters before the update: however far
/// the critic's own step moves it, the actor's step is the same.
#[test]
fn the_actor_steps_on_the_critic_before_its_update() {
    let (mut d, mut rng) = trained(3, 3);
    let mut state = d.snapshot().unwrap();
    state.config.critic_lr = 1e3;
    let mut wild = Ddpg::restore(state, &Device::flex()).unwrap();
    let next = batch(&mut rng, 64);
    d.update(&next);
    wild.update(&next);
    let (tame, wild) = (d.snapshot().unwrap(), wild.snapshot().unwrap());
    assert_ne!(
        tame.networks["critic"], wild.networks["critic"],
        "the critics' steps should differ"
    );
    for (a, b) in tame.networks["actor"].iter().zip(&wild.networks["actor"]) {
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
    let by_hand = TrainBatch {
        rows: 2,
        dims: DIMS,
        observations: vec![0.1; 20],
        next_observations: vec![0.2; 20],
        goals: vec![0.3; 6],
        actions: vec![0.5; 8],
        rewards: vec![-1.0, 0.0],
        positive_rewards: false,
    };
    let mut d = Ddpg::new(small(), DIMS, &Device::flex());
    let mut twin = Ddpg::restore(d.snapshot().unwrap(), &Device::flex()).unwrap();
    let wire = TrainBatch::from_proto(&b).unwrap();
    assert_eq!(wire, by_hand);
    assert_eq!(d.update(&wire), twin.update(&by_hand));
    let (one, two) = (d.snapshot().unwrap(), twin.snapshot().unwrap());
    assert_eq!(one.networks, two.networks);
    assert_eq!(
        (one.updates, one.dims, &one.config),
        (two.updates, two.dims, &two.config)
    );
    assert_eq!((one.obs_norm, one.goal_norm), (two.obs_norm, two.goal_norm));
}

// The fixed networks and batches of learner/tests/ddpg_reference.py, and the numbers it
// works out in numpy from them, independently of burn: the statistics (critic loss, actor
// loss, mean Q) of each of two updates and every network after it.
// Printed by learner/tests/ddpg_reference.py.
const ACTOR_0: Net = &[
    (&[0.6, -0.4, 0.3, 0.8, -0.5, 0.2], &[0.1, -0.1]),
    (&[0.7, -0.3, -0.6, 0.9], &[0.05, -0.2]),
];
const CRITIC_0: Net = &[
    (
        &[0.4, -0.3, 0.2, 0.5, -0.6, 0.1, 0.3, -0.4, 0.5, 0.6],
        &[0.2, 0.1],
    ),
    (&[0.8, -0.7], &[0.3]),
];
const TARGET_ACTOR_0: Net = &[
    (&[0.2, 0.5, -0.7, 0.4, 0.6, -0.3], &[-0.1, 0.2]),
    (&[-0.4, 0.8, 0.5, 0.6], &[0.1, 0.0]),
];
const TARGET_CRITIC_0: Net = &[
    (
        &[0.9, -0.8, 0.7, 0.6, -0.5, 0.9, 0.4, 0.3, -0.6, 0.8],
        &[0.1, 0.2],
    ),
    (&[40.0, -45.0], &[-20.0]),
];
// Update 1: r + γ·Q' = [-94.8088185, -12.3763834, -120.549171, 51.1861542] before the clip;
// the critic loss would be 6571.43079 without it,
// the actor loss -0.40532 without the L2 term;
// the smallest non-zero gradient is 0.0278.
const STATS_1: [f64; 3] = [1299.8417, -0.27526749, 0.476907786];
const DIAG_1: [f64; 3] = [-28.0940959, 82.2930471, 0.738999784];
const ACTOR_1: Net = &[
    (
        &[
            0.599000024,
            -0.399000006,
            0.301000012,
            0.799000012,
            -0.499,
            0.199000003,
        ],
        &[0.0990000016, -0.101000001],
    ),
    (
        &[0.698999988, -0.299000012, -0.599000024, 0.898999976],
        &[0.0510000007, -0.201000003],
    ),
];
const CRITIC_1: Net = &[
    (
        &[
            0.399000006,
            -0.301000012,
            0.201000003,
            0.501,
            -0.599000024,
            0.101000001,
            0.301000012,
            -0.399000006,
            0.499,
            0.599000024,
        ],
        &[0.199000003, 0.101000001],
    ),
    (&[0.799000012, -0.700999988], &[0.299000012]),
];
// Update 2: r + γ·Q' = [-55.9732605, -10.6127516, -20.6, -53.7578319] before the clip;
// the critic loss would be 1648.92578 without it,
// the actor loss -0.213506324 without the L2 term;
// the smallest non-zero gradient is 0.00274.
const STATS_2: [f64; 3] = [1393.59013, -0.131763178, 0.280309162];
const DIAG_2: [f64; 3] = [-32.8031879, 89.0856499, 0.588009809];
const ACTOR_2: Net = &[
    (
        &[
            0.598014109,
            -0.398000484,
            0.301683824,
            0.798016948,
            -0.498926168,
            0.198366854,
        ],
        &[0.0980053633, -0.101924337],
    ),
    (
        &[0.698179746, -0.298033945, -0.598001324, 0.898097667],
        &[0.052001326, -0.200480395],
    ),
];
const CRITIC_2: Net = &[
    (
        &[
            0.398102489,
            -0.301935659,
            0.20198187,
            0.501997445,
            -0.599075451,
            0.101729362,
            0.300555392,
            -0.398781156,
            0.499390389,
            0.599612947,
        ],
        &[0.198153886, 0.101958384],
    ),
    (&[0.798022149, -0.701972926], &[0.297998874]),
];
const TARGET_ACTOR_2: Net = &[
    (
        &[
            0.219900708,
            0.455099976,
            -0.649915797,
            0.419900853,
            0.545053714,
            -0.275081669,
        ],
        &[-0.0900997333, 0.184903786],
    ),
    (
        &[-0.345091018, 0.745098314, 0.445099934, 0.614904906],
        &[0.0976000677, -0.0100240197],
    ),
];
const TARGET_CRITIC_2: Net = &[
    (
        &[
            0.874905102,
            -0.775096794,
            0.675099082,
            0.595099895,
            -0.504953773,
            0.860086445,
            0.395027775,
            0.265060954,
            -0.545030503,
            0.789980659,
        ],
        &[0.104907696, 0.195097922],
    ),
    (&[38.0399011, -42.7850986], &[-18.9851001]),
];

/// The reference learner: 2 observation, 1 goal and 2 action values, one hidden layer of 2
/// ReLU units, baselines' hyper-parameters, targets moved every second update, every
/// network set from the reference's weights and the optimisers fresh.
fn reference_learner() -> Ddpg {
    let config = LearnerConfig {
        layers: 1,
        hidden: 2,
        target_every: 2,
        ..LearnerConfig::default()
    };
    let fresh = Ddpg::new(config, REFERENCE_DIMS, &Device::flex());
    let mut state = fresh.snapshot().unwrap();
    for (name, net) in [
        ("actor", ACTOR_0),
        ("critic", CRITIC_0),
        ("target_actor", TARGET_ACTOR_0),
        ("target_critic", TARGET_CRITIC_0),
    ] {
        let params = state.networks.get_mut(name).unwrap();
        assert_eq!(params.len(), net.len());
        for (p, (w, b)) in params.iter_mut().zip(net) {
            assert_eq!((p.weight.len(), p.bias.len()), (w.len(), b.len()));
            p.weight = w.iter().map(|&v| v as f32).collect();
            p.bias = b.iter().map(|&v| v as f32).collect();
        }
    }
    Ddpg::restore(state, &Device::flex()).unwrap()
}

fn assert_stats(got: UpdateStats, expect: [f64; 3], update: usize, which: &[usize]) {
    let got = [got.critic_loss, got.actor_loss, got.q_mean];
    for &k in which {
        let name = ["critic loss", "actor loss", "mean Q"][k];
        assert_close(got[k], expect[k], update, name);
    }
}

/// The diagnostics TensorBoard shows: mean target, and both gradient norms.
fn assert_diagnostics(got: UpdateStats, expect: [f64; 3], update: usize) {
    let got = [got.target_q_mean, got.critic_grad_norm, got.actor_grad_norm];
    for (k, name) in [
        "mean target Q",
        "critic gradient norm",
        "actor gradient norm",
    ]
    .into_iter()
    .enumerate()
    {
        assert_close(got[k], expect[k], update, name);
    }
}

/// y = clip(r + γ·Q', −1/(1−γ), 0): the reference's r + γ·Q' is below −50 for two rows and
/// above 0 for one in the first update, below −50 for two in the second; unclipped, the
/// critic losses would be 6571 and 1649.
#[test]
fn the_critic_target_is_clipped_to_minus_fifty_and_zero() {
    let mut d = reference_learner();
    assert_eq!((d.config.gamma, d.config.clip_return), (0.98, 50.0));
    let s = d.update(&reference_batch(&BATCH_1));
    assert_stats(s, STATS_1, 1, &[0, 2]);
    let s = d.update(&reference_batch(&BATCH_2));
    assert_stats(s, STATS_2, 2, &[0, 2]);
}

/// The diagnostics of each update: the mean of the clipped targets, and the L2 norm of each
/// network's gradients over all its weights and biases (before Adam), as the reference
/// computes them.
#[test]
fn the_update_reports_its_mean_target_and_gradient_norms() {
    let mut d = reference_learner();
    let s = d.update(&reference_batch(&BATCH_1));
    assert_diagnostics(s, DIAG_1, 1);
    let s = d.update(&reference_batch(&BATCH_2));
    assert_diagnostics(s, DIAG_2, 2);
}

/// The actor's loss is −mean Q(x, π(x)) + action_l2·mean(π²) with action_l2 = 1, the mean
/// taken over every action value; without the L2 term it would be −0.405 and −0.214.
#[test]
fn the_actor_loss_has_the_action_l2_term() {
    let mut d = reference_learner();
    assert_eq!(d.config.action_l2, 1.0);
    let s = d.update(&reference_batch(&BATCH_1));
    assert_stats(s, STATS_1, 1, &[1]);
    let s = d.update(&reference_batch(&BATCH_2));
    assert_stats(s, STATS_2, 2, &[1]);
}

/// Two Adam steps (lr 1e-3, β = 0.9, 0.999, ε = 1e-8) of the actor and the critic on the
/// reference's gradients: the first moves every parameter by ±lr, the second by an amount
/// that depends on the ratio of the two steps' gradients.
#[test]
fn two_adam_steps_move_the_networks_as_the_reference_does() {
    let mut d = reference_learner();
    d.update(&reference_batch(&BATCH_1));
    let state = d.snapshot().unwrap().networks;
    assert_net(&state["actor"], ACTOR_1, "actor after update 1");
    assert_net(&state["critic"], CRITIC_1, "critic after update 1");
    d.update(&reference_batch(&BATCH_2));
    let state = d.snapshot().unwrap().networks;
    assert_net(&state["actor"], ACTOR_2, "actor after update 2");
    assert_net(&state["critic"], CRITIC_2, "critic after update 2");
}

/// With target_every = 2 the targets stay put on the first update and move on the second
/// to polyak·target + (1 − polyak)·main, polyak = 0.95, from the main networks after that
/// update's Adam step.
#[test]
fn targets_move_by_polyak_averaging_when_due() {
    let mut d = reference_learner();
    assert_eq!(d.config.polyak, 0.95);
    d.update(&reference_batch(&BATCH_1));
    let state = d.snapshot().unwrap().networks;
    assert_net(
        &state["target_actor"],
        TARGET_ACTOR_0,
        "target actor after update 1",
    );
    assert_net(
        &state["target_critic"],
        TARGET_CRITIC_0,
        "target critic after update 1",
    );
    d.update(&reference_batch(&BATCH_2));
    let state = d.snapshot().unwrap().networks;
    assert_net(
        &state["target_actor"],
        TARGET_ACTOR_2,
        "target actor after update 2",
    );
    assert_net(
        &state["target_critic"],
        TARGET_CRITIC_2,
        "target critic after update 2",
    );
    // The same step written out on the learner's own main networks.
    for (target, before, main) in [
        (&state["target_actor"], TARGET_ACTOR_0, &state["actor"]),
        (&state["target_critic"], TARGET_CRITIC_0, &state["critic"]),
    ] {
        for (layer, ((w0, b0), m)) in target.iter().zip(before.iter().zip(main)) {
            let was = w0.iter().chain(b0.iter()).map(|&v| v as f32 as f64);
            let now = layer.weight.iter().chain(&layer.bias);
            for ((&t, t0), &m) in now.zip(was).zip(m.weight.iter().chain(&m.bias)) {
                let expect = 0.95 * t0 + 0.05 * m as f64;
                assert!(
                    (t as f64 - expect).abs() <= 1e-6 * expect.abs().max(1.0),
                    "{t} is not 0.95·{t0} + 0.05·{m}"
                );
            }
        }
    }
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
    let mut d = Ddpg::new(LearnerConfig::default(), DIMS, &Device::flex());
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
    write_parity_vector("policy-parity.json", &vector);
}
