//! The training loop on an in-memory batch source, with no network: policies published
//! every `publish_every` updates, progress rows carrying the source's table stats, the
//! update limit; and a batch whose sizes differ from the first's (a replay server restarted
//! with another task table) stops the run with an error that says so, the updates made
//! before it kept in a checkpoint.

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use burn::prelude::Device;
use ker_proto::v1 as pb;
use learner::batch::Dims;
use learner::batch::TrainBatch;
use learner::checkpoint;
use learner::config::LearnerConfig;
use learner::ddpg::Ddpg;
use learner::policy_service::Publisher;
use learner::progress::{EvalWindow, Progress, ProgressSink};
use learner::trainer::{
    Limits, Resume, RunSpec, Schedule, StopReason, TrainError, Trainer, Wiring,
};
use learner::wiring::{PolicySink, QueuedBatches};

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

fn config() -> LearnerConfig {
    LearnerConfig {
        hidden: 8,
        layers: 1,
        publish_every: 3,
        ..LearnerConfig::default()
    }
}

fn run_dir(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn wiring(dir: &Path, batches: QueuedBatches, policies: impl PolicySink + 'static) -> Wiring {
    Wiring {
        batches: Box::new(batches),
        policies: Box::new(policies),
        sinks: Vec::new(),
        checkpoint_dir: dir.join("checkpoints"),
        export: dir.join("policy.safetensors"),
    }
}

fn spec(limits: Limits, progress_every: Duration) -> RunSpec {
    RunSpec {
        env_id: "FetchPush-v4".into(),
        evals: EvalWindow::new(10),
        limits,
        schedule: Schedule {
            progress_every,
            checkpoint_every: Duration::from_secs(3600),
        },
    }
}

/// Every policy published, in order.
#[derive(Clone, Default)]
struct Published(Arc<Mutex<Vec<pb::Policy>>>);

impl PolicySink for Published {
    fn publish(&self, policy: pb::Policy) {
        self.0.lock().unwrap().push(policy);
    }
}

/// Every progress row written, in order.
#[derive(Clone, Default)]
struct Rows(Arc<Mutex<Vec<Progress>>>);

impl ProgressSink for Rows {
    fn write(&mut self, progress: &Progress) -> std::io::Result<()> {
        self.0.lock().unwrap().push(progress.clone());
        Ok(())
    }
}

/// A fresh DDPG trainer on `source` that tries a progress row after every update, into
/// `rows`, and stops after `max_updates`.
fn reporting_every_update(
    dir: &Path,
    source: QueuedBatches,
    policies: impl PolicySink + 'static,
    rows: &Rows,
    max_updates: u64,
) -> Trainer {
    let mut io = wiring(dir, source, policies);
    io.sinks.push(Box::new(rows.clone()));
    let limits = Limits {
        max_updates,
        ..Limits::default()
    };
    Trainer::new(
        Box::new(Ddpg::new(config(), DIMS, &Device::flex())),
        Resume::default(),
        batch(DIMS, 8),
        spec(limits, Duration::ZERO),
        io,
    )
}

#[test]
fn the_loop_publishes_when_due_reports_the_sources_stats_and_stops_at_its_limit() {
    let dir = run_dir("trainer-loop");
    let mut source = QueuedBatches::from((0..20).map(|_| batch(DIMS, 8)).collect::<Vec<_>>());
    source.stats = Some(pb::TableStats {
        env_id: "FetchPush-v4".into(),
        inserted_real_transitions: 1_234,
        samples_per_insert: 204.8,
        ..Default::default()
    });
    let (published, rows) = (Published::default(), Rows::default());
    let mut trainer = reporting_every_update(&dir, source, published.clone(), &rows, 10);
    let mut seen = 0;
    let reason = trainer.run(|_| seen += 1).unwrap();
    assert_eq!(reason, StopReason::MaxUpdates);
    assert_eq!(trainer.agent().updates(), 10);
    let versions: Vec<u64> = published
        .0
        .lock()
        .unwrap()
        .iter()
        .map(|p| p.version)
        .collect();
    assert_eq!(versions, [1, 2, 3], "a policy at updates 3, 6 and 9");
    let rows = rows.0.lock().unwrap();
    // A row after every update but the last, which stopped the run first.
    assert_eq!((rows.len(), seen), (9, 9));
    assert!(
        rows.iter()
            .all(|p| p.row.env_steps == 1_234 && p.row.samples_per_insert == 204.8)
    );
    assert_eq!(rows.last().unwrap().row.policy_version, 3);
}

#[test]
fn a_window_without_the_servers_stats_writes_no_row_rather_than_zeros() {
    let dir = run_dir("trainer-no-stats");
    let source = QueuedBatches::from((0..6).map(|_| batch(DIMS, 8)).collect::<Vec<_>>());
    let rows = Rows::default();
    let mut trainer = reporting_every_update(&dir, source, Publisher::default(), &rows, 5);
    let mut seen = 0;
    assert_eq!(trainer.run(|_| seen += 1).unwrap(), StopReason::MaxUpdates);
    assert_eq!(trainer.agent().updates(), 5, "training went on");
    assert_eq!(
        (rows.0.lock().unwrap().len(), seen),
        (0, 0),
        "no row of zeros"
    );
}

#[test]
fn a_resumed_run_publishes_its_policy_at_once_and_counts_on_from_it() {
    let dir = run_dir("trainer-resume");
    let publisher = Publisher::default();
    let mut trainer = Trainer::new(
        Box::new(Ddpg::new(config(), DIMS, &Device::flex())),
        Resume {
            version: 7,
            elapsed_s: 100.0,
        },
        batch(DIMS, 8),
        spec(Limits::default(), Duration::from_secs(3600)),
        wiring(
            &dir,
            QueuedBatches::from(vec![batch(DIMS, 8); 2]),
            publisher.clone(),
        ),
    );
    assert_eq!(
        publisher.current().version,
        7,
        "published before any update"
    );
    assert_eq!(trainer.run(|_| {}).unwrap(), StopReason::Stopped);
    assert_eq!(publisher.current().version, 8, "the next one at update 3");
    let kept = checkpoint::load_latest(&dir.join("checkpoints"))
        .unwrap()
        .unwrap();
    assert_eq!(kept.checkpoint.policy_version, 8);
    assert!(kept.checkpoint.elapsed_s >= 100.0);
}

#[test]
fn a_batch_of_another_shape_stops_the_run_and_keeps_a_checkpoint() {
    let dir = run_dir("trainer-dims");
    let other = Dims { obs: 5, ..DIMS };
    // Nothing comes after the odd batch: without the refusal the run would end as stopped.
    let source = QueuedBatches::from(vec![batch(DIMS, 8), batch(other, 8)]);
    let hour = Duration::from_secs(3600);
    let mut trainer = Trainer::new(
        Box::new(Ddpg::new(config(), DIMS, &Device::flex())),
        Resume::default(),
        batch(DIMS, 8),
        spec(Limits::default(), hour),
        wiring(&dir, source, Publisher::default()),
    );

    let err = trainer.run(|_| {}).unwrap_err();
    assert!(
        matches!(err, TrainError::Dims { expected, got } if expected == DIMS && got == other),
        "{err}"
    );
    assert!(err.to_string().contains("--tasks"), "{err}");
    let kept = checkpoint::load_latest(&dir.join("checkpoints"))
        .unwrap()
        .expect("a checkpoint written on the way out");
    assert_eq!(
        kept.checkpoint.state.updates, 2,
        "both good batches were trained on"
    );
    assert!(dir.join("policy.safetensors").is_file());
}
