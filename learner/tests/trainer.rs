//! The training loop: a batch whose sizes differ from the first's (a replay server restarted
//! with another task table) stops the run with an error that says so, and the updates made
//! before it are kept in a checkpoint.

use std::path::PathBuf;
use std::time::Duration;

use burn::prelude::Device;
use ker_proto::access::ClientArgs;
use ker_proto::v1::replay_service_client::ReplayServiceClient;
use learner::batch::Dims;
use learner::batch::TrainBatch;
use learner::checkpoint;
use learner::config::DdpgConfig;
use learner::ddpg::Ddpg;
use learner::policy_service::Publisher;
use learner::progress::EvalWindow;
use learner::trainer::{Limits, Schedule, TrainError, Trainer, Wiring};
use tokio::sync::mpsc;
use tokio_util::sync::CancellationToken;

const DIMS: Dims = Dims {
    obs: 4,
    goal: 2,
    action: 2,
};

fn batch(dims: Dims, rows: usize) -> TrainBatch {
    TrainBatch {
        rows,
        dims,
        observations: vec![0.1; rows * dims.obs],
        next_observations: vec![0.2; rows * dims.obs],
        goals: vec![0.3; rows * dims.goal],
        actions: vec![0.5; rows * dims.action],
        rewards: vec![-1.0; rows],
        positive_rewards: false,
    }
}

#[test]
fn a_batch_of_another_shape_stops_the_run_and_keeps_a_checkpoint() {
    let rt = tokio::runtime::Runtime::new().unwrap();
    let run_dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("trainer-dims");
    let _ = std::fs::remove_dir_all(&run_dir);
    std::fs::create_dir_all(&run_dir).unwrap();
    let (channel, token) = {
        let _guard = rt.enter();
        // Never called: progress rows (the only calls) are an hour apart here.
        ClientArgs::default()
            .connect_lazy("http://127.0.0.1:9")
            .unwrap()
    };
    let (tx, batches) = mpsc::channel(4);
    let config = DdpgConfig {
        hidden: 8,
        layers: 1,
        ..DdpgConfig::default()
    };
    let wiring = Wiring {
        rt: rt.handle().clone(),
        batches,
        stats: ReplayServiceClient::with_interceptor(channel, token),
        publisher: Publisher::default(),
        shutdown: CancellationToken::new(),
        sinks: Vec::new(),
        checkpoint_dir: run_dir.join("checkpoints"),
        export: run_dir.join("policy.safetensors"),
    };
    let hour = Duration::from_secs(3600);
    let mut trainer = Trainer::new(
        Ddpg::new(config, DIMS, &Device::flex()),
        0,
        0.0,
        "FetchPush-v4".into(),
        batch(DIMS, 8),
        wiring,
        EvalWindow::new(10),
        Limits {
            max_updates: 0,
            max_env_steps: 0,
            stop_at_eval_success: None,
        },
        Schedule {
            progress_every: hour,
            checkpoint_every: hour,
        },
    );
    tx.blocking_send(batch(DIMS, 8)).unwrap();
    let other = Dims { obs: 5, ..DIMS };
    tx.blocking_send(batch(other, 8)).unwrap();
    // Nothing more comes: without the refusal the run would end as stopped, not fail.
    drop(tx);

    let err = trainer.run(|_| {}).unwrap_err();
    assert!(
        matches!(err, TrainError::Dims { expected, got } if expected == DIMS && got == other),
        "{err}"
    );
    assert!(err.to_string().contains("--tasks"), "{err}");
    let kept = checkpoint::load_latest(&run_dir.join("checkpoints"))
        .unwrap()
        .expect("a checkpoint written on the way out");
    assert_eq!(
        kept.checkpoint.state.updates, 2,
        "both good batches were trained on"
    );
    assert!(run_dir.join("policy.safetensors").is_file());
}
