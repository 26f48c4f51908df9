//! SAC's and TQC's training step computes what an independent PyTorch reference computes
//! (learner/tests/sac_reference.py: SB3's and sb3-contrib's update order, torch's autograd
//! and Adam, sb3-contrib's own quantile Huber loss) from the same weights, batches and
//! noise; checkpoints restore them exactly; and the policy they publish is the mean action.

use std::path::PathBuf;

use burn::prelude::Device;
use learner::agent::{self, Agent, AgentState};
use learner::checkpoint::{self, Checkpoint};
use learner::config::{Algo, LearnerConfig};
use learner::ddpg::UpdateStats;
use learner::networks::LayerParams;
use learner::sac::{Noise, Sac};
use rand::SeedableRng;
use rand::rngs::SmallRng;

mod common;
use common::{
    BATCH_1, BATCH_2, DIMS, Net, REFERENCE_DIMS, assert_close, assert_net, batch, reference_batch,
    write_parity_vector,
};

/// The reference's hyper-parameters: one hidden layer of 2 units, two critics, TQC's 3
/// quantiles with 1 dropped per critic, three learning rates apart so that none can stand
/// in for another, a log-std range that clamps some rows.
fn reference_config(algo: Algo) -> LearnerConfig {
    LearnerConfig {
        layers: 1,
        hidden: 2,
        actor_lr: 1e-3,
        critic_lr: 2e-3,
        alpha_lr: 3e-3,
        initial_alpha: 0.5,
        log_std_min: -1.0,
        log_std_max: 0.5,
        quantiles: 3,
        drop_quantiles: 1,
        ..LearnerConfig::defaults(algo)
    }
}

fn set(params: &mut [LayerParams], net: &[(&[f64], &[f64])]) {
    assert_eq!(params.len(), net.len());
    for (p, (w, b)) in params.iter_mut().zip(net) {
        assert_eq!((p.weight.len(), p.bias.len()), (w.len(), b.len()));
        p.weight = w.iter().map(|&v| v as f32).collect();
        p.bias = b.iter().map(|&v| v as f32).collect();
    }
}

/// A learner of `algo` with every network set from the reference's weights (each critic
/// of two layers: its hidden layer, then its output layer) and fresh optimisers.
fn reference_learner(algo: Algo) -> Sac {
    let fresh = Sac::new(reference_config(algo), REFERENCE_DIMS, &Device::flex(), 0);
    let mut state = fresh.snapshot().unwrap();
    let (out, target_out) = match algo {
        Algo::Tqc => (TQC_OUT, TQC_TARGET_OUT),
        _ => (SAC_OUT, SAC_TARGET_OUT),
    };
    set(state.networks.get_mut("actor").unwrap(), ACTOR);
    set(state.networks.get_mut("actor_log_std").unwrap(), LOG_STD);
    for k in 0..2 {
        for (prefix, hidden, output) in [
            ("critic", CRITIC_HIDDEN, out),
            ("target_critic", TARGET_HIDDEN, target_out),
        ] {
            let layers = [hidden[k], output[k]];
            set(
                state.networks.get_mut(&format!("{prefix}{k}")).unwrap(),
                &layers,
            );
        }
    }
    Sac::restore(state, &Device::flex()).unwrap()
}

fn noise(n: [&[f64]; 2]) -> Noise {
    let f = |v: &[f64]| v.iter().map(|&x| x as f32).collect();
    Noise {
        current: f(n[0]),
        next: f(n[1]),
    }
}

fn assert_update(got: UpdateStats, expect: [f64; 8], update: usize) {
    let got = [
        got.critic_loss,
        got.actor_loss,
        got.q_mean,
        got.target_q_mean,
        got.critic_grad_norm,
        got.actor_grad_norm,
        got.alpha.expect("SAC reports α"),
        got.log_prob_mean.expect("SAC reports log π"),
    ];
    let names = [
        "critic loss",
        "actor loss",
        "mean Q",
        "mean target",
        "critic gradient norm",
        "actor gradient norm",
        "α",
        "mean log π",
    ];
    for (k, name) in names.into_iter().enumerate() {
        assert_close(got[k], expect[k], update, name);
    }
}

fn assert_state(state: &AgentState, nets: &[(&str, Net)], log_alpha: f64, update: usize) {
    for (name, net) in nets {
        assert_net(
            &state.networks[*name],
            net,
            &format!("update {update}: {name}"),
        );
    }
    let got = state.vectors["log_alpha"].values[0];
    assert_close(got, log_alpha, update, "log α");
}

/// Two updates of `algo` against the reference: each update's losses, mean Q and target,
/// gradient norms, α and mean log-density, and every network and log α after it.
/// What the reference has after one update: its statistics, log α, and every network.
type Expected = ([f64; 8], f64, &'static [(&'static str, Net)]);

fn matches_the_reference(algo: Algo, expected: [Expected; 2]) {
    let mut s = reference_learner(algo);
    for (t, (batch, eps, (stats, log_alpha, nets))) in [(BATCH_1, NOISE_1), (BATCH_2, NOISE_2)]
        .into_iter()
        .zip(expected)
        .map(|((b, n), e)| (b, n, e))
        .enumerate()
    {
        let got = s.update_with_noise(&reference_batch(&batch), &noise(eps));
        assert_update(got, stats, t + 1);
        assert_state(&s.snapshot().unwrap(), nets, log_alpha, t + 1);
    }
}

#[test]
fn a_sac_update_computes_what_the_pytorch_reference_computes() {
    matches_the_reference(
        Algo::Sac,
        [
            (SAC_STATS_1, SAC_LOG_ALPHA_1, SAC_NETS_1),
            (SAC_STATS_2, SAC_LOG_ALPHA_2, SAC_NETS_2),
        ],
    );
}

#[test]
fn a_tqc_update_computes_what_sb3_contribs_tqc_computes() {
    matches_the_reference(
        Algo::Tqc,
        [
            (TQC_STATS_1, TQC_LOG_ALPHA_1, TQC_NETS_1),
            (TQC_STATS_2, TQC_LOG_ALPHA_2, TQC_NETS_2),
        ],
    );
}

fn small(algo: Algo) -> LearnerConfig {
    LearnerConfig {
        layers: 2,
        hidden: 32,
        ..LearnerConfig::defaults(algo)
    }
}

/// Through the checkpoint on disk and back: the same actions, and the same next update
/// (networks, targets, log α, the three Adam states, the normalisers and the noise's seed
/// all came back).
#[test]
fn a_checkpoint_restores_sac_and_tqc_exactly() {
    for algo in [Algo::Sac, Algo::Tqc] {
        let mut rng = SmallRng::seed_from_u64(4);
        let mut s = agent::fresh(small(algo), DIMS, &Device::flex(), 77);
        for _ in 0..5 {
            s.update(&batch(&mut rng, 32));
        }
        let ck = Checkpoint {
            env_id: "FetchPush-v4".into(),
            policy_version: 2,
            elapsed_s: 3.0,
            state: s.snapshot().unwrap(),
        };
        let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("ckpt-{}", algo.name()));
        let _ = std::fs::remove_dir_all(&dir);
        let folder = checkpoint::save(&dir, &ck).unwrap();
        assert!(folder.join("alpha_optim.bin").exists());
        let back = checkpoint::load_latest(&dir).unwrap().unwrap().checkpoint;
        assert!(
            back.state == ck.state,
            "{algo:?}: the state did not come back"
        );
        let mut restored = agent::restore(back.state, &Device::flex()).unwrap();
        assert_eq!(restored.config().algo, algo);
        let next = batch(&mut rng, 32);
        assert_eq!(s.update(&next), restored.update(&next), "{algo:?}");
        // (burn's optimiser records are maps whose bytes come in no fixed order.)
        let (a, b) = (s.snapshot().unwrap(), restored.snapshot().unwrap());
        assert!(
            a.networks == b.networks && a.vectors == b.vectors,
            "{algo:?}"
        );
        assert!(
            a.obs_norm == b.obs_norm && a.updates == b.updates,
            "{algo:?}"
        );

        // A manifest that lost the entropy coefficient's optimiser is damaged, not resumed.
        let manifest = folder.join("MANIFEST.json");
        let text = std::fs::read_to_string(&manifest).unwrap();
        std::fs::write(
            &manifest,
            text.replace("alpha_optim.bin", "alpha_optim.old"),
        )
        .unwrap();
        let e = checkpoint::load_latest(&dir).unwrap_err().to_string();
        assert!(e.contains("lists no alpha_optim.bin"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}

/// The policy the actors get: the mean head's tanh as the layers (what evaluation runs),
/// and the log-std head beside them with its range.
#[test]
fn the_published_policy_is_the_mean_action_with_the_log_std_head() {
    let mut rng = SmallRng::seed_from_u64(9);
    let mut s = Sac::new(small(Algo::Tqc), DIMS, &Device::flex(), 1);
    s.update(&batch(&mut rng, 32));
    let p = s.policy(3, "FetchPush-v4");
    assert_eq!(p.algorithm(), ker_proto::v1::Algorithm::Tqc);
    let head = p.log_std.as_ref().expect("a log-std head");
    assert_eq!((head.inputs, head.outputs), (32, DIMS.action as u32));
    assert_eq!((p.log_std_min, p.log_std_max), (-20.0, 2.0));
    // The layers' forward pass, in plain Rust, is the learner's deterministic action.
    let probe = batch(&mut rng, 5);
    let mut x = learner::normalizer::network_inputs(
        &s.obs_norm,
        &s.goal_norm,
        [&probe.observations],
        &probe.goals,
    )[0]
    .clone();
    for (i, l) in p.layers.iter().enumerate() {
        let (inputs, outputs) = (l.inputs as usize, l.outputs as usize);
        x = x
            .chunks_exact(inputs)
            .flat_map(|row| {
                (0..outputs).map(move |o| {
                    let v: f32 = (0..inputs)
                        .map(|k| row[k] * l.weight[k * outputs + o])
                        .sum();
                    v + l.bias[o]
                })
            })
            .map(|v| {
                if i + 1 < p.layers.len() {
                    v.max(0.0)
                } else {
                    v.tanh()
                }
            })
            .collect();
    }
    for (a, b) in x.iter().zip(s.act(&probe.observations, &probe.goals)) {
        assert!((a - b).abs() < 1e-5, "{a} against the learner's {b}");
    }
}

/// A TQC policy for actor/tests/test_parity.py: the numpy actors' deterministic action and
/// the learner's on the same inputs.
#[test]
fn writes_the_tqc_policy_parity_vector() {
    let mut rng = SmallRng::seed_from_u64(3);
    let mut s = Sac::new(LearnerConfig::defaults(Algo::Tqc), DIMS, &Device::flex(), 2);
    for _ in 0..3 {
        s.update(&batch(&mut rng, 256));
    }
    let probe = batch(&mut rng, 32);
    let vector = serde_json::json!({
        "policy": s.policy(9, "FetchReach-v4"),
        "obs_dim": DIMS.obs,
        "goal_dim": DIMS.goal,
        "observations": probe.observations,
        "goals": probe.goals,
        "actions": s.act(&probe.observations, &probe.goals),
    });
    write_parity_vector("policy-parity-tqc.json", &vector);
}

/// The noise: standard normal draws, the same for the same (seed, update), others for
/// another update or seed.
#[test]
fn the_noise_is_standard_normal_and_a_function_of_seed_and_update() {
    let a = Noise::draw(5, 10, 5000, 4);
    assert_eq!(a.current.len(), 20_000);
    let b = Noise::draw(5, 10, 5000, 4);
    assert_eq!((&a.current, &a.next), (&b.current, &b.next));
    assert_ne!(a.current, Noise::draw(5, 11, 5000, 4).current);
    assert_ne!(a.current, Noise::draw(6, 10, 5000, 4).current);
    assert_ne!(a.current, a.next);
    let all: Vec<f64> = a.current.iter().chain(&a.next).map(|&v| v as f64).collect();
    let n = all.len() as f64;
    let mean = all.iter().sum::<f64>() / n;
    let var = all.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
    let tail = all.iter().filter(|v| v.abs() > 1.96).count() as f64 / n;
    assert!(mean.abs() < 0.02, "mean {mean}");
    assert!((var - 1.0).abs() < 0.03, "variance {var}");
    assert!((tail - 0.05).abs() < 0.006, "beyond ±1.96: {tail}");
}

// Printed by learner/tests/sac_reference.py.
const ACTOR: Net = &[
    (&[0.6, -0.4, 0.3, 0.8, -0.5, 0.2], &[0.1, -0.1]),
    (&[0.7, -0.3, -0.6, 0.9], &[0.05, -0.2]),
];
const LOG_STD: Net = &[(&[0.9, -1.2, -0.8, 1.1], &[-0.3, 0.2])];
const CRITIC_HIDDEN: Net = &[
    (
        &[0.4, -0.3, 0.2, 0.5, -0.6, 0.1, 0.3, -0.4, 0.5, 0.6],
        &[0.2, 0.1],
    ),
    (
        &[-0.5, 0.3, 0.6, 0.2, 0.1, -0.7, -0.2, 0.4, 0.3, 0.5],
        &[-0.1, 0.3],
    ),
];
const TARGET_HIDDEN: Net = &[
    (
        &[0.9, -0.8, 0.7, 0.6, -0.5, 0.9, 0.4, 0.3, -0.6, 0.8],
        &[0.1, 0.2],
    ),
    (
        &[0.3, 0.4, -0.8, 0.5, 0.6, -0.2, 0.7, 0.1, -0.3, -0.6],
        &[0.0, -0.1],
    ),
];
const SAC_OUT: Net = &[(&[0.8, -0.7], &[0.3]), (&[-0.4, 0.9], &[-0.2])];
const SAC_TARGET_OUT: Net = &[(&[1.1, -0.6], &[-0.5]), (&[0.5, 0.7], &[0.4])];
const TQC_OUT: Net = &[
    (&[0.8, -0.2, 0.5, -0.7, 0.4, 0.1], &[0.3, -0.4, 0.0]),
    (&[-0.4, 0.6, 0.2, 0.9, -0.3, 0.5], &[-0.2, 0.1, 0.6]),
];
const TQC_TARGET_OUT: Net = &[
    (&[1.1, 0.2, -0.9, -0.6, 0.8, 0.3], &[-0.5, 0.2, 0.1]),
    (&[0.5, -1.0, 0.4, 0.7, 0.2, -0.8], &[0.4, -0.3, 0.2]),
];
const NOISE_1: [&[f64]; 2] = [
    &[0.5, -1.2, 0.3, 0.8, -0.7, 0.1, 1.4, -0.4],
    &[-0.2, 0.9, 1.1, -0.6, 0.4, 0.2, -1.3, 0.7],
];
const NOISE_2: [&[f64]; 2] = [
    &[-0.9, 0.3, 0.6, -1.5, 0.2, 1.0, -0.1, -0.8],
    &[0.8, 0.4, -0.5, 1.2, 1.6, -0.3, 0.0, -1.1],
];
// SAC update 1: 2 of 8 log-stds on o clamped.
const SAC_STATS_1: [f64; 8] = [
    3.20441005,
    -0.651081823,
    0.303005169,
    -1.08377999,
    2.68864114,
    1.92115607,
    0.5,
    -0.675562906,
];
const SAC_LOG_ALPHA_1: f64 = -0.696147203;
const SAC_NETS_1: &[(&str, Net)] = &[
    (
        "actor",
        &[
            (
                &[
                    0.599000024,
                    -0.399000006,
                    0.299000012,
                    0.801000012,
                    -0.499,
                    0.199000003,
                ],
                &[0.0990000015, -0.0990000015],
            ),
            (
                &[0.698999988, -0.299000012, -0.601000024, 0.900999976],
                &[0.0490000008, -0.199000003],
            ),
        ],
    ),
    (
        "actor_log_std",
        &[(
            &[0.898999976, -1.19900005, -0.801000011, 1.10100002],
            &[-0.301000012, 0.201000003],
        )],
    ),
    (
        "critic0",
        &[
            (
                &[
                    0.398000006,
                    -0.302000012,
                    0.202000003,
                    0.502,
                    -0.598000024,
                    0.102000001,
                    0.302000012,
                    -0.398000006,
                    0.498000001,
                    0.598000024,
                ],
                &[0.198000003, 0.102000001],
            ),
            (&[0.798000012, -0.701999988], &[0.298000012]),
        ],
    ),
    (
        "critic1",
        &[
            (
                &[
                    -0.502,
                    0.298000012,
                    0.602000023,
                    0.202000003,
                    0.102000001,
                    -0.697999988,
                    -0.198000003,
                    0.402000006,
                    0.298000014,
                    0.498000001,
                ],
                &[-0.0980000015, 0.298000012],
            ),
            (&[-0.402000006, 0.897999976], &[-0.202000003]),
        ],
    ),
    (
        "target_critic0",
        &[
            (
                &[
                    0.874899978,
                    -0.775100012,
                    0.675099989,
                    0.595100023,
                    -0.504900001,
                    0.860099977,
                    0.395100006,
                    0.265100011,
                    -0.545100023,
                    0.789900013,
                ],
                &[0.104900002, 0.195100003],
            ),
            (&[1.08490002, -0.605100022], &[-0.460099999]),
        ],
    ),
    (
        "target_critic1",
        &[
            (
                &[
                    0.259900011,
                    0.394900006,
                    -0.72990001,
                    0.4851,
                    0.575100023,
                    -0.224900002,
                    0.655099989,
                    0.115100002,
                    -0.270100011,
                    -0.545100023,
                ],
                &[-0.00490000008, -0.0801000008],
            ),
            (&[0.4549, 0.709899987], &[0.369900006]),
        ],
    ),
];
// SAC update 2: 1 of 8 log-stds on o clamped.
const SAC_STATS_2: [f64; 8] = [
    0.397333219,
    -0.399388799,
    0.126408598,
    -0.0799486172,
    0.941063725,
    0.699502146,
    0.498502225,
    -0.885197639,
];
const SAC_LOG_ALPHA_2: f64 = -0.69915098;
const SAC_NETS_2: &[(&str, Net)] = &[
    (
        "actor",
        &[
            (
                &[
                    0.598305286,
                    -0.398015003,
                    0.298504323,
                    0.801492867,
                    -0.498339128,
                    0.198487392,
                ],
                &[0.0983379303, -0.0988065814],
            ),
            (
                &[0.698186964, -0.298080741, -0.600398138, 0.901210271],
                &[0.0485345946, -0.198213244],
            ),
        ],
    ),
    (
        "actor_log_std",
        &[(
            &[0.898440926, -1.19851956, -0.800494219, 1.10167008],
            &[-0.300388078, 0.201237482],
        )],
    ),
    (
        "critic0",
        &[
            (
                &[
                    0.396470357,
                    -0.303040794,
                    0.203894882,
                    0.503189358,
                    -0.595997609,
                    0.103502785,
                    0.303678115,
                    -0.396586793,
                    0.499006566,
                    0.598551364,
                ],
                &[0.196039693, 0.10346765],
            ),
            (&[0.796235248, -0.703364164], &[0.296361383]),
        ],
    ),
    (
        "critic1",
        &[
            (
                &[
                    -0.503338586,
                    0.298917004,
                    0.603335351,
                    0.203854977,
                    0.103340243,
                    -0.696176705,
                    -0.19665852,
                    0.403984237,
                    0.296642241,
                    0.499298793,
                ],
                &[-0.0966610102, 0.296049465],
            ),
            (&[-0.403337218, 0.896429731], &[-0.20340659]),
        ],
    ),
    (
        "target_critic0",
        &[
            (
                &[
                    0.850978497,
                    -0.751497051,
                    0.651539733,
                    0.590504489,
                    -0.509454882,
                    0.822270118,
                    0.390528912,
                    0.232015671,
                    -0.492894693,
                    0.78033258,
                ],
                &[0.109456986, 0.190518385],
            ),
            (&[1.07046678, -0.610013229], &[-0.42227693]),
        ],
    ),
    (
        "target_critic1",
        &[
            (
                &[
                    0.221738081,
                    0.390100856,
                    -0.663238242,
                    0.471037749,
                    0.551512034,
                    -0.248463837,
                    0.612512063,
                    0.129544213,
                    -0.241762898,
                    -0.492880082,
                ],
                &[-0.00948805058, -0.0612925275],
            ),
            (&[0.411988139, 0.719226475], &[0.341234676]),
        ],
    ),
];
// TQC update 1: 2 of 8 log-stds on o clamped.
const TQC_STATS_1: [f64; 8] = [
    0.376326672,
    -0.633549558,
    0.239586909,
    -0.9281191,
    0.23170593,
    1.84004317,
    0.5,
    -0.675562906,
];
const TQC_LOG_ALPHA_1: f64 = -0.696147203;
const TQC_NETS_1: &[(&str, Net)] = &[
    (
        "actor",
        &[
            (
                &[
                    0.599000024,
                    -0.399000006,
                    0.299000012,
                    0.801000012,
                    -0.499,
                    0.199000003,
                ],
                &[0.0990000015, -0.0990000015],
            ),
            (
                &[0.698999988, -0.299000012, -0.601000024, 0.900999976],
                &[0.0490000008, -0.199000003],
            ),
        ],
    ),
    (
        "actor_log_std",
        &[(
            &[0.898999976, -1.19900005, -0.801000011, 1.10100002],
            &[-0.301000012, 0.201000003],
        )],
    ),
    (
        "critic0",
        &[
            (
                &[
                    0.398000006,
                    -0.302000009,
                    0.202000001,
                    0.501999999,
                    -0.598000024,
                    0.102,
                    0.302000011,
                    -0.398000008,
                    0.498000007,
                    0.598000027,
                ],
                &[0.198000003, 0.102000001],
            ),
            (
                &[
                    0.798000012,
                    -0.201999997,
                    0.498000002,
                    -0.701999987,
                    0.398000008,
                    0.0980000052,
                ],
                &[0.298000012, -0.402000005, -0.00199999904],
            ),
        ],
    ),
    (
        "critic1",
        &[
            (
                &[
                    -0.498000002,
                    0.298000012,
                    0.602000019,
                    0.202,
                    0.0980000039,
                    -0.697999989,
                    -0.201999999,
                    0.402000005,
                    0.298000023,
                    0.498000008,
                ],
                &[-0.101999999, 0.298000012],
            ),
            (
                &[
                    -0.402000005,
                    0.598000025,
                    0.198000006,
                    0.897999977,
                    -0.302000011,
                    0.498000002,
                ],
                &[-0.202000003, 0.0980000019, 0.598000025],
            ),
        ],
    ),
    (
        "target_critic0",
        &[
            (
                &[
                    0.874899978,
                    -0.775100012,
                    0.675099989,
                    0.595100023,
                    -0.504900001,
                    0.860099977,
                    0.395100006,
                    0.265100011,
                    -0.545100022,
                    0.789900013,
                ],
                &[0.104900002, 0.195100003],
            ),
            (
                &[
                    1.08490002,
                    0.179900003,
                    -0.830099977,
                    -0.605100022,
                    0.779900012,
                    0.289900012,
                ],
                &[-0.460099999, 0.169900003, 0.0949000015],
            ),
        ],
    ),
    (
        "target_critic1",
        &[
            (
                &[
                    0.260100011,
                    0.394900006,
                    -0.72990001,
                    0.4851,
                    0.574900023,
                    -0.224900002,
                    0.654899989,
                    0.115100002,
                    -0.27010001,
                    -0.545100022,
                ],
                &[-0.00509999994, -0.0801000008],
            ),
            (
                &[
                    0.4549,
                    -0.920099999,
                    0.389900006,
                    0.709899988,
                    0.174900002,
                    -0.735100011,
                ],
                &[0.369900006, -0.280100011, 0.219900004],
            ),
        ],
    ),
];
// TQC update 2: 1 of 8 log-stds on o clamped.
const TQC_STATS_2: [f64; 8] = [
    0.166088446,
    -0.617142991,
    0.168304132,
    -0.138582072,
    0.14284433,
    0.660861687,
    0.498502225,
    -0.885197639,
];
const TQC_LOG_ALPHA_2: f64 = -0.69915098;
const TQC_NETS_2: &[(&str, Net)] = &[
    (
        "actor",
        &[
            (
                &[
                    0.598304349,
                    -0.398011838,
                    0.298422214,
                    0.801506297,
                    -0.498339693,
                    0.198530944,
                ],
                &[0.0983381295, -0.0987384397],
            ),
            (
                &[0.698193048, -0.298018116, -0.600570768, 0.901233131],
                &[0.0481866066, -0.198193998],
            ),
        ],
    ),
    (
        "actor_log_std",
        &[(
            &[0.898438272, -1.19852313, -0.800479092, 1.10167008],
            &[-0.300391098, 0.201170669],
        )],
    ),
    (
        "critic0",
        &[
            (
                &[
                    0.39601629,
                    -0.300861079,
                    0.20377988,
                    0.503223388,
                    -0.596783897,
                    0.104000561,
                    0.302654335,
                    -0.396324269,
                    0.496174081,
                    0.598962477,
                ],
                &[0.195997299, 0.103839878],
            ),
            (
                &[
                    0.796209008,
                    -0.201392267,
                    0.496524729,
                    -0.703135014,
                    0.398237598,
                    0.0990928996,
                ],
                &[0.296102208, -0.402340003, -0.00223834685],
            ),
        ],
    ),
    (
        "critic1",
        &[
            (
                &[
                    -0.49634627,
                    0.296079933,
                    0.602773962,
                    0.203694232,
                    0.0967096164,
                    -0.696475556,
                    -0.202836166,
                    0.402779889,
                    0.296065506,
                    0.498864738,
                ],
                &[-0.103781714, 0.296051311],
            ),
            (
                &[
                    -0.402914307,
                    0.596527356,
                    0.196845824,
                    0.896317717,
                    -0.303748577,
                    0.49615601,
                ],
                &[-0.203794131, 0.0962814589, 0.596091948],
            ),
        ],
    ),
    (
        "target_critic0",
        &[
            (
                &[
                    0.850955793,
                    -0.751388065,
                    0.651533983,
                    0.590506191,
                    -0.509494196,
                    0.822295007,
                    0.390477723,
                    0.232028797,
                    -0.493036317,
                    0.780353136,
                ],
                &[0.109454866, 0.190536997],
            ),
            (
                &[
                    1.07046547,
                    0.160835389,
                    -0.763768742,
                    -0.610001772,
                    0.760816891,
                    0.280359656,
                ],
                &[-0.422289889, 0.141288002, 0.090043084],
            ),
        ],
    ),
    (
        "target_critic1",
        &[
            (
                &[
                    0.222277697,
                    0.389959003,
                    -0.663266312,
                    0.471029712,
                    0.550990503,
                    -0.24847878,
                    0.612013181,
                    0.129483996,
                    -0.241791734,
                    -0.492901784,
                ],
                &[-0.0100340856, -0.0612924352],
            ),
            (
                &[
                    0.412009284,
                    -0.844268631,
                    0.380247297,
                    0.719220874,
                    0.150967573,
                    -0.67353721,
                ],
                &[0.341215299, -0.261280938, 0.238709601],
            ),
        ],
    ),
];
