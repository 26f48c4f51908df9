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
/// in for another, Adam's ε of 1 so that each step follows its gradient's size and not
/// only its sign, a log-std range that clamps some rows.
fn reference_config(algo: Algo) -> LearnerConfig {
    LearnerConfig {
        layers: 1,
        hidden: 2,
        actor_lr: 1e-2,
        critic_lr: 2e-2,
        alpha_lr: 3e-2,
        adam_epsilon: 1.0,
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
    -0.640017793,
    0.303005169,
    -1.08377999,
    2.68864114,
    1.92200978,
    0.5,
    -0.675562906,
];
const SAC_LOG_ALPHA_1: f64 = -0.714985192;
const SAC_NETS_1: &[(&str, Net)] = &[
    (
        "actor",
        &[
            (
                &[
                    0.596046406,
                    -0.3967591,
                    0.299386148,
                    0.804216724,
                    -0.49586663,
                    0.198607936,
                ],
                &[0.0952023172, -0.0963974525],
            ),
            (
                &[0.697215859, -0.297677902, -0.600314027, 0.901847529],
                &[0.0482230011, -0.196804107],
            ),
        ],
    ),
    (
        "actor_log_std",
        &[(
            &[0.898044807, -1.19812516, -0.80007817, 1.10062339],
            &[-0.300516268, 0.202655911],
        )],
    ),
    (
        "critic0",
        &[
            (
                &[
                    0.397403615,
                    -0.308251856,
                    0.203216421,
                    0.502741295,
                    -0.596502101,
                    0.108894417,
                    0.302380009,
                    -0.394501132,
                    0.49945052,
                    0.599161431,
                ],
                &[0.197127042, 0.109801955],
            ),
            (&[0.796742024, -0.705835706], &[0.287810414]),
        ],
    ),
    (
        "critic1",
        &[
            (
                &[
                    -0.505283507,
                    0.298646118,
                    0.60095911,
                    0.202508297,
                    0.105523587,
                    -0.697927628,
                    -0.196901648,
                    0.401476661,
                    0.299776624,
                    0.499618536,
                ],
                &[-0.0938333092, 0.298669125],
            ),
            (&[-0.405796891, 0.898494875], &[-0.210962018]),
        ],
    ),
    (
        "target_critic0",
        &[
            (
                &[
                    0.874870158,
                    -0.775412604,
                    0.67516081,
                    0.595137087,
                    -0.504825105,
                    0.860444698,
                    0.395119006,
                    0.265274955,
                    -0.545027497,
                    0.789958083,
                ],
                &[0.104856354, 0.195490101],
            ),
            (&[1.08483712, -0.605291808], &[-0.460609479]),
        ],
    ),
    (
        "target_critic1",
        &[
            (
                &[
                    0.259735836,
                    0.394932312,
                    -0.729952056,
                    0.485125415,
                    0.575276202,
                    -0.224896384,
                    0.655154906,
                    0.115073834,
                    -0.27001118,
                    -0.545019096,
                ],
                &[-0.00469166546, -0.0800665452],
            ),
            (&[0.454710155, 0.709924732], &[0.369451905]),
        ],
    ),
];
// SAC update 2: 1 of 8 log-stds on o clamped.
const SAC_STATS_2: [f64; 8] = [
    0.39114787,
    -0.369907551,
    0.113467476,
    -0.0918214107,
    0.926767656,
    0.68929835,
    0.48919937,
    -0.884424198,
];
const SAC_LOG_ALPHA_2: f64 = -0.737080514;
const SAC_NETS_2: &[(&str, Net)] = &[
    (
        "actor",
        &[
            (
                &[
                    0.593879456,
                    -0.393824348,
                    0.299159005,
                    0.805928813,
                    -0.493647619,
                    0.198070172,
                ],
                &[0.0926091866, -0.0957666213],
            ),
            (
                &[0.69545388, -0.29594504, -0.599677708, 0.902181924],
                &[0.0476063937, -0.194828388],
            ),
        ],
    ),
    (
        "actor_log_std",
        &[(
            &[0.897214719, -1.19743273, -0.799990647, 1.10092417],
            &[-0.299453242, 0.203192568],
        )],
    ),
    (
        "critic0",
        &[
            (
                &[
                    0.395888751,
                    -0.311705395,
                    0.208040329,
                    0.503937811,
                    -0.592946538,
                    0.114371028,
                    0.303886818,
                    -0.391501493,
                    0.500018114,
                    0.599484934,
                ],
                &[0.193404793, 0.115765851],
            ),
            (&[0.794493389, -0.708910057], &[0.27912892]),
        ],
    ),
    (
        "critic1",
        &[
            (
                &[
                    -0.507996446,
                    0.299742953,
                    0.601419997,
                    0.206741947,
                    0.108370429,
                    -0.694097695,
                    -0.195364305,
                    0.403280688,
                    0.299670552,
                    0.500785449,
                ],
                &[-0.0906218901, 0.297521364],
            ),
            (&[-0.408798105, 0.897620977], &[-0.217470755]),
        ],
    ),
    (
        "target_critic0",
        &[
            (
                &[
                    0.850921088,
                    -0.752227244,
                    0.651804786,
                    0.590577124,
                    -0.509231177,
                    0.823141015,
                    0.390557397,
                    0.232436132,
                    -0.492775216,
                    0.780434425,
                ],
                &[0.109283776, 0.191503888],
            ),
            (&[1.07031994, -0.61047272], &[-0.423622559]),
        ],
    ),
    (
        "target_critic1",
        &[
            (
                &[
                    0.221349222,
                    0.390172844,
                    -0.663383453,
                    0.471206241,
                    0.551930913,
                    -0.24835645,
                    0.612628946,
                    0.129484177,
                    -0.241527094,
                    -0.492728869,
                ],
                &[-0.00898817669, -0.0611871497],
            ),
            (&[0.411534742, 0.719309545], &[0.340105772]),
        ],
    ),
];
// TQC update 1: 2 of 8 log-stds on o clamped.
const TQC_STATS_1: [f64; 8] = [
    0.376326672,
    -0.636200137,
    0.239586909,
    -0.9281191,
    0.23170593,
    1.84083024,
    0.5,
    -0.675562906,
];
const TQC_LOG_ALPHA_1: f64 = -0.714985192;
const TQC_NETS_1: &[(&str, Net)] = &[
    (
        "actor",
        &[
            (
                &[
                    0.59613686,
                    -0.39710488,
                    0.298920466,
                    0.804103462,
                    -0.496009999,
                    0.198986719,
                ],
                &[0.0952636264, -0.0962928124],
            ),
            (
                &[0.697112616, -0.298428975, -0.600496677, 0.901728573],
                &[0.0478584585, -0.197251654],
            ),
        ],
    ),
    (
        "actor_log_std",
        &[(
            &[0.898007957, -1.19815234, -0.800119167, 1.10070304],
            &[-0.300549523, 0.202656396],
        )],
    ),
    (
        "critic0",
        &[
            (
                &[
                    0.399206518,
                    -0.300121612,
                    0.200223276,
                    0.500532653,
                    -0.599077817,
                    0.100385122,
                    0.300502177,
                    -0.399789719,
                    0.499938654,
                    0.599887321,
                ],
                &[0.198955871, 0.100883593],
            ),
            (
                &[
                    0.798950521,
                    -0.200061988,
                    0.49982488,
                    -0.700525893,
                    0.399806047,
                    0.0998934077,
                ],
                &[0.297885042, -0.400550366, -0.000407561065],
            ),
        ],
    ),
    (
        "critic1",
        &[
            (
                &[
                    -0.499745025,
                    0.299261246,
                    0.600078473,
                    0.200135679,
                    0.0998362257,
                    -0.699157582,
                    -0.200091451,
                    0.40044761,
                    0.29996478,
                    0.499951286,
                ],
                &[-0.100149524, 0.29901337],
            ),
            (
                &[
                    -0.400358582,
                    0.599678755,
                    0.199872413,
                    0.899008646,
                    -0.300310603,
                    0.499749237,
                ],
                &[-0.201696514, 0.0989599192, 0.599465468],
            ),
        ],
    ),
    (
        "target_critic0",
        &[
            (
                &[
                    0.874960303,
                    -0.775006092,
                    0.675011152,
                    0.595026655,
                    -0.504953891,
                    0.860019233,
                    0.395025115,
                    0.265010525,
                    -0.54500309,
                    0.789994377,
                ],
                &[0.104947795, 0.195044183],
            ),
            (
                &[
                    1.08494755,
                    0.179996903,
                    -0.830008733,
                    -0.605026317,
                    0.779990314,
                    0.289994682,
                ],
                &[-0.460105748, 0.169972485, 0.0949796234],
            ),
        ],
    ),
    (
        "target_critic1",
        &[
            (
                &[
                    0.26001276,
                    0.394963068,
                    -0.729996088,
                    0.485006784,
                    0.574991834,
                    -0.224957882,
                    0.654995416,
                    0.115022382,
                    -0.270001772,
                    -0.545002458,
                ],
                &[-0.00500747622, -0.0800493329],
            ),
            (
                &[
                    0.454982071,
                    -0.920016062,
                    0.389993626,
                    0.709950421,
                    0.174984473,
                    -0.735012549,
                ],
                &[0.36991518, -0.280052015, 0.219973276],
            ),
        ],
    ),
];
// TQC update 2: 1 of 8 log-stds on o clamped.
const TQC_STATS_2: [f64; 8] = [
    0.16622053,
    -0.612576056,
    0.170825289,
    -0.14706943,
    0.143976676,
    0.649508715,
    0.48919937,
    -0.883986328,
];
const TQC_LOG_ALPHA_2: f64 = -0.737080038;
const TQC_NETS_2: &[(&str, Net)] = &[
    (
        "actor",
        &[
            (
                &[
                    0.594023235,
                    -0.394458639,
                    0.298458951,
                    0.80580606,
                    -0.493879208,
                    0.19862813,
                ],
                &[0.0927097223, -0.0954384733],
            ),
            (
                &[0.695295979, -0.297062206, -0.600128468, 0.902073573],
                &[0.0465373053, -0.195524396],
            ),
        ],
    ),
    (
        "actor_log_std",
        &[(
            &[0.897157675, -1.19747504, -0.799972526, 1.10104305],
            &[-0.299450772, 0.203055839],
        )],
    ),
    (
        "critic0",
        &[
            (
                &[
                    0.398471008,
                    -0.299910432,
                    0.200766985,
                    0.500765117,
                    -0.598678635,
                    0.100773387,
                    0.300628162,
                    -0.399660143,
                    0.499892174,
                    0.600003194,
                ],
                &[0.197853925, 0.10152288],
            ),
            (
                &[
                    0.798223091,
                    -0.200038935,
                    0.49973106,
                    -0.700742292,
                    0.399826835,
                    0.100045116,
                ],
                &[0.296218705, -0.40063696, -0.000458140638],
            ),
        ],
    ),
    (
        "critic1",
        &[
            (
                &[
                    -0.499589006,
                    0.298666417,
                    0.600100299,
                    0.200605195,
                    0.0997614895,
                    -0.698697214,
                    -0.200118829,
                    0.400579407,
                    0.299935271,
                    0.49998631,
                ],
                &[-0.100252385, 0.298173803],
            ),
            (
                &[
                    -0.400480647,
                    0.599506911,
                    0.199816144,
                    0.898385826,
                    -0.300517006,
                    0.499566829,
                ],
                &[-0.202884502, 0.0982831855, 0.599040781],
            ),
        ],
    ),
    (
        "target_critic0",
        &[
            (
                &[
                    0.851135839,
                    -0.751251309,
                    0.651298944,
                    0.590313578,
                    -0.509640128,
                    0.822056941,
                    0.390305267,
                    0.231776992,
                    -0.492758327,
                    0.780494818,
                ],
                &[0.109593101, 0.190368117],
            ),
            (
                &[
                    1.07061133,
                    0.160995112,
                    -0.763521744,
                    -0.609812116,
                    0.76098214,
                    0.280497203,
                ],
                &[-0.422289525, 0.141442012, 0.0902077352],
            ),
        ],
    ),
    (
        "target_critic1",
        &[
            (
                &[
                    0.222032672,
                    0.390148235,
                    -0.663491268,
                    0.470786704,
                    0.551230317,
                    -0.248644849,
                    0.612239704,
                    0.129300233,
                    -0.24150492,
                    -0.49275302,
                ],
                &[-0.00976972165, -0.0611381761],
            ),
            (
                &[
                    0.412208935,
                    -0.844039914,
                    0.380484752,
                    0.719372191,
                    0.151209399,
                    -0.673283581,
                ],
                &[0.341275196, -0.261135255, 0.238926651],
            ),
        ],
    ),
];
