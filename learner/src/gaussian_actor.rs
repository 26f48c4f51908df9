//! SAC's and TQC's actor, a squashed Gaussian policy as Stable-Baselines3 builds it: ReLU
//! hidden layers feed two linear heads, the mean m and the log standard deviation (clamped
//! to a range); a sample is a = tanh(m + σ·ε), ε ~ N(0, I), whose log-density is the
//! Gaussian's less Σ log(1 − a² + 10⁻⁶) (SB3's `SquashedDiagGaussianDistribution`); the
//! deterministic action, the one evaluation runs, is tanh(m).
//!
//! The mean head is the last layer of `body`, so the deterministic policy is an MLP of the
//! same wire layout as DDPG's actor (ReLU layers, tanh at the end), and the log-std head is
//! one more layer on the last hidden output.

use burn::module::Module;
use burn::optim::GradientsParams;
use burn::prelude::*;
use burn::tensor::activation::tanh;
use ker_proto::v1 as pb;

use crate::networks::{Mlp, grad_norm};

/// SB3's ε inside the squashing correction's log, so that a saturated action has a finite
/// density.
const SQUASH_EPS: f32 = 1e-6;
/// ½·ln(2π), the Gaussian density's constant per dimension.
const HALF_LN_2PI: f32 = 0.918_938_5;

#[derive(Module, Debug)]
pub struct GaussianActor {
    /// Hidden layers, then the mean head.
    pub body: Mlp,
    /// One layer from the last hidden output to the log standard deviations.
    pub log_std: Mlp,
}

/// Actions sampled for a batch, with their log-densities.
pub struct Sample {
    /// [rows, action], in (−1, 1).
    pub actions: Tensor<2>,
    /// [rows, 1].
    pub log_prob: Tensor<2>,
}

impl GaussianActor {
    pub fn new(
        inputs: usize,
        hidden: usize,
        layers: usize,
        actions: usize,
        device: &Device,
    ) -> Self {
        Self {
            body: Mlp::new(inputs, hidden, layers, actions, device),
            log_std: Mlp::new(hidden, hidden, 0, actions, device),
        }
    }

    /// Actions for `x` with the noise `eps` ([rows, action] standard normal draws), and
    /// their log-densities under the policy.
    pub fn sample(&self, x: Tensor<2>, eps: Tensor<2>, log_std_range: (f32, f32)) -> Sample {
        let h = self.body.features(x);
        let mean = self.body.output_layer().forward(h.clone());
        let log_std = self
            .log_std
            .forward(h)
            .clamp(log_std_range.0, log_std_range.1);
        let gaussian = mean + log_std.clone().exp() * eps.clone();
        let actions = tanh(gaussian);
        let density = (eps.square().mul_scalar(-0.5) - log_std).sub_scalar(HALF_LN_2PI);
        let squash = (actions.clone().square().neg().add_scalar(1.0 + SQUASH_EPS)).log();
        let log_prob = (density - squash).sum_dim(1);
        Sample { actions, log_prob }
    }

    /// The deterministic action tanh(m).
    pub fn mean_action(&self, x: Tensor<2>) -> Tensor<2> {
        tanh(self.body.forward(x))
    }

    pub fn grad_norm(&self, grads: &GradientsParams) -> f32 {
        grad_norm(&[self.body.clone(), self.log_std.clone()], grads)
    }

    /// The log-std head in the wire layout (identity activation: the actors clamp it).
    pub fn log_std_proto(&self) -> pb::Layer {
        let mut layer = self.log_std.to_proto_layers().remove(0);
        layer.activation = pb::Activation::Identity as i32;
        layer
    }
}
