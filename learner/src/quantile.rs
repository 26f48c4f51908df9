//! TQC's distributional pieces, as sb3-contrib computes them (Kuznetsov et al. 2020): the
//! truncated mixture of the critics' quantiles that the target is built from, and the
//! quantile Huber loss (κ = 1) that fits each critic's quantiles to it.

use burn::prelude::*;

/// The target's atoms: every critic's quantiles for the next state pooled and sorted, the
/// top `drop_per_critic × critics` dropped. `next` is [rows, critics, quantiles]; the result
/// is [rows, critics · (quantiles − drop_per_critic)].
pub fn truncated(next: Tensor<3>, drop_per_critic: usize) -> Tensor<2> {
    let [rows, critics, quantiles] = next.dims();
    let pooled = next.reshape([rows, critics * quantiles]).sort(1);
    pooled.narrow(1, 0, critics * (quantiles - drop_per_critic))
}

/// The quantile Huber loss of `current` [rows, critics, quantiles] against the atoms
/// `target` [rows, atoms], averaged over rows, critics, quantiles and atoms (sb3-contrib's
/// `quantile_huber_loss(current, target, sum_over_quantiles=False)`): quantile i of
/// (i + ½)/quantiles weighs each pairwise error δ = target − current by |τᵢ − 1{δ < 0}|.
pub fn quantile_huber_loss(current: Tensor<3>, target: Tensor<2>) -> Tensor<1> {
    let [rows, critics, quantiles] = current.dims();
    let [_, atoms] = target.dims();
    let device = current.device();
    let shape = [rows, critics, quantiles, atoms];
    let delta = target.reshape([rows, 1, 1, atoms]).expand(shape)
        - current.reshape([rows, critics, quantiles, 1]).expand(shape);
    let abs = delta.clone().abs();
    // Huber with κ = 1: ½δ² inside [−1, 1], |δ| − ½ outside.
    let inside = abs.clone().clamp_max(1.0);
    let huber = inside.clone().square().mul_scalar(0.5) + (abs - inside);
    let tau: Vec<f32> = (0..quantiles)
        .map(|i| (i as f32 + 0.5) / quantiles as f32)
        .collect();
    let tau = Tensor::<1>::from_data(TensorData::new(tau, [quantiles]), &device)
        .reshape([1, 1, quantiles, 1])
        .expand(shape);
    let below = delta.lower_elem(0.0).float();
    ((tau - below).abs() * huber).mean()
}
