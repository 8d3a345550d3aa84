//! Training-mode BatchNorm over `[N, C, H, W]` as one burn operation on the flex CPU backend.
//!
//! burn 0.22 computes batch statistics and their gradients through `swap_dims(0, 1)` and
//! reshapes, which copy the whole activation several times per step; with BatchNorm on, those
//! copies cost more than every convolution together. Here each channel's statistics take two
//! passes over its `N` planes (the mean, then the centred squares; eight f32 lanes per plane, f64
//! across planes, in a fixed order), and the backward is the closed form
//!
//! `dx = γ·σ⁻¹·(dy − mean(dy) − x̂·mean(dy·x̂))`, `dγ = Σ dy·x̂`, `dβ = Σ dy`
//!
//! with `x̂ = (x − μ)·σ⁻¹` and `σ²` the biased batch variance, as in burn. [`batch_norm`] also
//! updates the running statistics the way burn-nn's `BatchNorm` does, and falls back to
//! `BatchNorm::forward` in evaluation mode and on every other device.
use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::backend::{
    Autodiff, AutodiffBackend, Backend, Dispatch, Flex, TensorMetadata, backend_extension,
};
use burn::nn::BatchNorm;
use burn::prelude::*;
use rayon::prelude::*;

use crate::conv::{f32_data, flex, on_flex};

/// `Σ f(xᵢ)` over a plane in eight independent f32 lanes (vectorizes; one dependency chain per
/// lane instead of one for the whole plane).
fn lane_sum(xs: &[f32], f: impl Fn(f32) -> f32) -> f64 {
    let mut acc = [0.0f32; 8];
    let chunks = xs.chunks_exact(8);
    let rest: f32 = chunks.remainder().iter().map(|&v| f(v)).sum();
    for ch in chunks {
        for (a, &v) in acc.iter_mut().zip(ch) {
            *a += f(v);
        }
    }
    acc.iter().map(|&a| a as f64).sum::<f64>() + rest as f64
}

/// `(Σ aᵢ, Σ aᵢ·bᵢ)` over two planes of equal length, in eight f32 lanes.
fn lane_sum2(a: &[f32], b: &[f32], shift: f32) -> (f64, f64) {
    let (mut s1, mut s2) = ([0.0f32; 8], [0.0f32; 8]);
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let (mut r1, mut r2) = (0.0f32, 0.0f32);
    for (&x, &y) in ca.remainder().iter().zip(cb.remainder()) {
        r1 += x;
        r2 += x * (y - shift);
    }
    for (xa, xb) in ca.zip(cb) {
        for l in 0..8 {
            s1[l] += xa[l];
            s2[l] += xa[l] * (xb[l] - shift);
        }
    }
    let tot = |s: [f32; 8], r: f32| s.iter().map(|&v| v as f64).sum::<f64>() + r as f64;
    (tot(s1, r1), tot(s2, r2))
}

/// Per-channel batch statistics of `x` (`[N, C, P]` with `P = H·W` pixels per plane): the mean
/// and the biased variance, each `[C]`. Planes are summed in f32 lanes, planes into f64, in
/// image order.
fn stats(x: &[f32], n: usize, c: usize, p: usize) -> (Vec<f32>, Vec<f32>) {
    let count = (n * p) as f64;
    (0..c)
        .into_par_iter()
        .map(|ch| {
            let planes = || (0..n).map(move |i| &x[(i * c + ch) * p..][..p]);
            let sum: f64 = planes().map(|pl| lane_sum(pl, |v| v)).sum();
            let mean = (sum / count) as f32;
            let sq: f64 = planes()
                .map(|pl| lane_sum(pl, |v| (v - mean) * (v - mean)))
                .sum();
            (mean, (sq / count) as f32)
        })
        .unzip()
}

/// `1 / sqrt(var + eps)` per channel.
fn inv_std(var: &[f32], eps: f64) -> Vec<f32> {
    var.iter()
        .map(|&v| (1.0 / (v as f64 + eps).sqrt()) as f32)
        .collect()
}

/// Forward: `y = γ·(x − μ)·σ⁻¹ + β` per channel, for `x` `[N, C, P]`.
fn normalize(
    x: &[f32],
    c: usize,
    p: usize,
    mean: &[f32],
    istd: &[f32],
    gamma: &[f32],
    beta: &[f32],
) -> Vec<f32> {
    let mut y = vec![0.0f32; x.len()];
    y.par_chunks_mut(p)
        .zip(x.par_chunks(p))
        .enumerate()
        .for_each(|(plane, (yp, xp))| {
            let ch = plane % c;
            let scale = gamma[ch] * istd[ch];
            let shift = beta[ch] - mean[ch] * scale;
            for (o, &v) in yp.iter_mut().zip(xp) {
                *o = v * scale + shift;
            }
        });
    y
}

/// Gradients of [`normalize`] with batch statistics: `(dx, dγ, dβ)`.
fn normalize_backward(
    x: &[f32],
    dy: &[f32],
    (n, c, p): (usize, usize, usize),
    mean: &[f32],
    istd: &[f32],
    gamma: &[f32],
) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    // Per channel: Σ dy and Σ dy·x̂, in image order.
    let (dbeta, dgamma): (Vec<f32>, Vec<f32>) = (0..c)
        .into_par_iter()
        .map(|ch| {
            let (mut sd, mut sdx) = (0.0f64, 0.0f64);
            for i in 0..n {
                let off = (i * c + ch) * p;
                let (a, b) = lane_sum2(&dy[off..off + p], &x[off..off + p], mean[ch]);
                sd += a;
                sdx += b;
            }
            (sd as f32, (sdx * istd[ch] as f64) as f32)
        })
        .unzip();
    let count = (n * p) as f32;
    let mut dx = vec![0.0f32; x.len()];
    dx.par_chunks_mut(p).enumerate().for_each(|(plane, dxp)| {
        let ch = plane % c;
        let off = plane * p;
        let (xp, dp) = (&x[off..off + p], &dy[off..off + p]);
        let k = gamma[ch] * istd[ch];
        let mdy = dbeta[ch] / count;
        let mdyx = dgamma[ch] / count;
        for ((o, &v), &d) in dxp.iter_mut().zip(xp).zip(dp) {
            let xhat = (v - mean[ch]) * istd[ch];
            *o = k * (d - mdy - xhat * mdyx);
        }
    });
    (dx, dgamma, dbeta)
}

/// `[N, C, P]` of a 4-D (or any ≥ 2-D) flex tensor.
fn dims(x: &FlexTensor) -> (usize, usize, usize) {
    let s = x.shape();
    let (n, c) = (s[0], s[1]);
    (n, c, s.num_elements() / (n * c).max(1))
}

/// Train-mode forward on flex tensors: `(y, mean, var)`.
fn flex_forward(
    x: &FlexTensor,
    gamma: &FlexTensor,
    beta: &FlexTensor,
    eps: f64,
) -> (FlexTensor, Vec<f32>, Vec<f32>) {
    let (n, c, p) = dims(x);
    let xd = f32_data(x);
    let (mean, var) = stats(&xd, n, c, p);
    let y = normalize(
        &xd,
        c,
        p,
        &mean,
        &inv_std(&var, eps),
        &f32_data(gamma),
        &f32_data(beta),
    );
    (flex(y, x.shape().to_vec()), mean, var)
}

/// Training-mode BatchNorm, implemented for burn-flex and its autodiff wrapper.
#[backend_extension(Flex, Autodiff)]
pub trait BatchNormOps: Backend {
    /// Normalize with the batch statistics: `(y, mean, var)`.
    ///
    /// # Shapes
    /// - `x`: `[N, C, …]`, `gamma`, `beta`: `[C]`
    /// - `y`: like `x`; `mean`, `var` (biased): `[C]`
    fn batch_norm_train(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        eps: f64,
    ) -> (FloatTensor<Self>, FloatTensor<Self>, FloatTensor<Self>);
}

impl BatchNormOps for Flex {
    fn batch_norm_train(
        x: FlexTensor,
        gamma: FlexTensor,
        beta: FlexTensor,
        eps: f64,
    ) -> (FlexTensor, FlexTensor, FlexTensor) {
        let c = gamma.shape()[0];
        let (y, mean, var) = flex_forward(&x, &gamma, &beta, eps);
        (y, flex(mean, vec![c]), flex(var, vec![c]))
    }
}

/// Backward step of [`BatchNormOps::batch_norm_train`] on autodiff flex tensors.
#[derive(Debug)]
struct BatchNormBackward;

impl Backward<Flex, 3> for BatchNormBackward {
    /// Input, γ, batch mean, batch σ⁻¹.
    type State = (FlexTensor, FlexTensor, Vec<f32>, Vec<f32>);

    fn backward(self, ops: Ops<Self::State, 3>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [node_x, node_gamma, node_beta] = ops.parents;
        let dy = grads.consume::<Flex>(&ops.node);
        let (x, gamma, mean, istd) = ops.state;
        let d = dims(&x);
        let (dx, dgamma, dbeta) = normalize_backward(
            &f32_data(&x),
            &f32_data(&dy),
            d,
            &mean,
            &istd,
            &f32_data(&gamma),
        );
        if let Some(node) = node_x {
            grads.register::<Flex>(node.id, flex(dx, x.shape().to_vec()));
        }
        if let Some(node) = node_gamma {
            grads.register::<Flex>(node.id, flex(dgamma, vec![d.1]));
        }
        if let Some(node) = node_beta {
            grads.register::<Flex>(node.id, flex(dbeta, vec![d.1]));
        }
    }
}

impl<C: CheckpointStrategy> BatchNormOps for Autodiff<Flex, C> {
    fn batch_norm_train(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        eps: f64,
    ) -> (FloatTensor<Self>, FloatTensor<Self>, FloatTensor<Self>) {
        let ch = gamma.primitive().shape()[0];
        let (y, mean, var) = flex_forward(x.primitive(), gamma.primitive(), beta.primitive(), eps);
        let stat = |v: &[f32]| Self::from_inner(flex(v.to_vec(), vec![ch]));
        let (mean_t, var_t) = (stat(&mean), stat(&var));
        let y = match BatchNormBackward
            .prepare::<C>([x.node(), gamma.node(), beta.node()])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => {
                let state = (
                    x.primitive().clone(),
                    gamma.primitive().clone(),
                    mean,
                    inv_std(&var, eps),
                );
                prep.finish(state, y)
            }
            OpsKind::UnTracked(prep) => prep.finish(y),
        };
        (y, mean_t, var_t)
    }
}

/// `bn.forward(x)` with this module's kernels in training mode on burn-flex (batch statistics,
/// running statistics updated like burn-nn's `BatchNorm`); `bn.forward(x)` itself otherwise.
///
/// # Shapes
/// - `x`: `[N, C, H, W]` → same
pub fn batch_norm(bn: &BatchNorm, x: Tensor<4>) -> Tensor<4> {
    let device = x.device();
    if !(device.is_autodiff() && bn.training.is_enabled() && on_flex(&x)) {
        return bn.forward(x);
    }
    let (y, mean, var) = <Dispatch as BatchNormOps>::batch_norm_train(
        x.into_dispatch(),
        bn.gamma.val().into_dispatch(),
        bn.beta.val().into_dispatch(),
        bn.epsilon,
    );
    let (mean, var) = (
        Tensor::<1>::from_dispatch(mean),
        Tensor::<1>::from_dispatch(var),
    );
    let m = bn.momentum;
    let running_mean = bn.running_mean.value_sync().to_device(&device);
    let running_var = bn.running_var.value_sync().to_device(&device);
    bn.running_mean.update(
        running_mean
            .mul_scalar(1.0 - m)
            .add(mean.detach().mul_scalar(m))
            .detach(),
    );
    bn.running_var.update(
        running_var
            .mul_scalar(1.0 - m)
            .add(var.detach().mul_scalar(m))
            .detach(),
    );
    Tensor::from_dispatch(y)
}

#[cfg(test)]
mod tests {
    use burn::module::Param;
    use burn::nn::BatchNormConfig;
    use burn::tensor::Distribution;

    use super::*;
    use crate::conv::tests::{assert_close, values};

    /// Output, gradients and running statistics match burn-nn's BatchNorm after two training
    /// steps (so the running statistics have been blended twice).
    #[test]
    fn fused_batch_norm_matches_burn() {
        let device = Device::flex().autodiff();
        // Two separate layers (a clone would share the running statistics), non-trivial γ and β.
        let layer = || {
            let bn = BatchNormConfig::new(5).init(&device);
            let param = |v: [f32; 5]| Param::from_tensor(Tensor::<1>::from_floats(v, &device));
            BatchNorm {
                gamma: param([1.5, 0.7, 1.2, 0.4, 2.0]),
                beta: param([-0.3, 0.1, 0.0, 0.5, -1.0]),
                ..bn
            }
        };
        let (bn, bn_ref) = (layer(), layer());
        device.seed(3);
        let w = Tensor::<4>::random([4, 5, 7, 6], Distribution::Normal(0.0, 1.0), &device);
        for step in 0..2 {
            let x = Tensor::<4>::random([4, 5, 7, 6], Distribution::Normal(1.0, 2.0), &device)
                .require_grad();
            let ours = batch_norm(&bn, x.clone());
            let theirs = bn_ref.forward(x.clone());
            assert_close(
                &values(ours.clone()),
                &values(theirs.clone()),
                1e-5,
                "forward",
            );
            let g1 = (ours * w.clone()).sum().backward();
            let g2 = (theirs * w.clone()).sum().backward();
            let grad = |t: &Tensor<4>, g| values(t.grad(g).expect("an input gradient"));
            assert_close(&grad(&x, &g1), &grad(&x, &g2), 1e-4, "dx");
            let pgrad = |t: Tensor<1>, g| values(t.grad(g).expect("a parameter gradient"));
            assert_close(
                &pgrad(bn.gamma.val(), &g1),
                &pgrad(bn_ref.gamma.val(), &g2),
                1e-4,
                "dgamma",
            );
            assert_close(
                &pgrad(bn.beta.val(), &g1),
                &pgrad(bn_ref.beta.val(), &g2),
                1e-5,
                "dbeta",
            );
            let rm = (
                values(bn.running_mean.value()),
                values(bn_ref.running_mean.value()),
            );
            assert_close(&rm.0, &rm.1, 1e-5, &format!("running mean, step {step}"));
            let rv = (
                values(bn.running_var.value()),
                values(bn_ref.running_var.value()),
            );
            assert_close(&rv.0, &rv.1, 1e-5, &format!("running var, step {step}"));
        }
    }
}
