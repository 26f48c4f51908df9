//! One learner process as library calls, so that `main` only parses flags:
//! [`Learner::open`] makes the run folder, finds the checkpoint a resume goes on from and
//! refuses one that does not fit (another task, other hyper-parameters), before anything
//! listens; [`Learner::run`] serves the policy on a listener the caller bound, samples the
//! replay server, waits for the first batch (the task's dimensions), and trains until a
//! stop reason or `shutdown`, writing a last checkpoint.

use std::path::{Path, PathBuf};

use burn::prelude::Device;
use ker_proto::v1::replay_service_client::ReplayServiceClient;
use ker_runtime::access::{Authed, ServeError, ServerAccess};
use tokio::net::TcpListener;
use tokio::runtime::Runtime;
use tokio_util::sync::CancellationToken;

use crate::agent::{self, Agent};
use crate::batch::Dims;
use crate::checkpoint::{self, Checkpoint, CheckpointError};
use crate::config::LearnerConfig;
use crate::ddpg::StateError;
use crate::metrics::MetricsSink;
use crate::policy_service::{Publisher, serve};
use crate::prefetch;
use crate::progress::{CsvLog, EvalWindow, Progress, ProgressSink};
use crate::tensorboard::EventWriter;
use crate::trainer::{Limits, Resume, RunSpec, Schedule, StopReason, TrainError, Trainer, Wiring};
use crate::wiring::BatchSource;

/// Everything a learner process runs with.
pub struct RunConfig {
    /// The hyper-parameters, the algorithm among them.
    pub hparams: LearnerConfig,
    pub device: Device,
    /// The replay table trained on.
    pub env_id: String,
    /// progress.csv, checkpoints/, config/learner.toml, tensorboard/, policy.safetensors.
    pub run_dir: PathBuf,
    /// Go on from the run folder's newest checkpoint that checks out, if there is one.
    pub resume: bool,
    /// The replay server, and its address for the logs.
    pub replay: ReplayServiceClient<Authed>,
    pub replay_addr: String,
    /// Who may call the policy service.
    pub access: ServerAccess,
    /// Batches decoded ahead of the training step.
    pub prefetch: usize,
    /// Seeds the networks and this learner's draws from the replay server.
    pub seed: Option<u64>,
    pub schedule: Schedule,
    pub limits: Limits,
    /// Eval episodes an eval success rate is averaged over.
    pub min_eval_episodes: u64,
    /// Progress rows also as TensorBoard events (RUN/tensorboard/learner/).
    pub tensorboard: bool,
    /// Progress rows also as Prometheus figures (the exporter is installed by the caller).
    pub metrics: bool,
}

/// Why the learner could not start or stopped on an error; each message says what to fix.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error("cannot {what} {}: {source}", path.display())]
    Io {
        what: &'static str,
        path: PathBuf,
        source: std::io::Error,
    },
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    #[error("the checkpoint in {} is for {found}, not --env {env}", dir.display())]
    OtherTask {
        dir: PathBuf,
        found: String,
        env: String,
    },
    #[error(
        "the checkpoint in {} was trained with other hyper-parameters than --config/--set \
         give: {}; resume with the same ones (RUN/config/learner.toml holds them), or start a \
         fresh --run-dir",
        dir.display(),
        changed.join(", ")
    )]
    OtherConfig { dir: PathBuf, changed: Vec<String> },
    #[error(
        "{} holds a run's checkpoints: add --resume to go on with it, or give another --run-dir",
        dir.display()
    )]
    UsedRunDir { dir: PathBuf },
    #[error("the checkpoint's dimensions {found:?} do not match the replay server's {replay:?}")]
    OtherDims { found: Dims, replay: Dims },
    #[error("the checkpoint does not restore: {0}")]
    Restore(#[from] StateError),
    #[error(transparent)]
    Train(#[from] TrainError),
    #[error(transparent)]
    Serve(#[from] ServeError),
    #[error(transparent)]
    Refused(#[from] prefetch::ServerRefusal),
    #[error("cannot write the hyper-parameters as TOML: {0}")]
    Toml(#[from] toml::ser::Error),
}

fn io(what: &'static str, path: &Path) -> impl FnOnce(std::io::Error) -> RunError {
    let path = path.to_owned();
    move |source| RunError::Io { what, path, source }
}

/// A learner whose run folder is ready and whose resume point, if any, is known.
pub struct Learner {
    config: RunConfig,
    resumed: Option<Checkpoint>,
}

impl Learner {
    /// Makes the run folder, finds the checkpoint to resume (setting a damaged newer one
    /// aside), and writes the resolved hyper-parameters to RUN/config/learner.toml.
    pub fn open(config: RunConfig) -> Result<Self, RunError> {
        std::fs::create_dir_all(&config.run_dir)
            .map_err(io("create --run-dir", &config.run_dir))?;
        let resumed = resume_point(&config, true)?;
        write_resolved(&config.run_dir, &config.hparams)?;
        Ok(Self { config, resumed })
    }

    /// The checkpoint the run goes on from; None for a fresh run.
    pub fn resumed(&self) -> Option<&Checkpoint> {
        self.resumed.as_ref()
    }

    /// Serves the policy on `listener` and trains until a stop reason or `shutdown`; each
    /// progress row goes to `on_progress` too. None if stopped before the first batch.
    pub fn run(
        self,
        rt: &Runtime,
        listener: TcpListener,
        shutdown: CancellationToken,
        on_progress: impl FnMut(&Progress),
    ) -> Result<Option<(StopReason, u64)>, RunError> {
        let Self { config, resumed } = self;
        let publisher = Publisher::default();
        let server = rt.spawn(serve(
            publisher.clone(),
            listener,
            config.access.clone(),
            shutdown.clone(),
        ));
        let trained = train(
            &config,
            resumed,
            rt,
            publisher,
            shutdown.clone(),
            on_progress,
        );
        shutdown.cancel();
        let served = rt.block_on(server);
        let trained = trained?;
        match served {
            Ok(served) => served?,
            // The checkpoint is written by then; only the policy service's end is lost.
            Err(e) => tracing::error!(error = %e, "the policy service's task failed"),
        }
        Ok(trained)
    }

    /// What `open` would do, reading but writing nothing (`--check-config`).
    pub fn check(config: &RunConfig) -> Result<(), RunError> {
        resume_point(config, false).map(|_| ())
    }
}

/// Waits for the first batch, builds the trainer and runs it.
fn train(
    config: &RunConfig,
    resumed: Option<Checkpoint>,
    rt: &Runtime,
    publisher: Publisher,
    shutdown: CancellationToken,
    on_progress: impl FnMut(&Progress),
) -> Result<Option<(StopReason, u64)>, RunError> {
    let mut batches = prefetch::spawn(
        rt.handle(),
        config.replay.clone(),
        config.replay_addr.clone(),
        prefetch::Sampling {
            env_id: config.env_id.clone(),
            batch_size: config.hparams.batch_size,
            seed: config.seed,
        },
        config.prefetch,
        shutdown,
    );
    tracing::info!(replay = %config.replay_addr, env = %config.env_id, "waiting for the first batch");
    let refusal = batches.refusal();
    let refused = || refusal.get().cloned().map(RunError::from);
    let Some(first) = batches.next_batch() else {
        return refused().map_or(Ok(None), Err);
    };
    if let Some(seed) = config.seed {
        config.device.seed(seed);
    }
    let (agent, resume) = restore(config, resumed, first.dims)?;
    let wiring = Wiring {
        batches: Box::new(batches),
        policies: Box::new(publisher),
        sinks: sinks(config)?,
        checkpoint_dir: config.run_dir.join("checkpoints"),
        export: config.run_dir.join("policy.safetensors"),
    };
    let run = RunSpec {
        env_id: config.env_id.clone(),
        evals: EvalWindow::new(config.min_eval_episodes),
        limits: config.limits,
        schedule: config.schedule,
    };
    let mut trainer = Trainer::new(agent, resume, first, run, wiring);
    let reason = trainer.run(on_progress)?;
    // The batches ended because the server refuses them: an error, its checkpoint written.
    if let Some(e) = refused() {
        return Err(e);
    }
    Ok(Some((reason, trainer.agent().updates())))
}

/// Where progress rows go: progress.csv, and TensorBoard and Prometheus when asked.
fn sinks(config: &RunConfig) -> Result<Vec<Box<dyn ProgressSink>>, RunError> {
    let path = config.run_dir.join("progress.csv");
    let csv = CsvLog::open(&path).map_err(io("open", &path))?;
    let mut sinks: Vec<Box<dyn ProgressSink>> = vec![Box::new(csv)];
    if config.tensorboard {
        let dir = config.run_dir.join("tensorboard").join("learner");
        let events = EventWriter::create(&dir).map_err(io("create an event file in", &dir))?;
        tracing::info!(path = %events.path().display(), "TensorBoard events");
        sinks.push(Box::new(events));
    }
    if config.metrics {
        sinks.push(Box::new(MetricsSink));
    }
    Ok(sinks)
}

/// The run folder's newest good checkpoint under `resume`; refuses one of another task, or
/// one trained with other hyper-parameters than the config's (which would be ignored), and
/// a fresh start in a folder that holds a run's checkpoints (its checkpoints and progress
/// rows would mix with the old run's). Damaged checkpoints are set aside only when
/// `writes` (not for `--check-config`).
fn resume_point(config: &RunConfig, writes: bool) -> Result<Option<Checkpoint>, RunError> {
    let dir = config.run_dir.join("checkpoints");
    let checkpoint = match config.resume {
        true => checkpoint::load_latest(&dir)?,
        false if checkpoint::any(&dir) => return Err(RunError::UsedRunDir { dir }),
        false => None,
    };
    let Some(loaded) = checkpoint else {
        if config.resume {
            tracing::warn!(dir = %dir.display(), "--resume: no checkpoint yet; starting fresh");
        }
        return Ok(None);
    };
    // Out of the way before the next save prunes, so the good one stays kept.
    if writes {
        checkpoint::set_aside(&loaded.skipped)?;
    }
    tracing::info!(path = %loaded.path.display(), "resuming from this checkpoint");
    let ck = loaded.checkpoint;
    if ck.env_id != config.env_id {
        return Err(RunError::OtherTask {
            dir,
            found: ck.env_id,
            env: config.env_id.clone(),
        });
    }
    let changed = ck.state.config.differences(&config.hparams);
    if !changed.is_empty() {
        return Err(RunError::OtherConfig { dir, changed });
    }
    Ok(Some(ck))
}

/// The learner, fresh or from the checkpoint, and where the run goes on from.
fn restore(
    config: &RunConfig,
    resumed: Option<Checkpoint>,
    dims: Dims,
) -> Result<(Box<dyn Agent>, Resume), RunError> {
    let Some(ck) = resumed else {
        let seed = config.seed.unwrap_or_else(rand::random);
        let agent = agent::fresh(config.hparams.clone(), dims, &config.device, seed);
        return Ok((agent, Resume::default()));
    };
    if ck.state.dims != dims {
        return Err(RunError::OtherDims {
            found: ck.state.dims,
            replay: dims,
        });
    }
    let resume = Resume {
        version: ck.policy_version,
        elapsed_s: ck.elapsed_s,
    };
    let agent = agent::restore(ck.state, &config.device)?;
    tracing::info!(
        updates = agent.updates(),
        version = resume.version,
        "resumed from checkpoint"
    );
    Ok((agent, resume))
}

/// Writes the hyper-parameters this run trains with, every default resolved, to
/// RUN/config/learner.toml: a `--config` file that repeats the run.
fn write_resolved(run_dir: &Path, config: &LearnerConfig) -> Result<(), RunError> {
    let dir = run_dir.join("config");
    std::fs::create_dir_all(&dir).map_err(io("create", &dir))?;
    let text = format!(
        "# The learner's resolved hyper-parameters (learner --config accepts this file).\n{}",
        toml::to_string(config)?
    );
    let path = dir.join("learner.toml");
    std::fs::write(&path, text).map_err(io("write", &path))
}
