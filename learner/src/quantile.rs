//! TQC's distributional pieces, as sb3-contrib computes them (Kuznetsov et al. 2020): the
//! truncated mixture of the critics' quantiles that the target is built from, and the
//! quantile Huber loss (κ = 1) that fits each critic's quantiles to it.
//!
//! Both work on plain slices, not tensors. The loss pairs every quantile of every critic
//! with every target atom, [rows, critics, quantiles, atoms]: as tensors through autodiff
//! that is a dozen passes over memory of that size, each an op of its own, where one fused
//! loop does the work. Its gradient with respect to the critics' quantiles has a closed
//! form, so the loop returns it with the loss and the critics step through
//! [`QuantileFit::surrogate`].

use burn::prelude::*;

/// The target's atoms: every critic's quantiles for the next state pooled and sorted, the
/// top `drop_per_critic × critics` dropped. `next` is [rows, critics, quantiles] row-major;
/// the result is [rows, critics · (quantiles − drop_per_critic)] row-major.
pub fn truncated(
    next: &[f32],
    critics: usize,
    quantiles: usize,
    drop_per_critic: usize,
) -> Vec<f32> {
    let pooled = critics * quantiles;
    let kept = critics * (quantiles - drop_per_critic);
    let mut atoms = Vec::with_capacity(next.len() / pooled * kept);
    let mut row = Vec::with_capacity(pooled);
    for quantiles in next.chunks_exact(pooled) {
        row.clear();
        row.extend_from_slice(quantiles);
        // torch.sort's order: NaN after every number.
        row.sort_unstable_by(f32::total_cmp);
        atoms.extend_from_slice(&row[..kept]);
    }
    atoms
}

/// The quantile Huber loss of one batch and its gradient with respect to the critics'
/// quantiles.
pub struct QuantileFit {
    pub loss: f32,
    /// ∂loss/∂current, [rows, critics, quantiles] row-major.
    pub grad: Vec<f32>,
}

impl QuantileFit {
    /// A scalar whose gradient with respect to `current` is `grad`: Σ current · grad, the
    /// gradient held constant. Its value is not the loss; [`Self::loss`] is.
    pub fn surrogate(self, current: Tensor<3>) -> Tensor<1> {
        let grad = Tensor::from_data(
            TensorData::new(self.grad, current.dims()),
            &current.device(),
        );
        (current * grad).sum()
    }
}

/// The quantile Huber loss of `current` ([rows, critics, quantiles] = `shape`) against the
/// atoms `target` [rows, atoms], both row-major, averaged over rows, critics, quantiles and
/// atoms (sb3-contrib's `quantile_huber_loss(current, target, sum_over_quantiles=False)`):
/// quantile i of (i + ½)/quantiles weighs each pairwise error δ = target − current by
/// |τᵢ − 1{δ < 0}|. The Huber loss with κ = 1 is ½δ² inside [−1, 1] and |δ| − ½ outside,
/// so each pair adds −weight · clamp(δ, −1, 1) to its quantile's gradient.
pub fn quantile_huber(current: &[f32], shape: [usize; 3], target: &[f32]) -> QuantileFit {
    let [rows, critics, quantiles] = shape;
    let per_row = critics * quantiles;
    debug_assert_eq!(current.len(), rows * per_row);
    let mut grad = vec![0.0; current.len()];
    if rows == 0 || per_row == 0 || target.is_empty() {
        return QuantileFit { loss: 0.0, grad };
    }
    let atoms = target.len() / rows;
    let tau: Vec<f32> = (0..quantiles)
        .map(|i| (i as f32 + 0.5) / quantiles as f32)
        .collect();
    let scale = 1.0 / (current.len() * atoms) as f64;
    let mut total = 0.0f64;
    let rows = current
        .chunks_exact(per_row)
        .zip(grad.chunks_exact_mut(per_row))
        .zip(target.chunks_exact(atoms));
    for ((current, grad), target) in rows {
        for (k, (&c, g)) in current.iter().zip(grad).enumerate() {
            let tau = tau[k % quantiles];
            let (mut loss, mut slope) = (0.0f32, 0.0f32);
            for &y in target {
                let delta = y - c;
                let weight = if delta < 0.0 { 1.0 - tau } else { tau };
                let size = delta.abs();
                let inside = size.min(1.0);
                loss += weight * (0.5 * inside * inside + (size - inside));
                slope += weight * delta.clamp(-1.0, 1.0);
            }
            total += f64::from(loss);
            *g = (-f64::from(slope) * scale) as f32;
        }
    }
    QuantileFit {
        loss: (total * scale) as f32,
        grad,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::rngs::SmallRng;
    use rand::{Rng, SeedableRng};

    /// The loss as tensors, term by term as sb3-contrib writes it, through burn's autodiff:
    /// the fused loop's loss and gradient are held to it.
    fn tensor_loss(current: Tensor<3>, target: Tensor<2>) -> Tensor<1> {
        let [rows, critics, quantiles] = current.dims();
        let [_, atoms] = target.dims();
        let shape = [rows, critics, quantiles, atoms];
        let delta = target.reshape([rows, 1, 1, atoms]).expand(shape)
            - current.reshape([rows, critics, quantiles, 1]).expand(shape);
        let abs = delta.clone().abs();
        let huber = abs
            .clone()
            .greater_elem(1.0)
            .float()
            .mul(abs.clone().sub_scalar(0.5))
            + abs
                .lower_equal_elem(1.0)
                .float()
                .mul(delta.clone().square().mul_scalar(0.5));
        let tau: Vec<f32> = (0..quantiles)
            .map(|i| (i as f32 + 0.5) / quantiles as f32)
            .collect();
        let tau = Tensor::<1>::from_data(TensorData::new(tau, [quantiles]), &delta.device())
            .reshape([1, 1, quantiles, 1])
            .expand(shape);
        let below = delta.lower_elem(0.0).float();
        ((tau - below).abs() * huber).mean()
    }

    fn leaf(values: Vec<f32>, shape: [usize; 3], device: &Device) -> Tensor<3> {
        Tensor::<3>::from_data(TensorData::new(values, shape), device).require_grad()
    }

    fn gradient(of: &Tensor<3>, loss: Tensor<1>) -> Vec<f32> {
        let grads = loss.backward();
        let grad = of.grad(&grads).expect("a gradient");
        grad.into_data().try_to_vec::<f32>().unwrap()
    }

    fn assert_gradient(got: &[f32], want: &[f32], what: &str) {
        assert_eq!(got.len(), want.len(), "{what} gradient's length");
        for (i, (got, want)) in got.iter().zip(want).enumerate() {
            assert!(
                (got - want).abs() <= 1e-5 * want.abs().max(1e-3),
                "{what} gradient {i}: {got} against {want}"
            );
        }
    }

    #[test]
    fn the_fused_loss_and_its_gradient_are_the_tensor_formulas_and_autodiffs() {
        let device = Device::flex().autodiff();
        let mut rng = SmallRng::seed_from_u64(3);
        for (rows, critics, quantiles, atoms) in [(1, 1, 1, 1), (7, 2, 25, 46), (3, 5, 4, 15)] {
            let shape = [rows, critics, quantiles];
            // Errors on both sides of ±1 and of 0, and exact ties (δ = 0).
            let current: Vec<f32> = (0..rows * critics * quantiles)
                .map(|_| rng.random_range(-3.0..3.0))
                .collect();
            let mut target: Vec<f32> = (0..rows * atoms)
                .map(|_| rng.random_range(-3.0..3.0))
                .collect();
            target[0] = current[0];
            let fit = quantile_huber(&current, shape, &target);

            let q = leaf(current.clone(), shape, &device);
            let y = Tensor::<2>::from_data(TensorData::new(target, [rows, atoms]), &device);
            let loss = tensor_loss(q.clone(), y);
            let expect = loss.clone().into_data().try_to_vec::<f32>().unwrap()[0];
            let expect_grad = gradient(&q, loss);
            let at =
                format!("{rows} rows, {critics} critics, {quantiles} quantiles, {atoms} atoms");
            assert!(
                (fit.loss - expect).abs() <= 1e-5 * expect.abs().max(1.0),
                "{at}: loss {} against {expect}",
                fit.loss
            );
            assert_gradient(&fit.grad, &expect_grad, &format!("{at}: the loop's"));

            // The surrogate hands that gradient to the critics' quantiles.
            let q = leaf(current, shape, &device);
            let back = gradient(&q, fit.surrogate(q.clone()));
            assert_gradient(&back, &expect_grad, &format!("{at}: the surrogate's"));
        }
    }

    #[test]
    fn the_target_pools_the_critics_sorts_and_drops_the_top() {
        // Two rows, each critic 1's three quantiles then critic 2's; one dropped per critic.
        let next = [
            [3.0, 1.0, 5.0, 0.0, 4.0, 2.0],
            [-1.0, f32::NAN, 7.0, 6.0, -2.0, 8.0],
        ]
        .concat();
        let atoms = truncated(&next, 2, 3, 1);
        assert_eq!(&atoms[..4], &[0.0, 1.0, 2.0, 3.0]);
        // NaN sorts after every number, as torch.sort puts it, and so is dropped first.
        assert_eq!(&atoms[4..], &[-2.0, -1.0, 6.0, 7.0]);
    }
}
