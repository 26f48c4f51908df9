//! The actor and critic MLPs: `layers` hidden ReLU layers of `hidden` units and a linear
//! output; the actor ends in tanh.

use burn::nn::{Initializer, Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::{relu, tanh};
use ker_proto::v1 as pb;

#[derive(Module, Debug)]
pub struct Mlp {
    pub layers: Vec<Linear>,
}

impl Mlp {
    /// Glorot-uniform weights, as TensorFlow's dense layers that baselines used.
    pub fn new(inputs: usize, hidden: usize, layers: usize, outputs: usize, device: &Device) -> Self {
        let mut sizes = vec![inputs];
        sizes.extend(std::iter::repeat_n(hidden, layers));
        sizes.push(outputs);
        let layers = sizes
            .windows(2)
            .map(|w| LinearConfig::new(w[0], w[1]).with_initializer(Initializer::XavierUniform { gain: 1.0 }).init(device))
            .collect();
        Self { layers }
    }

    /// ReLU between layers; the output is linear.
    pub fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        let last = self.layers.len() - 1;
        self.layers.iter().enumerate().fold(x, |x, (i, l)| if i < last { relu(l.forward(x)) } else { l.forward(x) })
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
                    bias: l.bias.as_ref().map_or_else(|| vec![0.0; outputs], |b| floats(b.val())),
                    activation: if i < last { pb::Activation::Relu } else { pb::Activation::Tanh } as i32,
                }
            })
            .collect()
    }

    /// Every parameter as (weight, bias) float vectors, for checkpoints.
    pub fn export(&self) -> Vec<(Vec<f32>, Vec<f32>)> {
        self.layers.iter().map(|l| (floats(l.weight.val()), l.bias.as_ref().map_or_else(Vec::new, |b| floats(b.val())))).collect()
    }

    /// The inverse of [`Mlp::export`]; shapes must match this network's.
    pub fn import(self, params: &[(Vec<f32>, Vec<f32>)], device: &Device) -> Result<Mlp, String> {
        if params.len() != self.layers.len() {
            return Err(format!("{} layers in the checkpoint, {} in the network", params.len(), self.layers.len()));
        }
        let layers = self
            .layers
            .into_iter()
            .zip(params)
            .map(|(l, (w, b))| {
                let [i, o] = l.weight.val().dims();
                if w.len() != i * o || b.len() != o {
                    return Err(format!("a layer of {i}x{o} cannot take {} weights and {} biases", w.len(), b.len()));
                }
                Ok(Linear {
                    weight: l.weight.map(|_| Tensor::from_data(TensorData::new(w.clone(), [i, o]), device)),
                    bias: l.bias.map(|p| p.map(|_| Tensor::from_data(TensorData::new(b.clone(), [o]), device))),
                })
            })
            .collect::<Result<_, _>>()?;
        Ok(Mlp { layers })
    }
}

fn floats<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().expect("float tensors hold f32")
}
