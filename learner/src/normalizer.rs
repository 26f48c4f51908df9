//! Running mean and standard deviation of observations and goals, as baselines'
//! `Normalizer`: sums and counts in f64, std floored at eps, outputs clipped.

use ker_proto::v1 as pb;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Normalizer {
    sum: Vec<f64>,
    sumsq: Vec<f64>,
    count: f64,
    eps: f64,
    clip: f32,
    /// Raw values are clipped to ±clip_raw before anything else.
    clip_raw: f32,
}

impl Normalizer {
    pub fn new(dim: usize, eps: f32, clip: f32, clip_raw: f32) -> Self {
        Self {
            sum: vec![0.0; dim],
            sumsq: vec![0.0; dim],
            count: 0.0,
            eps: eps as f64,
            clip,
            clip_raw,
        }
    }

    pub fn dim(&self) -> usize {
        self.sum.len()
    }

    /// The running sums and the count, as a checkpoint keeps them.
    pub fn sums(&self) -> (&[f64], &[f64], f64) {
        (&self.sum, &self.sumsq, self.count)
    }

    /// These settings with a checkpoint's sums and count (check them with
    /// [`Normalizer::fits`]).
    pub fn with_sums(self, sum: Vec<f64>, sumsq: Vec<f64>, count: f64) -> Self {
        Self {
            sum,
            sumsq,
            count,
            ..self
        }
    }

    /// Whether these statistics (from a checkpoint) are of `dim`-wide rows and consistent.
    pub fn fits(&self, dim: usize) -> bool {
        self.sum.len() == dim
            && self.sumsq.len() == dim
            && self.count.is_finite()
            && self.count >= 0.0
    }

    /// Adds rows of `dim` values to the statistics.
    pub fn update(&mut self, rows: &[f32]) {
        let d = self.dim();
        for row in rows.chunks_exact(d) {
            for (k, &v) in row.iter().enumerate() {
                let v = v.clamp(-self.clip_raw, self.clip_raw) as f64;
                self.sum[k] += v;
                self.sumsq[k] += v * v;
            }
            self.count += 1.0;
        }
    }

    pub fn mean(&self) -> Vec<f32> {
        self.sum
            .iter()
            .map(|s| {
                if self.count > 0.0 {
                    (s / self.count) as f32
                } else {
                    0.0
                }
            })
            .collect()
    }

    pub fn std(&self) -> Vec<f32> {
        (0..self.dim())
            .map(|k| {
                let var = if self.count > 0.0 {
                    let m = self.sum[k] / self.count;
                    self.sumsq[k] / self.count - m * m
                } else {
                    1.0
                };
                var.max(self.eps * self.eps).sqrt() as f32
            })
            .collect()
    }

    /// Normalises rows in place: clip raw, subtract the mean, divide by the std, clip.
    pub fn apply(&self, rows: &mut [f32], mean: &[f32], std: &[f32]) {
        for row in rows.chunks_exact_mut(self.dim()) {
            for ((v, m), s) in row.iter_mut().zip(mean).zip(std) {
                *v =
                    ((v.clamp(-self.clip_raw, self.clip_raw) - m) / s).clamp(-self.clip, self.clip);
            }
        }
    }

    /// The wire form the actors normalise with. (They skip the ±clip_raw clip of raw
    /// values, which never binds on Fetch's observations.)
    pub fn to_proto(&self) -> pb::Normalizer {
        pb::Normalizer {
            mean: self.mean(),
            std: self.std(),
            clip: self.clip,
        }
    }
}

/// Normalised network inputs [o, g] for each set of observation rows, all paired with the
/// same goal rows: one row of `obs.dim() + goal.dim()` values per goal row.
pub fn network_inputs<const N: usize>(
    obs: &Normalizer,
    goal: &Normalizer,
    observations: [&[f32]; N],
    goals: &[f32],
) -> [Vec<f32>; N] {
    let (om, os) = (obs.mean(), obs.std());
    let (gm, gs) = (goal.mean(), goal.std());
    let mut goals = goals.to_vec();
    goal.apply(&mut goals, &gm, &gs);
    observations.map(|rows| {
        let mut o = rows.to_vec();
        obs.apply(&mut o, &om, &os);
        let mut x = Vec::with_capacity(o.len() + goals.len());
        for (orow, grow) in o
            .chunks_exact(obs.dim())
            .zip(goals.chunks_exact(goal.dim()))
        {
            x.extend_from_slice(orow);
            x.extend_from_slice(grow);
        }
        x
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn statistics_follow_the_data_and_outputs_are_clipped() {
        let mut n = Normalizer::new(2, 0.01, 5.0, 200.0);
        n.update(&[1.0, 10.0, 3.0, 10.0]);
        assert_eq!(n.mean(), vec![2.0, 10.0]);
        let std = n.std();
        assert!((std[0] - 1.0).abs() < 1e-6);
        assert_eq!(std[1], 0.01, "a constant input gets the eps floor");
        let mut rows = vec![4.0, 10.5];
        n.apply(&mut rows, &n.mean(), &std);
        assert_eq!(rows, vec![2.0, 5.0]);
    }
}
