//! The learner's Prometheus metrics (`learner --metrics-listen ADDR`; the endpoint is
//! `ker_runtime::metrics`): per update, [`UpdateMetrics`], recorded by the trainer's step;
//! per progress row, [`MetricsSink`], one more [`ProgressSink`] beside the CSV and
//! TensorBoard. `docs/operations.md`, "Prometheus metrics", lists the names.

use std::io;
use std::time::Duration;

use metrics::{Counter, Gauge, Histogram, counter, gauge, histogram};

use crate::ddpg::UpdateStats;
use crate::progress::{Progress, ProgressSink};

/// Handles to what every update records (no-ops when no recorder is installed).
pub struct UpdateMetrics {
    updates: Counter,
    batch_wait: Histogram,
    update_time: Histogram,
    critic_loss: Gauge,
    actor_loss: Gauge,
    q_mean: Gauge,
    target_q_mean: Gauge,
    critic_grad_norm: Gauge,
    actor_grad_norm: Gauge,
    policy_version: Gauge,
}

impl UpdateMetrics {
    /// Takes the handles; make it after the recorder is installed.
    pub fn new() -> Self {
        Self {
            updates: counter!("ker_learner_updates_total"),
            batch_wait: histogram!("ker_learner_batch_wait_seconds"),
            update_time: histogram!("ker_learner_update_seconds"),
            critic_loss: gauge!("ker_learner_loss", "net" => "critic"),
            actor_loss: gauge!("ker_learner_loss", "net" => "actor"),
            q_mean: gauge!("ker_learner_q_mean"),
            target_q_mean: gauge!("ker_learner_target_q_mean"),
            critic_grad_norm: gauge!("ker_learner_grad_norm", "net" => "critic"),
            actor_grad_norm: gauge!("ker_learner_grad_norm", "net" => "actor"),
            policy_version: gauge!("ker_learner_policy_version"),
        }
    }

    /// One update: how long it waited for its batch and computed, its losses, and the
    /// policy version the actors are offered after it.
    pub fn record(&self, wait: Duration, compute: Duration, s: &UpdateStats, version: u64) {
        self.updates.increment(1);
        self.batch_wait.record(wait.as_secs_f64());
        self.update_time.record(compute.as_secs_f64());
        self.critic_loss.set(s.critic_loss as f64);
        self.actor_loss.set(s.actor_loss as f64);
        self.q_mean.set(s.q_mean as f64);
        self.target_q_mean.set(s.target_q_mean as f64);
        self.critic_grad_norm.set(s.critic_grad_norm as f64);
        self.actor_grad_norm.set(s.actor_grad_norm as f64);
        // SAC/TQC only, registered on their first update: a DDPG learner exposes no α.
        if let (Some(alpha), Some(log_prob)) = (s.alpha, s.log_prob_mean) {
            gauge!("ker_learner_entropy_alpha").set(alpha as f64);
            gauge!("ker_learner_entropy_log_prob_mean").set(log_prob as f64);
        }
        self.policy_version.set(version as f64);
    }
}

impl Default for UpdateMetrics {
    fn default() -> Self {
        Self::new()
    }
}

/// The progress row's figures as gauges: what the learner saw of the replay server at
/// its last row.
pub struct MetricsSink;

impl ProgressSink for MetricsSink {
    fn write(&mut self, p: &Progress) -> io::Result<()> {
        let r = &p.row;
        gauge!("ker_learner_env_steps").set(r.env_steps as f64);
        gauge!("ker_learner_updates_per_second").set(r.updates_per_s);
        gauge!("ker_learner_samples_per_insert").set(r.samples_per_insert);
        gauge!("ker_learner_batch_wait_fraction").set(r.wait_fraction);
        gauge!("ker_learner_train_success_rate").set(r.train_success);
        if let Some(s) = r.eval_success {
            gauge!("ker_learner_eval_success_rate").set(s);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use metrics_exporter_prometheus::PrometheusBuilder;

    use super::*;

    /// What one update of these stats leaves on a fresh /metrics page.
    fn page_after(stats: UpdateStats) -> String {
        let recorder = PrometheusBuilder::new().build_recorder();
        let handle = recorder.handle();
        metrics::with_local_recorder(&recorder, || {
            UpdateMetrics::new().record(Duration::ZERO, Duration::ZERO, &stats, 1)
        });
        handle.render()
    }

    #[test]
    fn only_sac_and_tqc_expose_the_entropy_figures() {
        let ddpg = UpdateStats {
            critic_loss: 0.5,
            ..UpdateStats::default()
        };
        let page = page_after(ddpg);
        assert!(
            page.contains("ker_learner_loss{net=\"critic\"} 0.5"),
            "{page}"
        );
        assert!(!page.contains("entropy"), "a DDPG learner has no α: {page}");
        let sac = UpdateStats {
            alpha: Some(0.25),
            log_prob_mean: Some(-1.5),
            ..ddpg
        };
        let page = page_after(sac);
        assert!(page.contains("ker_learner_entropy_alpha 0.25"), "{page}");
        assert!(
            page.contains("ker_learner_entropy_log_prob_mean -1.5"),
            "{page}"
        );
    }
}
