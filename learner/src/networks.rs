//! The actor and critic MLPs: `layers` hidden ReLU layers of `hidden` units and a linear
//! output; DDPG's actor ends in tanh. [`Ensemble`]: SAC's and TQC's critics, several MLPs
//! trained by one optimiser.

use burn::module::{Param, ParamId};
use burn::nn::{Initializer, Linear, LinearConfig};
use burn::optim::GradientsParams;
use burn::prelude::*;
use burn::tensor::activation::{relu, tanh};
use ker_proto::v1 as pb;
use serde::{Deserialize, Serialize};

#[derive(Module, Debug)]
pub struct Mlp {
    pub layers: Vec<Linear>,
}

impl Mlp {
    /// Glorot-uniform weights and zero biases, as the TensorFlow dense layers baselines
    /// builds (`tf.layers.dense` with a Xavier kernel initialiser and its default zero bias
    /// initialiser). burn's `Linear` would give the biases the weights' initialiser.
    pub fn new(
        inputs: usize,
        hidden: usize,
        layers: usize,
        outputs: usize,
        device: &Device,
    ) -> Self {
        let mut sizes = vec![inputs];
        sizes.extend(std::iter::repeat_n(hidden, layers));
        sizes.push(outputs);
        let layers = sizes
            .windows(2)
            .map(|w| Linear {
                bias: Some(Initializer::Zeros.init([w[1]], device)),
                ..LinearConfig::new(w[0], w[1])
                    .with_initializer(Initializer::XavierUniform { gain: 1.0 })
                    .with_bias(false)
                    .init(device)
            })
            .collect();
        Self { layers }
    }

    /// ReLU between layers; the output is linear.
    pub fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        self.output_layer().forward(self.features(x))
    }

    /// The last hidden layer's output: every layer but the last, each followed by ReLU.
    pub fn features(&self, x: Tensor<2>) -> Tensor<2> {
        let hidden = &self.layers[..self.layers.len() - 1];
        hidden.iter().fold(x, |x, l| relu(l.forward(x)))
    }

    pub fn output_layer(&self) -> &Linear {
        self.layers.last().expect("an MLP has an output layer")
    }

    /// The actor's action: tanh of the output, times max_u.
    pub fn act(&self, x: Tensor<2>, max_u: f32) -> Tensor<2> {
        tanh(self.forward(x)).mul_scalar(max_u)
    }

    /// target ← polyak·target + (1 − polyak)·source, parameter by parameter.
    pub fn polyak_from(self, source: &Mlp, polyak: f32) -> Mlp {
        let source = source.valid();
        let mix = |t: Tensor<2>, s: Tensor<2>| t.mul_scalar(polyak) + s.mul_scalar(1.0 - polyak);
        let mix1 = |t: Tensor<1>, s: Tensor<1>| t.mul_scalar(polyak) + s.mul_scalar(1.0 - polyak);
        let layers = self
            .layers
            .into_iter()
            .zip(source.layers)
            .map(|(t, s)| Linear {
                weight: t.weight.map(|w| mix(w, s.weight.val())),
                bias: match (t.bias, s.bias) {
                    (Some(tb), Some(sb)) => Some(tb.map(|b| mix1(b, sb.val()))),
                    (tb, _) => tb,
                },
            })
            .collect();
        Mlp { layers }
    }

    /// The layers in the wire layout: weight [inputs, outputs] row-major, ReLU between,
    /// tanh at the end (the actor).
    pub fn to_proto_layers(&self) -> Vec<pb::Layer> {
        let last = self.layers.len() - 1;
        self.layers
            .iter()
            .enumerate()
            .map(|(i, l)| {
                let [inputs, outputs] = l.weight.val().dims();
                pb::Layer {
                    inputs: inputs as u32,
                    outputs: outputs as u32,
                    weight: floats(l.weight.val()),
                    bias: l
                        .bias
                        .as_ref()
                        .map_or_else(|| vec![0.0; outputs], |b| floats(b.val())),
                    activation: if i < last {
                        pb::Activation::Relu
                    } else {
                        pb::Activation::Tanh
                    } as i32,
                }
            })
            .collect()
    }

    /// The L2 norm of this network's gradients in `grads`, over every weight and bias;
    /// summed on the device, read back once.
    pub fn grad_norm(&self, grads: &GradientsParams) -> f32 {
        grad_norm(std::slice::from_ref(self), grads)
    }

    /// The sum of squares of this network's gradients, on the device.
    fn grad_squares(&self, grads: &GradientsParams) -> Option<Tensor<1>> {
        let squares = self.layers.iter().flat_map(|l| {
            let w = grads.get::<2>(l.weight.id).map(|g| g.square().sum());
            let b = l
                .bias
                .as_ref()
                .and_then(|b| grads.get::<1>(b.id))
                .map(|g| g.square().sum());
            [w, b].into_iter().flatten()
        });
        squares.reduce(|a, b| a + b)
    }

    /// Every parameter with its id (the optimiser's state is keyed by it), for checkpoints.
    pub fn export(&self) -> Vec<LayerParams> {
        self.layers
            .iter()
            .map(|l| {
                let bias = l.bias.as_ref().expect("layers are built with a bias");
                LayerParams {
                    weight_id: l.weight.id.val(),
                    weight: floats(l.weight.val()),
                    bias_id: bias.id.val(),
                    bias: floats(bias.val()),
                }
            })
            .collect()
    }

    /// The inverse of [`Mlp::export`]; shapes must match this network's.
    pub fn import(self, params: &[LayerParams], device: &Device) -> Result<Mlp, ImportError> {
        if params.len() != self.layers.len() {
            return Err(ImportError::Layers {
                checkpoint: params.len(),
                network: self.layers.len(),
            });
        }
        let layers = self
            .layers
            .iter()
            .zip(params)
            .map(|(l, p)| {
                let [i, o] = l.weight.val().dims();
                if p.weight.len() != i * o || p.bias.len() != o {
                    return Err(ImportError::Shape {
                        inputs: i,
                        outputs: o,
                        weights: p.weight.len(),
                        biases: p.bias.len(),
                    });
                }
                let mut weight = Param::from_tensor(Tensor::from_data(
                    TensorData::new(p.weight.clone(), [i, o]),
                    device,
                ));
                weight.id = ParamId::from(p.weight_id);
                let mut bias = Param::from_tensor(Tensor::from_data(
                    TensorData::new(p.bias.clone(), [o]),
                    device,
                ));
                bias.id = ParamId::from(p.bias_id);
                Ok(Linear {
                    weight,
                    bias: Some(bias),
                })
            })
            .collect::<Result<_, _>>()?;
        Ok(Mlp { layers })
    }
}

/// The L2 norm of the gradients in `grads` over every parameter of `networks`.
pub fn grad_norm(networks: &[Mlp], grads: &GradientsParams) -> f32 {
    networks
        .iter()
        .filter_map(|n| n.grad_squares(grads))
        .reduce(|a, b| a + b)
        .map_or(0.0, |total| scalar(total).sqrt())
}

/// Critics that train together under one optimiser: SAC's twin Q networks, TQC's
/// quantile critics. Each member sees the same input.
#[derive(Module, Debug)]
pub struct Ensemble {
    pub members: Vec<Mlp>,
}

impl Ensemble {
    pub fn new(
        count: usize,
        inputs: usize,
        hidden: usize,
        layers: usize,
        outputs: usize,
        device: &Device,
    ) -> Self {
        Self {
            members: (0..count)
                .map(|_| Mlp::new(inputs, hidden, layers, outputs, device))
                .collect(),
        }
    }

    /// Each member's output, stacked: [rows, members, outputs].
    pub fn forward(&self, x: Tensor<2>) -> Tensor<3> {
        let outputs = self.members.iter().map(|m| m.forward(x.clone())).collect();
        Tensor::stack(outputs, 1)
    }

    pub fn polyak_from(self, source: &Ensemble, polyak: f32) -> Ensemble {
        Ensemble {
            members: self
                .members
                .into_iter()
                .zip(&source.members)
                .map(|(t, s)| t.polyak_from(s, polyak))
                .collect(),
        }
    }

    pub fn grad_norm(&self, grads: &GradientsParams) -> f32 {
        grad_norm(&self.members, grads)
    }
}

/// Why saved parameters do not fit a network.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ImportError {
    #[error("{checkpoint} layers in the checkpoint, {network} in the network")]
    Layers { checkpoint: usize, network: usize },
    #[error("a layer of {inputs}x{outputs} cannot take {weights} weights and {biases} biases")]
    Shape {
        inputs: usize,
        outputs: usize,
        weights: usize,
        biases: usize,
    },
}

/// One layer's parameters as a checkpoint stores them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LayerParams {
    pub weight_id: u64,
    /// inputs × outputs, row-major.
    pub weight: Vec<f32>,
    pub bias_id: u64,
    pub bias: Vec<f32>,
}

fn floats<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data()
        .try_to_vec::<f32>()
        .expect("float tensors hold f32")
}

/// The one value of a one-element tensor.
pub(crate) fn scalar(t: Tensor<1>) -> f32 {
    t.into_data().try_to_vec::<f32>().expect("f32 scalar")[0]
}
