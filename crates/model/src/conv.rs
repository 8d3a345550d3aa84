//! Convolution + bias + ReLU as one burn operation on the flex CPU backend: per-image im2col and
//! a faer GEMM forward, and a hand-written backward, parallel over the batch.
//!
//! burn-flex 0.22 runs FusionNet's convolutions at about 13 GFLOP/s on this machine, and
//! differentiates the weight through a convolution whose kernel is the output gradient. This
//! path computes, per image `i` (`colᵢ` = im2col of `xᵢ`, `K = C_in·k·k` rows):
//! - forward: `yᵢ = relu(W·colᵢ + b)`, `W` as `[C_out, K]`;
//! - backward: `dzᵢ = dyᵢ·[yᵢ > 0]`, `dW = Σᵢ dzᵢ·colᵢᵀ`, `db = Σᵢ Σ dzᵢ`,
//!   `dxᵢ = col2im(Wᵀ·dzᵢ)` (skipped when `x` needs no gradient, e.g. the input image).
//!
//! Sums over the batch run in image order after the parallel part, so results do not depend on
//! the thread count or on scheduling. [`conv_relu`] picks this path for flex tensors and falls
//! back to burn's `conv2d` + `relu` on every other device (the ONNX export's capture device,
//! CUDA, wgpu).
use std::borrow::Cow;

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::backend::{
    Autodiff, Backend, Dispatch, DispatchDevice, Flex, TensorMetadata, backend_extension,
};
use burn::nn::PaddingConfig2d;
use burn::nn::conv::Conv2d;
use burn::prelude::*;
use burn::tensor::TensorData;
use burn::tensor::activation::relu;
use faer::linalg::matmul::matmul;
use faer::{Accum, MatMut, MatRef, Par};
use rayon::prelude::*;

/// Geometry of a square convolution (kernel `k`×`k`, one stride and one padding for both axes).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct ConvGeom {
    /// Input channels.
    pub(crate) c_in: usize,
    /// Output channels.
    pub(crate) c_out: usize,
    /// Kernel side, pixels.
    pub(crate) k: usize,
    /// Stride, pixels.
    pub(crate) stride: usize,
    /// Zero padding on each side, pixels.
    pub(crate) pad: usize,
    /// Input height, pixels.
    pub(crate) h: usize,
    /// Input width, pixels.
    pub(crate) w: usize,
}

impl ConvGeom {
    /// Output height, pixels.
    pub(crate) fn ho(&self) -> usize {
        (self.h + 2 * self.pad - self.k) / self.stride + 1
    }

    /// Output width, pixels.
    pub(crate) fn wo(&self) -> usize {
        (self.w + 2 * self.pad - self.k) / self.stride + 1
    }

    /// Rows of the im2col matrix, `C_in·k·k`.
    fn rows(&self) -> usize {
        self.c_in * self.k * self.k
    }

    /// Output pixels per channel, `Ho·Wo` (columns of the im2col matrix).
    fn cols(&self) -> usize {
        self.ho() * self.wo()
    }

    /// For kernel offset `kk` along an axis of `len` input pixels and `out` output pixels: the
    /// first and one-past-last output index whose input index `o·stride + kk − pad` is inside.
    fn valid(&self, kk: usize, len: usize, out: usize) -> (usize, usize) {
        let (s, p) = (self.stride, self.pad);
        let lo = if kk >= p { 0 } else { (p - kk).div_ceil(s) };
        // o·s + kk − p ≤ len − 1  ⇔  o ≤ (len − 1 + p − kk) / s
        let hi = if len + p > kk {
            ((len - 1 + p - kk) / s + 1).min(out)
        } else {
            0
        };
        (lo.min(hi), hi)
    }
}

/// Phase planes of one image: `planes[((c·s + q)·H + y)·pw + j] = x[c, y, s·j + q]` for the
/// `s = stride` column phases `q`, `pw = ⌈W / s⌉` (entries past the row end stay zero). Every
/// im2col row segment is then one contiguous copy from a plane, whatever the stride.
fn split_phases(g: &ConvGeom, x: &[f32], planes: &mut [f32]) {
    let (s, pw) = (g.stride, g.w.div_ceil(g.stride));
    for c in 0..g.c_in {
        for y in 0..g.h {
            let xr = &x[(c * g.h + y) * g.w..][..g.w];
            for q in 0..s {
                let pr = &mut planes[((c * s + q) * g.h + y) * pw..][..pw];
                let mut j = 0;
                for v in xr.iter().skip(q).step_by(s) {
                    pr[j] = *v;
                    j += 1;
                }
                pr[j..].fill(0.0);
            }
        }
    }
}

/// Length of the phase-plane buffer of one image.
fn planes_len(g: &ConvGeom) -> usize {
    g.c_in * g.stride * g.h * g.w.div_ceil(g.stride)
}

/// Column phase `q` and plane offset `a` of kernel column `kx`: input column
/// `s·ox + kx − pad = s·(ox + a) + q`.
fn phase(g: &ConvGeom, kx: usize) -> (usize, isize) {
    let d = kx as isize - g.pad as isize;
    let s = g.stride as isize;
    (d.rem_euclid(s) as usize, d.div_euclid(s))
}

/// im2col of one image from its phase planes ([`split_phases`]): `col` becomes
/// `[C_in·k·k, Ho·Wo]` (row `(c·k + ky)·k + kx`, zero where the kernel reads padding).
fn im2col(g: &ConvGeom, planes: &[f32], col: &mut [f32]) {
    let (ho, wo, n) = (g.ho(), g.wo(), g.cols());
    let (s, pw) = (g.stride, g.w.div_ceil(g.stride));
    for c in 0..g.c_in {
        for ky in 0..g.k {
            let (oy0, oy1) = g.valid(ky, g.h, ho);
            for kx in 0..g.k {
                let (ox0, ox1) = g.valid(kx, g.w, wo);
                let (q, a) = phase(g, kx);
                let row = &mut col[((c * g.k + ky) * g.k + kx) * n..][..n];
                row[..oy0 * wo].fill(0.0);
                row[oy1 * wo..].fill(0.0);
                for oy in oy0..oy1 {
                    let iy = oy * s + ky - g.pad;
                    let pr = &planes[((c * s + q) * g.h + iy) * pw..][..pw];
                    let r = &mut row[oy * wo..(oy + 1) * wo];
                    r[..ox0].fill(0.0);
                    r[ox1..].fill(0.0);
                    if ox1 > ox0 {
                        let j0 = (ox0 as isize + a) as usize;
                        r[ox0..ox1].copy_from_slice(&pr[j0..j0 + (ox1 - ox0)]);
                    }
                }
            }
        }
    }
}

/// col2im of one image: adds the `[C_in·k·k, Ho·Wo]` columns into phase planes (`planes`,
/// overwritten) and interleaves them into `dx` (`[C_in, H, W]`, overwritten).
fn col2im(g: &ConvGeom, col: &[f32], planes: &mut [f32], dx: &mut [f32]) {
    let (ho, wo, n) = (g.ho(), g.wo(), g.cols());
    let (s, pw) = (g.stride, g.w.div_ceil(g.stride));
    planes.fill(0.0);
    for c in 0..g.c_in {
        for ky in 0..g.k {
            let (oy0, oy1) = g.valid(ky, g.h, ho);
            for kx in 0..g.k {
                let (ox0, ox1) = g.valid(kx, g.w, wo);
                if ox1 <= ox0 {
                    continue;
                }
                let (q, a) = phase(g, kx);
                let row = &col[((c * g.k + ky) * g.k + kx) * n..][..n];
                let j0 = (ox0 as isize + a) as usize;
                for oy in oy0..oy1 {
                    let iy = oy * s + ky - g.pad;
                    let pr = &mut planes[((c * s + q) * g.h + iy) * pw..][..pw];
                    for (dst, src) in pr[j0..j0 + (ox1 - ox0)]
                        .iter_mut()
                        .zip(&row[oy * wo + ox0..oy * wo + ox1])
                    {
                        *dst += *src;
                    }
                }
            }
        }
    }
    for c in 0..g.c_in {
        for y in 0..g.h {
            let xr = &mut dx[(c * g.h + y) * g.w..][..g.w];
            for q in 0..s {
                let pr = &planes[((c * s + q) * g.h + y) * pw..][..pw];
                for (dst, src) in xr.iter_mut().skip(q).step_by(s).zip(pr) {
                    *dst = *src;
                }
            }
        }
    }
}

/// Forward of a batch: `x` `[N, C_in, H, W]`, `weight` `[C_out, C_in, k, k]`, `bias` `[C_out]`
/// (all row-major) → `relu(conv)` `[N, C_out, Ho, Wo]`.
pub(crate) fn forward(g: &ConvGeom, x: &[f32], weight: &[f32], bias: &[f32]) -> Vec<f32> {
    let (m, kr, n) = (g.c_out, g.rows(), g.cols());
    let per_in = g.c_in * g.h * g.w;
    let batch = x.len() / per_in.max(1);
    let mut y = vec![0.0f32; batch * m * n];
    let wm = MatRef::from_row_major_slice(weight, m, kr);
    y.par_chunks_mut(m * n)
        .zip(x.par_chunks(per_in))
        .for_each_init(
            || (vec![0.0f32; planes_len(g)], vec![0.0f32; kr * n]),
            |(planes, col), (yi, xi)| {
                split_phases(g, xi, planes);
                im2col(g, planes, col);
                matmul(
                    MatMut::from_row_major_slice_mut(yi, m, n),
                    Accum::Replace,
                    wm,
                    MatRef::from_row_major_slice(col, kr, n),
                    1.0,
                    Par::Seq,
                );
                for (row, &b) in yi.chunks_mut(n).zip(bias) {
                    for v in row {
                        *v = (*v + b).max(0.0);
                    }
                }
            },
        );
    y
}

/// Gradients of one batch.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Grads {
    /// `[N, C_in, H, W]`, or `None` when not asked for.
    pub(crate) x: Option<Vec<f32>>,
    /// `[C_out, C_in, k, k]`.
    pub(crate) weight: Vec<f32>,
    /// `[C_out]`.
    pub(crate) bias: Vec<f32>,
}

/// Backward of [`forward`]: `y` is its output, `dy` the gradient of the loss with respect to it
/// (both `[N, C_out, Ho, Wo]`); `want_x` asks for the input gradient.
pub(crate) fn backward(
    g: &ConvGeom,
    x: &[f32],
    weight: &[f32],
    y: &[f32],
    dy: &[f32],
    want_x: bool,
) -> Grads {
    let (m, kr, n) = (g.c_out, g.rows(), g.cols());
    let per_in = g.c_in * g.h * g.w;
    let batch = x.len() / per_in.max(1);
    let wm = MatRef::from_row_major_slice(weight, m, kr);
    // Per image: [dW (m·kr) | db (m)], summed in image order afterwards.
    let per_w = m * kr + m;
    let mut partial = vec![0.0f32; batch * per_w];
    let mut dx = if want_x {
        vec![0.0f32; batch * per_in]
    } else {
        Vec::new()
    };
    let dx_chunks: Vec<Option<&mut [f32]>> = if want_x {
        dx.chunks_mut(per_in).map(Some).collect()
    } else {
        (0..batch).map(|_| None).collect()
    };
    partial
        .par_chunks_mut(per_w)
        .zip(dx_chunks)
        .enumerate()
        .for_each_init(
            || {
                (
                    vec![0.0f32; planes_len(g)],
                    vec![0.0f32; kr * n],
                    vec![0.0f32; m * n],
                )
            },
            |(planes, col, dz), (i, (pw, dxi))| {
                let xi = &x[i * per_in..(i + 1) * per_in];
                let yi = &y[i * m * n..(i + 1) * m * n];
                let dyi = &dy[i * m * n..(i + 1) * m * n];
                for ((d, &gy), &out) in dz.iter_mut().zip(dyi).zip(yi) {
                    *d = if out > 0.0 { gy } else { 0.0 };
                }
                let (dw, db) = pw.split_at_mut(m * kr);
                for (b, row) in db.iter_mut().zip(dz.chunks(n)) {
                    *b = row.iter().sum();
                }
                split_phases(g, xi, planes);
                im2col(g, planes, col);
                let dzm = MatRef::from_row_major_slice(dz, m, n);
                matmul(
                    MatMut::from_row_major_slice_mut(dw, m, kr),
                    Accum::Replace,
                    dzm,
                    MatRef::from_row_major_slice(col, kr, n).transpose(),
                    1.0,
                    Par::Seq,
                );
                if let Some(dxi) = dxi {
                    // The im2col buffer is free again: reuse it for Wᵀ·dz.
                    matmul(
                        MatMut::from_row_major_slice_mut(col, kr, n),
                        Accum::Replace,
                        wm.transpose(),
                        dzm,
                        1.0,
                        Par::Seq,
                    );
                    col2im(g, col, planes, dxi);
                }
            },
        );
    let mut total = vec![0.0f32; per_w];
    total.par_iter_mut().enumerate().for_each(|(j, t)| {
        *t = (0..batch).map(|i| partial[i * per_w + j]).sum();
    });
    let bias = total.split_off(m * kr);
    Grads {
        x: want_x.then_some(dx),
        weight: total,
        bias,
    }
}

/// The f32 elements of a flex tensor in row-major order: borrowed when it is contiguous, copied
/// once when it is strided.
///
/// # Panics
/// When the tensor is not f32 (FusionNet's tensors always are).
pub(crate) fn f32_data(t: &FlexTensor) -> Cow<'_, [f32]> {
    if let Some(s) = t.as_slice::<f32>() {
        return Cow::Borrowed(s);
    }
    match t.to_contiguous().into_data().try_into_vec::<f32>() {
        Ok(v) => Cow::Owned(v),
        Err(e) => panic!("conv_relu needs f32 tensors, got {:?}: {e:?}", t.dtype()),
    }
}

/// A contiguous f32 flex tensor of `shape` from row-major `data`.
pub(crate) fn flex(data: Vec<f32>, shape: Vec<usize>) -> FlexTensor {
    FlexTensor::from_data(TensorData::new(data, shape))
}

fn geom(x: &FlexTensor, weight: &FlexTensor, stride: usize, pad: usize) -> ConvGeom {
    let xs = x.shape();
    let ws = weight.shape();
    assert!(
        xs.num_dims() == 4
            && ws.num_dims() == 4
            && ws[2] == ws[3]
            && ws[1] == xs[1]
            && xs[2] + 2 * pad >= ws[2]
            && xs[3] + 2 * pad >= ws[2]
            && stride > 0,
        "conv_relu: input {xs:?} and weight {ws:?} do not fit a square convolution"
    );
    ConvGeom {
        c_in: xs[1],
        c_out: ws[0],
        k: ws[2],
        stride,
        pad,
        h: xs[2],
        w: xs[3],
    }
}

fn flex_forward(
    x: &FlexTensor,
    weight: &FlexTensor,
    bias: &FlexTensor,
    stride: usize,
    pad: usize,
) -> FlexTensor {
    let g = geom(x, weight, stride, pad);
    let y = forward(&g, &f32_data(x), &f32_data(weight), &f32_data(bias));
    flex(y, vec![x.shape()[0], g.c_out, g.ho(), g.wo()])
}

/// The convolution + bias + ReLU operation, implemented for burn-flex and its autodiff wrapper.
#[backend_extension(Flex, Autodiff)]
pub trait ConvReluOps: Backend {
    /// `relu(conv2d(x, weight) + bias)` with one stride and padding for both axes.
    ///
    /// # Shapes
    /// - `x`: `[N, C_in, H, W]`, `weight`: `[C_out, C_in, k, k]`, `bias`: `[C_out]`
    /// - output: `[N, C_out, Ho, Wo]`, `Ho = (H + 2·pad − k) / stride + 1` (same for `Wo`)
    fn conv_relu(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        stride: usize,
        pad: usize,
    ) -> FloatTensor<Self>;
}

impl ConvReluOps for Flex {
    fn conv_relu(
        x: FlexTensor,
        weight: FlexTensor,
        bias: FlexTensor,
        stride: usize,
        pad: usize,
    ) -> FlexTensor {
        flex_forward(&x, &weight, &bias, stride, pad)
    }
}

/// Backward step of [`ConvReluOps::conv_relu`] on autodiff flex tensors.
#[derive(Debug)]
struct ConvReluBackward;

impl Backward<Flex, 3> for ConvReluBackward {
    /// Input, weight, output, stride, padding.
    type State = (FlexTensor, FlexTensor, FlexTensor, usize, usize);

    fn backward(self, ops: Ops<Self::State, 3>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [node_x, node_w, node_b] = ops.parents;
        let dy = grads.consume::<Flex>(&ops.node);
        let (x, weight, y, stride, pad) = ops.state;
        let g = geom(&x, &weight, stride, pad);
        let out = backward(
            &g,
            &f32_data(&x),
            &f32_data(&weight),
            &f32_data(&y),
            &f32_data(&dy),
            node_x.is_some(),
        );
        if let (Some(node), Some(dx)) = (node_x, out.x) {
            grads.register::<Flex>(node.id, flex(dx, x.shape().to_vec()));
        }
        if let Some(node) = node_w {
            grads.register::<Flex>(node.id, flex(out.weight, weight.shape().to_vec()));
        }
        if let Some(node) = node_b {
            grads.register::<Flex>(node.id, flex(out.bias, vec![g.c_out]));
        }
    }
}

impl<C: CheckpointStrategy> ConvReluOps for Autodiff<Flex, C> {
    fn conv_relu(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        stride: usize,
        pad: usize,
    ) -> FloatTensor<Self> {
        let y = flex_forward(
            x.primitive(),
            weight.primitive(),
            bias.primitive(),
            stride,
            pad,
        );
        match ConvReluBackward
            .prepare::<C>([x.node(), weight.node(), bias.node()])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => {
                let state = (
                    x.primitive().clone(),
                    weight.primitive().clone(),
                    y.clone(),
                    stride,
                    pad,
                );
                prep.finish(state, y)
            }
            OpsKind::UnTracked(prep) => prep.finish(y),
        }
    }
}

/// Whether `t` lives on burn-flex (with or without autodiff), where [`ConvReluOps`] runs.
pub(crate) fn on_flex<const D: usize>(t: &Tensor<D>) -> bool {
    matches!(
        t.device().as_dispatch().clone().inner(),
        DispatchDevice::Flex(_)
    )
}

/// The stride and padding of `conv` when [`ConvReluOps`] can run it: a square kernel, one stride
/// and one symmetric explicit padding for both axes, no dilation, no groups (the bias it needs is
/// matched in [`conv_relu`]).
fn fused_geometry(conv: &Conv2d) -> Option<(usize, usize)> {
    let [s0, s1] = conv.stride;
    let [k0, k1] = conv.kernel_size;
    let pad = match conv.padding {
        PaddingConfig2d::Valid => 0,
        PaddingConfig2d::Explicit(t, l, b, r) if t == l && t == b && t == r => t,
        _ => return None,
    };
    (s0 == s1 && k0 == k1 && conv.dilation == [1, 1] && conv.groups == 1).then_some((s0, pad))
}

/// `relu(conv(x))`: the fused kernels of this module on burn-flex when the layer fits them (see
/// `fused_geometry`), burn's `conv2d` + `relu` otherwise.
///
/// # Shapes
/// - `x`: `[N, C_in, H, W]` → `[N, C_out, Ho, Wo]`
pub fn conv_relu(conv: &Conv2d, x: Tensor<4>) -> Tensor<4> {
    match (fused_geometry(conv), &conv.bias) {
        (Some((stride, pad)), Some(bias)) if on_flex(&x) => {
            let out = <Dispatch as ConvReluOps>::conv_relu(
                x.into_dispatch(),
                conv.weight.val().into_dispatch(),
                bias.val().into_dispatch(),
                stride,
                pad,
            );
            Tensor::from_dispatch(out)
        }
        _ => relu(conv.forward(x)),
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use burn::nn::conv::Conv2dConfig;
    use burn::tensor::Distribution;

    use super::*;

    /// The f32 values of a tensor, row-major.
    pub(crate) fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
        t.into_data().try_to_vec::<f32>().expect("an f32 tensor")
    }

    /// Values of `a` and `b` agree to `tol` relative to the largest magnitude in `b`.
    pub(crate) fn assert_close(a: &[f32], b: &[f32], tol: f32, what: &str) {
        assert_eq!(a.len(), b.len(), "{what}: lengths");
        let scale = b.iter().fold(1e-6f32, |m, v| m.max(v.abs()));
        let worst = a
            .iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0f32, f32::max);
        assert!(
            worst <= tol * scale,
            "{what}: max |Δ| {worst} vs scale {scale}"
        );
    }

    fn assert_tensors_close(a: Tensor<4>, b: Tensor<4>, tol: f32, what: &str) {
        assert_close(&values(a), &values(b), tol, what);
    }

    /// Forward and all three gradients of the fused op match burn's `conv2d` + `relu` on
    /// odd and even sides, with and without padding, stride 1 and 2.
    fn matches_burn(c_in: usize, c_out: usize, side: usize, stride: usize, pad: usize) {
        let device = Device::flex().autodiff();
        device.seed(7);
        let conv = Conv2dConfig::new([c_in, c_out], [3, 3])
            .with_stride([stride, stride])
            .with_padding(PaddingConfig2d::Explicit(pad, pad, pad, pad))
            .init(&device);
        let x = Tensor::<4>::random(
            [3, c_in, side, side],
            Distribution::Normal(0.0, 1.0),
            &device,
        )
        .require_grad();
        let ours = conv_relu(&conv, x.clone());
        let theirs = relu(conv.forward(x.clone()));
        // A loss whose gradient differs per output element (one draw for both, so that tests
        // running in parallel on the shared device RNG cannot make them differ).
        let w = Tensor::<4>::random(ours.shape(), Distribution::Normal(0.0, 1.0), &device);
        let probe = |y: Tensor<4>| (y * w.clone()).sum();
        assert_tensors_close(ours.clone(), theirs.clone(), 1e-5, "forward");
        let g1 = probe(ours).backward();
        let g2 = probe(theirs).backward();
        let grad = |t: &Tensor<4>, g| t.grad(g).expect("an input gradient");
        assert_tensors_close(grad(&x, &g1), grad(&x, &g2), 1e-5, "dx");
        let w = conv.weight.val();
        let grad = |g| w.grad(g).expect("a weight gradient");
        assert_tensors_close(grad(&g1), grad(&g2), 1e-5, "dw");
        let b = conv.bias.as_ref().expect("a bias").val();
        let grad = |g| b.grad(g).expect("a bias gradient").unsqueeze();
        assert_tensors_close(grad(&g1), grad(&g2), 1e-5, "db");
    }

    #[test]
    fn fused_conv_matches_burn_stride_2_pad_1_odd_side() {
        matches_burn(3, 5, 17, 2, 1);
    }

    #[test]
    fn fused_conv_matches_burn_stride_2_pad_1_even_side() {
        matches_burn(2, 4, 16, 2, 1);
    }

    #[test]
    fn fused_conv_matches_burn_stride_1_no_pad() {
        matches_burn(4, 3, 9, 1, 0);
    }

    #[test]
    fn fused_conv_matches_burn_stride_3_pad_2() {
        matches_burn(2, 3, 20, 3, 2);
    }

    #[test]
    fn fused_conv_matches_burn_single_input_channel() {
        matches_burn(1, 6, 15, 2, 1);
    }

    #[test]
    fn gradients_do_not_depend_on_the_thread_count() {
        let g = ConvGeom {
            c_in: 3,
            c_out: 4,
            k: 3,
            stride: 2,
            pad: 1,
            h: 21,
            w: 19,
        };
        let n = 7;
        let noise = |len: usize, seed: u32| {
            let mut s = seed;
            (0..len)
                .map(|_| {
                    s = s.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
                    (s >> 8) as f32 / (1u32 << 24) as f32 - 0.5
                })
                .collect::<Vec<f32>>()
        };
        let x = noise(n * 3 * 21 * 19, 1);
        let w = noise(4 * 27, 2);
        let b = noise(4, 3);
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build();
            pool.unwrap().install(|| {
                let y = forward(&g, &x, &w, &b);
                let dy = noise(y.len(), 4);
                (y.clone(), backward(&g, &x, &w, &y, &dy, true))
            })
        };
        let (y1, g1) = run(1);
        let (y3, g3) = run(3);
        assert_eq!(y1, y3);
        assert_eq!(g1, g3);
        assert!(g1.weight.iter().any(|v| *v != 0.0));
    }
}
