//! The training loop apart from its start-up: one [`Trainer::step`] takes a batch, updates
//! the agent (DDPG, SAC or TQC), publishes a policy when due, writes a checkpoint when due
//! and a progress row when due; [`Trainer::run`] repeats it until a [`StopReason`].
//!
//! The trainer runs on the caller's thread (burn's CPU backend wants it); it reads batches
//! from a `BatchSource` and publishes to a `PolicySink` (`wiring`), whichever transport is
//! behind them.

use std::fmt;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use crate::agent::Agent;
use crate::batch::{Dims, TrainBatch};
use crate::checkpoint::{self, Checkpoint, CheckpointError};
use crate::ddpg::{StateError, UpdateStats};
use crate::export::{self, ExportError};
use crate::metrics::UpdateMetrics;
use crate::progress::{EvalWindow, Progress, ProgressSink, Row};
use crate::wiring::{BatchSource, PolicySink};

/// Why training ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StopReason {
    /// SIGINT/SIGTERM, or the batch stream closed.
    Stopped,
    MaxUpdates,
    MaxEnvSteps,
    EvalSuccess,
}

impl fmt::Display for StopReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            StopReason::Stopped => "stopped",
            StopReason::MaxUpdates => "reached --max-updates",
            StopReason::MaxEnvSteps => "reached --max-env-steps",
            StopReason::EvalSuccess => "reached --stop-at-eval-success",
        })
    }
}

/// When to stop; 0 or None means no limit.
#[derive(Debug, Clone, Copy, Default)]
pub struct Limits {
    pub max_updates: u64,
    pub max_env_steps: u64,
    pub stop_at_eval_success: Option<f64>,
}

impl Limits {
    /// The limit a progress row reaches, if any.
    fn reached_by(&self, row: &Row) -> Option<StopReason> {
        if self.max_env_steps > 0 && row.env_steps >= self.max_env_steps {
            return Some(StopReason::MaxEnvSteps);
        }
        match (self.stop_at_eval_success, row.eval_success) {
            (Some(goal), Some(s)) if s >= goal => Some(StopReason::EvalSuccess),
            _ => None,
        }
    }
}

/// How often the side work of a step is due.
#[derive(Debug, Clone, Copy)]
pub struct Schedule {
    pub progress_every: Duration,
    pub checkpoint_every: Duration,
}

#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    #[error("cannot export the policy: {0}")]
    Export(#[from] ExportError),
    #[error("cannot take the learner's state for a checkpoint: {0}")]
    Optimizer(#[source] StateError),
    #[error("cannot write a progress row (progress.csv, tensorboard/): {0}")]
    Progress(#[source] std::io::Error),
    #[error(
        "the replay server's batches changed shape from {expected:?} to {got:?} (was it \
         restarted with another --tasks file?); the networks are built for the first"
    )]
    Dims { expected: Dims, got: Dims },
}

/// Where the trainer's inputs come from and its outputs go.
pub struct Wiring {
    pub batches: Box<dyn BatchSource>,
    pub policies: Box<dyn PolicySink>,
    /// Each progress row goes to every sink, in order.
    pub sinks: Vec<Box<dyn ProgressSink>>,
    pub checkpoint_dir: PathBuf,
    /// Where each checkpoint's policy is also exported (RUN/policy.safetensors).
    pub export: PathBuf,
}

/// What one run trains on and until when.
pub struct RunSpec {
    pub env_id: String,
    pub evals: EvalWindow,
    pub limits: Limits,
    pub schedule: Schedule,
}

/// Where a resumed run goes on from; the default is a fresh run.
#[derive(Debug, Clone, Copy, Default)]
pub struct Resume {
    /// The last policy version published.
    pub version: u64,
    /// Wall time of the runs this one resumes, in seconds.
    pub elapsed_s: f64,
}

/// Time and work since the last progress row.
struct Window {
    since: Instant,
    wait: Duration,
    compute: Duration,
    updates_at_start: u64,
}

impl Window {
    fn new(updates: u64) -> Self {
        Self {
            since: Instant::now(),
            wait: Duration::ZERO,
            compute: Duration::ZERO,
            updates_at_start: updates,
        }
    }
}

pub struct Trainer {
    agent: Box<dyn Agent>,
    version: u64,
    env_id: String,
    io: Wiring,
    /// The batch the dimensions were read from, trained on first.
    pending: Option<TrainBatch>,
    evals: EvalWindow,
    limits: Limits,
    schedule: Schedule,
    /// Wall time of the runs this one resumes.
    elapsed_before: f64,
    started: Instant,
    last_checkpoint: Instant,
    window: Window,
    last_losses: UpdateStats,
    metrics: UpdateMetrics,
}

impl Trainer {
    /// `first` is trained on before anything from the source; `resume` continues a resumed
    /// run (whose newest policy is published at once).
    pub fn new(
        agent: Box<dyn Agent>,
        resume: Resume,
        first: TrainBatch,
        run: RunSpec,
        io: Wiring,
    ) -> Self {
        if resume.version > 0 {
            io.policies
                .publish(agent.policy(resume.version, &run.env_id));
        }
        let window = Window::new(agent.updates());
        Self {
            agent,
            version: resume.version,
            env_id: run.env_id,
            io,
            pending: Some(first),
            evals: run.evals,
            limits: run.limits,
            schedule: run.schedule,
            elapsed_before: resume.elapsed_s,
            started: Instant::now(),
            last_checkpoint: Instant::now(),
            window,
            last_losses: UpdateStats::default(),
            metrics: UpdateMetrics::new(),
        }
    }

    pub fn agent(&self) -> &dyn Agent {
        self.agent.as_ref()
    }

    /// One update, then whatever is due. `on_progress` sees each progress row (already in
    /// the sinks). Returns the reason to stop, if one came up.
    pub fn step(
        &mut self,
        on_progress: &mut dyn FnMut(&Progress),
    ) -> Result<Option<StopReason>, TrainError> {
        let t0 = Instant::now();
        let Some(batch) = self.next_batch() else {
            return Ok(Some(StopReason::Stopped));
        };
        if batch.dims != self.agent.dims() {
            return Err(TrainError::Dims {
                expected: self.agent.dims(),
                got: batch.dims,
            });
        }
        let t1 = Instant::now();
        self.last_losses = self.agent.update(&batch);
        let (wait, compute) = (t1 - t0, t1.elapsed());
        self.window.wait += wait;
        self.window.compute += compute;
        let updates = self.agent.updates();
        if updates.is_multiple_of(self.agent.config().publish_every) {
            self.version += 1;
            self.io
                .policies
                .publish(self.agent.policy(self.version, &self.env_id));
        }
        self.metrics
            .record(wait, compute, &self.last_losses, self.version);
        if self.limits.max_updates > 0 && updates >= self.limits.max_updates {
            return Ok(Some(StopReason::MaxUpdates));
        }
        if self.last_checkpoint.elapsed() >= self.schedule.checkpoint_every {
            self.checkpoint()?;
            self.last_checkpoint = Instant::now();
        }
        if self.window.since.elapsed() >= self.schedule.progress_every {
            // Without the server's stats there is no true row to write: the window is
            // dropped, and the next row's counts, all running totals, lose nothing.
            let Some(progress) = self.progress() else {
                self.window = Window::new(updates);
                return Ok(None);
            };
            for sink in &mut self.io.sinks {
                sink.write(&progress).map_err(TrainError::Progress)?;
            }
            on_progress(&progress);
            self.window = Window::new(updates);
            return Ok(self.limits.reached_by(&progress.row));
        }
        Ok(None)
    }

    /// Steps until a stop reason, then writes the last checkpoint; on an error too, so that
    /// the updates since the last one are kept.
    pub fn run(
        &mut self,
        mut on_progress: impl FnMut(&Progress),
    ) -> Result<StopReason, TrainError> {
        let reason = loop {
            match self.step(&mut on_progress) {
                Ok(Some(reason)) => break reason,
                Ok(None) => {}
                Err(e) => {
                    if let Err(ck) = self.checkpoint() {
                        tracing::error!(error = %ck, "cannot write the last checkpoint");
                    }
                    return Err(e);
                }
            }
        };
        self.checkpoint()?;
        Ok(reason)
    }

    /// Writes a checkpoint of everything a resume needs, and the policy's export beside it;
    /// returns the checkpoint's folder.
    pub fn checkpoint(&self) -> Result<PathBuf, TrainError> {
        let ck = Checkpoint {
            env_id: self.env_id.clone(),
            policy_version: self.version,
            elapsed_s: self.wall_s(),
            state: self.agent.snapshot().map_err(TrainError::Optimizer)?,
        };
        let path = checkpoint::save(&self.io.checkpoint_dir, &ck)?;
        let policy = self.agent.policy(self.version, &self.env_id);
        export::write(&self.io.export, &policy, self.agent.dims())?;
        tracing::info!(path = %path.display(), updates = self.agent.updates(), "checkpoint written");
        Ok(path)
    }

    fn next_batch(&mut self) -> Option<TrainBatch> {
        self.pending.take().or_else(|| self.io.batches.next_batch())
    }

    fn wall_s(&self) -> f64 {
        self.elapsed_before + self.started.elapsed().as_secs_f64()
    }

    /// This window's row; None when the server's stats cannot be had.
    fn progress(&mut self) -> Option<Progress> {
        let dt = self.window.since.elapsed().as_secs_f64();
        let t = self.io.batches.table_stats()?;
        let eval = self.evals.observe(&t);
        let busy = (self.window.wait + self.window.compute).as_secs_f64();
        let row = Row {
            wall_s: self.wall_s(),
            env_steps: t.inserted_real_transitions,
            updates: self.agent.updates(),
            policy_version: self.version,
            eval_episodes: eval.map_or(0, |e| e.0),
            eval_success: eval.map(|e| e.1),
            train_success: if t.train_success_rate.is_nan() {
                0.0
            } else {
                t.train_success_rate
            },
            samples_per_insert: t.samples_per_insert,
            updates_per_s: (self.agent.updates() - self.window.updates_at_start) as f64 / dt,
            wait_fraction: self.window.wait.as_secs_f64() / busy.max(1e-9),
        };
        Some(Progress {
            row,
            losses: self.last_losses,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(env_steps: u64, eval_success: Option<f64>) -> Row {
        Row {
            wall_s: 0.0,
            env_steps,
            updates: 0,
            policy_version: 0,
            eval_episodes: 0,
            eval_success,
            train_success: 0.0,
            samples_per_insert: 0.0,
            updates_per_s: 0.0,
            wait_fraction: 0.0,
        }
    }

    #[test]
    fn a_row_stops_training_only_at_a_limit_it_reaches() {
        let limits = Limits {
            max_updates: 0,
            max_env_steps: 1_000,
            stop_at_eval_success: Some(0.9),
        };
        assert_eq!(limits.reached_by(&row(999, Some(0.8))), None);
        assert_eq!(limits.reached_by(&row(999, None)), None);
        assert_eq!(
            limits.reached_by(&row(1_000, None)),
            Some(StopReason::MaxEnvSteps)
        );
        assert_eq!(
            limits.reached_by(&row(10, Some(0.9))),
            Some(StopReason::EvalSuccess)
        );
        assert_eq!(
            Limits::default().reached_by(&row(u64::MAX, Some(1.0))),
            None
        );
    }
}
