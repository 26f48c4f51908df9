//! Progress: eval success (from the eval actors' episodes, as the replay server counts
//! them) against real env steps, updates and wall time, handed to each sink: the CSV
//! file here, TensorBoard's event files in [`crate::tensorboard`].

use std::fmt;
use std::fs::{File, OpenOptions};
use std::io::{self, Write};
use std::path::Path;

use ker_proto::v1 as pb;

use crate::ddpg::UpdateStats;

pub const CSV_HEADER: &str = "wall_s,env_steps,updates,policy_version,eval_episodes,eval_success,train_success,samples_per_insert,updates_per_s,wait_fraction";

/// One CSV row.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    pub wall_s: f64,
    /// Real (training) transitions the replay server has stored.
    pub env_steps: u64,
    pub updates: u64,
    pub policy_version: u64,
    /// Eval episodes the eval_success is the mean of (0: none finished since the last one).
    pub eval_episodes: u64,
    pub eval_success: Option<f64>,
    pub train_success: f64,
    pub samples_per_insert: f64,
    pub updates_per_s: f64,
    /// Share of the training loop's time spent waiting for batches.
    pub wait_fraction: f64,
}

impl Row {
    pub fn csv(&self) -> String {
        let eval = self
            .eval_success
            .map_or(String::new(), |s| format!("{s:.4}"));
        format!(
            "{:.1},{},{},{},{},{},{:.4},{:.2},{:.2},{:.3}",
            self.wall_s,
            self.env_steps,
            self.updates,
            self.policy_version,
            self.eval_episodes,
            eval,
            self.train_success,
            self.samples_per_insert,
            self.updates_per_s,
            self.wait_fraction
        )
    }
}

/// A progress row with the losses of its last update; `Display` is the terminal line.
#[derive(Debug, Clone, PartialEq)]
pub struct Progress {
    pub row: Row,
    pub losses: UpdateStats,
}

impl fmt::Display for Progress {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let r = &self.row;
        let eval = r
            .eval_success
            .map_or_else(|| "-".to_string(), |s| format!("{s:.2}"));
        write!(
            f,
            "{:>7.0} s  env steps {:>8}  updates {:>7} ({:>5.1}/s, {:>3.0}% waiting)  \
             policy v{:<5} eval {:>5}  train {:.2}  critic {:.4}  actor {:.4}  Q {:.2}",
            r.wall_s,
            r.env_steps,
            r.updates,
            r.updates_per_s,
            100.0 * r.wait_fraction,
            r.policy_version,
            eval,
            r.train_success,
            self.losses.critic_loss,
            self.losses.actor_loss,
            self.losses.q_mean
        )
    }
}

/// Turns successive Stats of the table into eval success rates over at least `min_eval`
/// new eval episodes (baselines: 10 test rollouts per epoch).
#[derive(Debug)]
pub struct EvalWindow {
    min_eval: u64,
    base: Option<(u64, u64)>,
}

impl EvalWindow {
    /// The first Stats observed sets the base, so earlier evals (of a resumed run, say) do
    /// not count.
    pub fn new(min_eval: u64) -> Self {
        Self {
            min_eval,
            base: None,
        }
    }

    /// (episodes, success rate) of the eval episodes since the last reported window, once
    /// there are at least `min_eval` of them.
    pub fn observe(&mut self, t: &pb::TableStats) -> Option<(u64, f64)> {
        let (e0, s0) = *self.base.get_or_insert((t.eval_episodes, t.eval_successes));
        let episodes = t.eval_episodes.saturating_sub(e0);
        if episodes < self.min_eval.max(1) {
            return None;
        }
        self.base = Some((t.eval_episodes, t.eval_successes));
        Some((
            episodes,
            t.eval_successes.saturating_sub(s0) as f64 / episodes as f64,
        ))
    }
}

/// Where progress rows go (Acme's loggers): progress.csv, TensorBoard's event files.
pub trait ProgressSink {
    fn write(&mut self, progress: &Progress) -> io::Result<()>;
}

/// Appends rows to `path`, writing the header when the file is new.
pub struct CsvLog {
    file: File,
}

impl CsvLog {
    pub fn open(path: &Path) -> io::Result<Self> {
        let fresh = !path.exists() || std::fs::metadata(path)?.len() == 0;
        let mut file = OpenOptions::new().create(true).append(true).open(path)?;
        if fresh {
            writeln!(file, "{CSV_HEADER}")?;
        }
        Ok(Self { file })
    }

    pub fn append(&mut self, row: &Row) -> io::Result<()> {
        writeln!(self.file, "{}", row.csv())?;
        self.file.flush()
    }
}

impl ProgressSink for CsvLog {
    fn write(&mut self, progress: &Progress) -> io::Result<()> {
        self.append(&progress.row)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eval_window_reports_new_episodes_only() {
        let mut w = EvalWindow::new(10);
        let stats = |e, s| pb::TableStats {
            eval_episodes: e,
            eval_successes: s,
            ..Default::default()
        };
        assert_eq!(
            w.observe(&stats(30, 3)),
            None,
            "the first poll sets the base"
        );
        assert_eq!(w.observe(&stats(35, 8)), None);
        assert_eq!(w.observe(&stats(40, 12)), Some((10, 0.9)));
        assert_eq!(w.observe(&stats(45, 12)), None);
    }
}
