//! Convolutions on tract's own matrix kernel with the image as the packed operand, gathered
//! from phase planes: the camera branch's stride-2 3×3 convolutions (with their ReLU and
//! per-channel scale and shift) in one tract op each.
//!
//! tract plans a convolution at batch 1 as Pad + lazy im2col + its matrix kernel with the
//! weights as the kernel's A operand and the pixels as B: every B panel is gathered one scalar
//! at a time, and each result tile is stored with a stride of one image plane between
//! neighbouring pixels. [`PlaneConv`] swaps the operands. Output pixels are the kernel's rows
//! (its `mr`: 48 or 64 on the AVX-512 kernels chosen here) and output channels its columns, so a result tile is stored as
//! `nr` contiguous runs of pixels of one channel each, straight into the NCHW output.
//!
//! The A panels come from phase planes of the input: for stride `s` and kernel side `k`,
//! plane `(c, qy, kx)` holds `x[c, s·yy + qy − pad, s·ox + kx − pad]` (zero outside the image)
//! at `(yy, ox)`, `Ho + (k − 1) / s` rows of `Wo` columns. Kernel tap `(c, ky, kx)` at output
//! pixel `p = oy·Wo + ox` is then element `p + (ky / s)·Wo` of plane `(c, ky mod s, kx)`, so
//! the `mr` pixels of any panel are one contiguous copy per tap (one or a few vectors), and
//! the store writes the NCHW output directly. Building the planes moves about `1.5×` the input
//! for FusionNet's 3×3 stride-2 convolutions; the gathers are built for AVX-512, AVX2 and NEON
//! and chosen at run time.
//!
//! Every output is one chain of fused multiply-adds in tap order, as in tract's own plan, so
//! the values agree with tract's convolution (bit for bit on this machine's kernels; the
//! tests allow 1e-5).
//!
//! A convolution of at most [`DIRECT_MAX_DEPTH`] taps per output runs as a direct loop over
//! blocks of pixels from the same planes instead, with the same chain of fused multiply-adds:
//! with so few taps the matrix kernel's tiles are mostly overhead.
//!
//! [`fuse_convs`] rewrites a decluttered model: every 2-D `Conv` it can serve (float, NCHW, one
//! group, square kernel, one stride, no dilation, constant weights and bias), with the
//! element-wise chain that follows it (`max(·, 0)`, a per-channel or scalar `mul` and `add`, as
//! exported ReLU and BatchNorm become), turns into one [`PlaneConv`]. Anything else stays
//! tract's.
use std::alloc::Layout;
use std::fmt;
use std::sync::Arc;

use multiversion::multiversion;
use tract_linalg::BinOp;
use tract_linalg::mmm::{
    AsInputValue, FusedSpec, MMMInputFormat, MMMInputValue, MatMatMul, PackedExoticFact, Query,
    ScratchSpace, retain_best,
};
use tract_linalg::pack::PackedFormat;
use tract_onnx::prelude::*;
use tract_onnx::tract_core::internal::*;
use tract_onnx::tract_core::ops::binary::TypedBinOp;
use tract_onnx::tract_core::ops::cnn::{Conv, KernelFormat};
use tract_onnx::tract_core::ops::math::{Add, Max, Mul};
use tract_onnx::tract_core::ops::nn::DataFormat;

/// Geometry of one convolution: square kernel, one stride, input and output sides in pixels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct PlaneGeom {
    /// Input channels.
    pub c_in: usize,
    /// Output channels.
    pub c_out: usize,
    /// Kernel side, pixels.
    pub k: usize,
    /// Stride, pixels.
    pub stride: usize,
    /// Zero padding before the first row and column, pixels.
    pub pad: usize,
    /// Input height, pixels.
    pub h: usize,
    /// Input width, pixels.
    pub w: usize,
    /// Output height, pixels.
    pub ho: usize,
    /// Output width, pixels.
    pub wo: usize,
}

impl PlaneGeom {
    /// Rows of a phase plane, `Ho + (k − 1) / s`.
    fn hq(&self) -> usize {
        self.ho + (self.k - 1) / self.stride
    }

    /// Elements of one image's phase planes: `C·s·k` planes of `Hq × Wo`.
    fn planes_len(&self) -> usize {
        self.c_in * self.stride * self.k * self.hq() * self.wo
    }

    /// Output pixels of one image (the matrix product's rows).
    fn m(&self) -> usize {
        self.ho * self.wo
    }

    /// Taps per output value, `C·k·k` (the matrix product's depth).
    fn depth(&self) -> usize {
        self.c_in * self.k * self.k
    }

    /// Fill `planes` (at least [`Self::planes_len`] long) from one image `x` (`[C, H, W]`,
    /// row-major): plane `(c, qy, kx)` holds `x[c, s·yy + qy − pad, s·ox + kx − pad]` at
    /// `(yy, ox)`, zero outside the image.
    fn split(&self, x: &[f32], planes: &mut [f32]) {
        split_planes(self, x, planes);
    }

    /// Plane offset of each tap `(c, ky, kx)` in the weights' order (`OIHW` flattened): tap
    /// `(c, ky, kx)` at output pixel `p = oy·Wo + ox` is `planes[offset + p]`.
    fn tap_offsets(&self) -> Vec<usize> {
        let (s, hq, wo) = (self.stride, self.hq(), self.wo);
        let mut out = Vec::with_capacity(self.depth());
        for c in 0..self.c_in {
            for ky in 0..self.k {
                for kx in 0..self.k {
                    let plane = (c * s + ky % s) * self.k + kx;
                    out.push(plane * hq * wo + (ky / s) * wo);
                }
            }
        }
        out
    }
}

/// [`PlaneGeom::split`], built for this machine's vector units (chosen at run time).
#[multiversion(targets("x86_64+avx512f+avx512bw", "x86_64+avx2+fma", "aarch64+neon"))]
fn split_planes(g: &PlaneGeom, x: &[f32], planes: &mut [f32]) {
    let (s, hq, wo, p) = (g.stride, g.hq(), g.wo, g.pad);
    // Output columns whose input column s·ox + kx − pad lies in the image, per kx.
    let bounds: Vec<(usize, usize)> = (0..g.k)
        .map(|kx| {
            let lo = p.saturating_sub(kx).div_ceil(s).min(wo);
            let hi = if g.w + p > kx {
                ((g.w - 1 + p - kx) / s + 1).clamp(lo, wo)
            } else {
                lo
            };
            (lo, hi)
        })
        .collect();
    for c in 0..g.c_in {
        let xc = &x[c * g.h * g.w..][..g.h * g.w];
        // Row by row of every phase plane, all kx at once: the input row is read from memory
        // once and gathered k times from L1.
        for yy in 0..hq {
            for qy in 0..s {
                let iy = s * yy + qy;
                let src = (iy >= p && iy - p < g.h).then(|| &xc[(iy - p) * g.w..][..g.w]);
                for (kx, &(lo, hi)) in bounds.iter().enumerate() {
                    let plane = ((c * s + qy) * g.k + kx) * hq * wo;
                    let row = &mut planes[plane + yy * wo..][..wo];
                    let Some(src) = src else {
                        row.fill(0.0);
                        continue;
                    };
                    row[..lo].fill(0.0);
                    row[hi..].fill(0.0);
                    if hi > lo {
                        let (dst, src) = (&mut row[lo..hi], &src[s * lo + kx - p..]);
                        match s {
                            1 => gather::<1>(dst, src),
                            2 => gather::<2>(dst, src),
                            _ => gather_any(s, dst, src),
                        }
                    }
                }
            }
        }
    }
}

/// `dst[j] = src[S·j]`, with the stride known at compile time so that the loop over whole
/// groups of `S` vectorizes.
#[inline(always)]
fn gather<const S: usize>(dst: &mut [f32], src: &[f32]) {
    let Some((last, body)) = dst.split_last_mut() else {
        return;
    };
    let n = body.len();
    for (v, group) in body.iter_mut().zip(src[..S * n].chunks_exact(S)) {
        *v = group[0];
    }
    *last = src[S * n];
}

/// `dst[j] = src[s·j]`.
#[inline(always)]
fn gather_any(s: usize, dst: &mut [f32], src: &[f32]) {
    for (v, x) in dst.iter_mut().zip(src.iter().step_by(s)) {
        *v = *x;
    }
}

/// The image side of one matrix product: one image's phase planes, read panel by panel.
#[derive(Clone)]
struct PlanesInput {
    /// Phase planes of one image, padded so that a whole panel past the last row stays inside.
    planes: Vec<f32>,
    /// Plane offset of every tap, in the weights' order.
    taps: Arc<Vec<usize>>,
    fact: PackedExoticFact,
    format: PackedFormat,
    /// Rows of the product, `Ho·Wo`.
    m: usize,
}

impl PartialEq for PlanesInput {
    fn eq(&self, other: &Self) -> bool {
        self.m == other.m && self.taps == other.taps && self.planes == other.planes
    }
}

impl Eq for PlanesInput {}

impl std::hash::Hash for PlanesInput {
    fn hash<H: std::hash::Hasher>(&self, state: &mut H) {
        self.taps.hash(state);
        self.m.hash(state);
    }
}

impl fmt::Debug for PlanesInput {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "PlanesInput(m={}, k={})", self.m, self.taps.len())
    }
}

impl fmt::Display for PlanesInput {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        fmt::Debug::fmt(self, f)
    }
}

/// Panel at product row `p0`: for every tap, the `R` values from `planes[tap + p0..]` (`R` =
/// the kernel's `mr`, known at compile time, so that each tap is one vector copy).
#[multiversion(targets("x86_64+avx512f+avx512bw", "x86_64+avx2+fma", "aarch64+neon"))]
fn fill_panel<const R: usize>(planes: &[f32], taps: &[usize], p0: usize, out: &mut [f32]) {
    for (dst, &tap) in out.chunks_exact_mut(R).zip(taps) {
        let dst: &mut [f32; R] = dst.try_into().unwrap_or_else(|_| unreachable!());
        let src: &[f32; R] = planes[tap + p0..][..R]
            .try_into()
            .unwrap_or_else(|_| unreachable!());
        *dst = *src;
    }
}

/// [`fill_panel`] for any lane count.
fn fill_panel_any(r: usize, planes: &[f32], taps: &[usize], p0: usize, out: &mut [f32]) {
    for (dst, &tap) in out.chunks_exact_mut(r).zip(taps) {
        dst.copy_from_slice(&planes[tap + p0..][..r]);
    }
}

impl MMMInputValue for PlanesInput {
    fn format(&self) -> &dyn MMMInputFormat {
        &self.format
    }

    fn scratch_panel_buffer_layout(&self) -> Option<Layout> {
        let bytes = self.format.single_panel_len(self.k()) * std::mem::size_of::<f32>();
        Layout::from_size_align(bytes, self.format.alignment()).ok()
    }

    fn panel_bytes(&self, i: usize, buffer: Option<*mut u8>) -> TractResult<*const u8> {
        let buffer = buffer.context("PlaneConv needs a panel buffer")?;
        let r = self.format.r;
        let len = self.format.single_panel_len(self.k());
        // SAFETY: the matrix kernel hands us the scratch buffer laid out by
        // `scratch_panel_buffer_layout`: `len` f32 values, aligned for them.
        #[allow(unsafe_code)]
        let out = unsafe { std::slice::from_raw_parts_mut(buffer as *mut f32, len) };
        let (taps, p0) = (&self.taps[..], i * r);
        let body = &mut out[..r * taps.len()];
        match r {
            4 => fill_panel::<4>(&self.planes, taps, p0, body),
            8 => fill_panel::<8>(&self.planes, taps, p0, body),
            12 => fill_panel::<12>(&self.planes, taps, p0, body),
            16 => fill_panel::<16>(&self.planes, taps, p0, body),
            24 => fill_panel::<24>(&self.planes, taps, p0, body),
            32 => fill_panel::<32>(&self.planes, taps, p0, body),
            40 => fill_panel::<40>(&self.planes, taps, p0, body),
            48 => fill_panel::<48>(&self.planes, taps, p0, body),
            64 => fill_panel::<64>(&self.planes, taps, p0, body),
            _ => fill_panel_any(r, &self.planes, taps, p0, body),
        }
        // The end-padding records the kernel may read ahead.
        out[r * taps.len()..].fill(0.0);
        Ok(buffer as *const u8)
    }

    fn mn(&self) -> usize {
        self.m
    }

    fn k(&self) -> usize {
        self.taps.len()
    }

    fn exotic_fact(&self) -> &dyn ExoticFact {
        &self.fact
    }

    fn extract_at_mn_f16(&self, _mn: usize, _slice: &mut [f16]) -> TractResult<()> {
        bail!("PlaneConv's image operand is f32")
    }

    fn extract_at_mn_f32(&self, mn: usize, slice: &mut [f32]) -> TractResult<()> {
        ensure!(mn < self.m && slice.len() == self.k());
        for (v, &tap) in slice.iter_mut().zip(self.taps.iter()) {
            *v = self.planes[tap + mn];
        }
        Ok(())
    }
}

/// What follows the matrix product, per output channel or for all of them, in order.
#[derive(Debug, Clone, PartialEq)]
pub enum PostOp {
    /// `max(y, 0)`.
    Relu,
    /// `y · v[channel]` (`[C_out]`).
    Mul(Arc<Tensor>),
    /// `y + v[channel]` (`[C_out]`).
    Add(Arc<Tensor>),
}

impl PostOp {
    /// Short name for plan dumps.
    fn name(&self) -> &'static str {
        match self {
            PostOp::Relu => "relu",
            PostOp::Mul(_) => "scale",
            PostOp::Add(_) => "shift",
        }
    }
}

/// One convolution (+ bias + [`PostOp`]s) on tract's matrix kernel, gathered from phase
/// planes. Input `[N, C_in, H, W]` f32, output `[N, C_out, Ho, Wo]` f32.
#[derive(Clone)]
pub struct PlaneConv {
    geom: PlaneGeom,
    mmm: Box<dyn MatMatMul>,
    packing: usize,
    a_format: PackedFormat,
    /// The weights `[C_out, C_in·k·k]`, packed once as the kernel's B operand.
    weights: Arc<Box<dyn MMMInputValue>>,
    /// `[C_out]`.
    bias: Arc<Tensor>,
    post: Vec<PostOp>,
    /// Plane offset of every tap.
    taps: Arc<Vec<usize>>,
    zero: Arc<Tensor>,
    /// What the direct loop needs, when the convolution runs as one (see
    /// [`DIRECT_MAX_DEPTH`]) instead of on the matrix kernel.
    direct: Option<Arc<Direct>>,
}

/// One element-wise step after the direct loop's sum, with its channel's value.
#[derive(Debug, Clone, Copy)]
enum Step {
    /// `y + v`.
    Add(f32),
    /// `max(y, v)`.
    Max(f32),
    /// `y · v`.
    Mul(f32),
}

/// The direct loop's operands, laid out once when the op is made.
#[derive(Debug)]
struct Direct {
    /// The weights `[C_out, C_in·k·k]`, row-major.
    weights: Vec<f32>,
    /// `[C_out, 1 + post-ops]`: each channel's bias, then its post-ops, in the matrix kernel's
    /// order.
    steps: Vec<Step>,
}

impl Direct {
    /// The operands for `weights` (`[C_out, C_in·k·k]`), `bias` (`[C_out]`) and `post`.
    fn new(weights: &Tensor, bias: &Tensor, post: &[PostOp]) -> TractResult<Self> {
        let values = |t: &Tensor| -> TractResult<Vec<f32>> {
            Ok(t.try_as_plain_ram()?.as_slice::<f32>()?.to_vec())
        };
        let bias = values(bias)?;
        // Each post-op as its step and the value of every channel.
        type MakeStep = fn(f32) -> Step;
        let post: Vec<(MakeStep, Vec<f32>)> = post
            .iter()
            .map(|p| {
                Ok(match p {
                    PostOp::Relu => (Step::Max as MakeStep, vec![0.0; bias.len()]),
                    PostOp::Mul(v) => (Step::Mul as MakeStep, values(v)?),
                    PostOp::Add(v) => (Step::Add as MakeStep, values(v)?),
                })
            })
            .collect::<TractResult<_>>()?;
        let mut steps = Vec::with_capacity(bias.len() * (1 + post.len()));
        for (c, &b) in bias.iter().enumerate() {
            steps.push(Step::Add(b));
            steps.extend(post.iter().map(|(step, v)| step(v[c])));
        }
        Ok(Direct {
            weights: values(weights)?,
            steps,
        })
    }
}

/// Largest depth (`C_in·k·k`) run as a direct loop over output pixels: with so few taps the
/// matrix kernel's tiles are mostly overhead (FusionNet's first convolution, depth 9, ran at
/// about a quarter of the second's rate there). Each output is still one chain of fused
/// multiply-adds from zero in tap order, then the bias and the post-ops in order, as the
/// matrix kernel computes it.
pub const DIRECT_MAX_DEPTH: usize = 27;

/// Whether this machine fuses multiply-adds in vector hardware that the direct loop is built
/// for (AVX2 with FMA, or NEON): it needs them to give the matrix kernel's values at its speed.
fn hardware_fma() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
    }
    #[cfg(target_arch = "aarch64")]
    {
        true
    }
    #[cfg(not(any(target_arch = "x86_64", target_arch = "aarch64")))]
    {
        false
    }
}

/// Pixels of one block of the direct loop (a whole number of vectors on every target).
const DIRECT_BLOCK: usize = 64;

/// One channel's outputs at pixels `p0..p0 + N` by the direct loop: `out[j]` =
/// steps(Σ_t planes[taps[t] + p0 + j] · w[t]), the sum one chain of fused multiply-adds from
/// zero in tap order, then the `steps` in order. `N` is known at compile time so that the
/// accumulators stay in vector registers (a slice of them of run-time length would keep them
/// in memory); `planes` holds `N` values past the last tap's last pixel.
#[multiversion(targets("x86_64+avx512f+avx512bw", "x86_64+avx2+fma", "aarch64+neon"))]
fn direct_block<const N: usize>(
    planes: &[f32],
    taps: &[usize],
    w: &[f32],
    p0: usize,
    steps: &[Step],
    out: &mut [f32; N],
) {
    let mut acc = [0f32; N];
    for (&tap, &wv) in taps.iter().zip(w) {
        let src: &[f32; N] = planes[tap + p0..][..N]
            .try_into()
            .unwrap_or_else(|_| unreachable!());
        for (a, &x) in acc.iter_mut().zip(src) {
            *a = x.mul_add(wv, *a);
        }
    }
    for &step in steps {
        match step {
            Step::Add(v) => acc.iter_mut().for_each(|a| *a += v),
            Step::Max(v) => acc.iter_mut().for_each(|a| *a = a.max(v)),
            Step::Mul(v) => acc.iter_mut().for_each(|a| *a *= v),
        }
    }
    *out = acc;
}

impl PartialEq for PlaneConv {
    fn eq(&self, other: &Self) -> bool {
        self.geom == other.geom
            && self.mmm.name() == other.mmm.name()
            && self.packing == other.packing
            && *self.weights == *other.weights
            && self.bias == other.bias
            && self.post == other.post
    }
}

impl Eq for PlaneConv {}

impl fmt::Debug for PlaneConv {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "PlaneConv({:?}, {}, post {:?})",
            self.geom,
            self.mmm.name(),
            self.post
        )
    }
}

impl PlaneConv {
    /// A convolution of geometry `geom` with weights `[C_out, C_in, k, k]` (OIHW), bias
    /// `[C_out]` and `post` after it, on the best f32 kernel of this machine.
    pub fn new(
        geom: PlaneGeom,
        weights: &Tensor,
        bias: &Tensor,
        post: Vec<PostOp>,
    ) -> TractResult<Self> {
        Self::with_kernel(geom, weights, bias, post, None)
    }

    /// [`Self::new`] on the matrix kernel named `kernel` (one of this machine's f32 kernels),
    /// or on the default choice when `None`.
    pub fn with_kernel(
        geom: PlaneGeom,
        weights: &Tensor,
        bias: &Tensor,
        post: Vec<PostOp>,
        kernel: Option<&str>,
    ) -> TractResult<Self> {
        ensure!(geom.k >= 1 && geom.stride >= 1, "empty kernel or stride");
        let depth = geom.depth();
        ensure!(
            weights.shape() == [geom.c_out, geom.c_in, geom.k, geom.k],
            "weights {:?} do not fit {geom:?}",
            weights.shape()
        );
        ensure!(
            bias.shape() == [geom.c_out],
            "bias {:?} for {} channels",
            bias.shape(),
            geom.c_out
        );
        let query = Query {
            weight: DatumType::F32.into(),
            activation: DatumType::F32,
            accumulators: tvec!(DatumType::F32),
            store: None,
            allow_extractor: false,
            m: Some(geom.m()),
            k: Some(depth),
            n: Some(geom.c_out),
        };
        // Among the best kernels of this machine with the widest tile (the image operand is
        // gathered once per row panel; the wider a tile, the fewer loads per multiply), the one
        // with the most rows (pixels) per tile whose work, padded to whole panels, is within
        // 5 % of the least: tall tiles load A once per `mr / lanes` multiplies of a B value,
        // and measured here they run 10-15 % faster than square ones.
        let mut suitable = tract_linalg::MmmDispatch::native().suitable(&query);
        if kernel.is_none() {
            retain_best(&mut suitable);
        }
        suitable.retain(|(mmm, _, extractor)| {
            extractor.is_none() && kernel.is_none_or(|k| mmm.name() == k)
        });
        let (m, n) = (geom.m(), geom.c_out);
        let padded =
            |mmm: &dyn MatMatMul| m.div_ceil(mmm.mr()) * mmm.mr() * n.div_ceil(mmm.nr()) * mmm.nr();
        let widest = suitable.iter().map(|(k, _, _)| k.mr() * k.nr()).max();
        suitable.retain(|(k, _, _)| Some(k.mr() * k.nr()) == widest);
        let least = suitable.iter().map(|(k, _, _)| padded(&**k)).min();
        let (mmm, packing, _) = suitable
            .into_iter()
            .filter(|(k, _, _)| least.is_some_and(|l| padded(&**k) * 100 <= l * 105))
            .max_by_key(|(k, _, _)| k.mr())
            .context("no f32 matrix kernel")?;
        let (a_pack, b_pack) = &mmm.packings()[packing];
        let a_format = a_pack
            .downcast_ref::<PackedFormat>()
            .context("the kernel's A operand is not a plain packed format")?
            .clone();
        ensure!(
            a_format.dt == DatumType::F32,
            "the kernel packs A as {:?}",
            a_format.dt
        );
        let w = weights.clone().into_shape(&[geom.c_out, depth])?;
        let packed = b_pack.prepare_one(&w, 1, 0)?;
        let taps = Arc::new(geom.tap_offsets());
        let direct = (kernel.is_none() && depth <= DIRECT_MAX_DEPTH && hardware_fma())
            .then(|| Direct::new(&w, bias, &post).map(Arc::new))
            .transpose()?;
        Ok(PlaneConv {
            geom,
            mmm,
            packing,
            a_format,
            weights: Arc::new(packed),
            bias: Arc::new(bias.clone()),
            post,
            taps,
            zero: Arc::new(tensor0(0f32)),
            direct,
        })
    }

    /// Name of the matrix kernel this convolution runs on (when it is not the direct loop).
    pub fn kernel_name(&self) -> &str {
        self.mmm.name()
    }

    /// The convolution's geometry.
    pub fn geom(&self) -> &PlaneGeom {
        &self.geom
    }

    /// Length of the phase-plane buffer: the planes and one panel (or one block of the direct
    /// loop) past them.
    fn planes_buffer_len(&self) -> usize {
        self.geom.planes_len() + self.a_format.r.max(DIRECT_BLOCK)
    }

    /// Multiply one image's phase `planes` into image `img` of `y` (`[N, C_out, Ho, Wo]`);
    /// hands the planes back for the next image.
    fn run_image(
        &self,
        planes: Vec<f32>,
        y: &Tensor,
        img: usize,
        scratch: &mut dyn ScratchSpace,
    ) -> TractResult<Vec<f32>> {
        let g = &self.geom;
        let (m, n) = (g.m(), g.c_out);
        ensure!(y.rank() == 4 && y.shape()[1..] == [n, g.ho, g.wo] && img < y.shape()[0]);
        ensure!(planes.len() >= self.planes_buffer_len());
        let out = TensorView::at_prefix(y, &[img])?;
        let a = PlanesInput {
            planes,
            taps: self.taps.clone(),
            fact: PackedExoticFact {
                format: Box::new(self.a_format.clone()),
                mn: m.to_dim(),
                k: g.depth(),
            },
            format: self.a_format.clone(),
            m,
        };
        let mut specs: Vec<FusedSpec> = Vec::with_capacity(4 + self.post.len());
        specs.push(FusedSpec::AddMatMul {
            a: AsInputValue::Borrowed(&a),
            b: AsInputValue::Borrowed(&**self.weights),
            packing: self.packing,
        });
        specs.push(FusedSpec::BinPerCol(self.bias.view(), BinOp::Add));
        for p in &self.post {
            specs.push(match p {
                PostOp::Relu => FusedSpec::BinScalar(&self.zero, BinOp::Max),
                PostOp::Mul(v) => FusedSpec::BinPerCol(v.view(), BinOp::Mul),
                PostOp::Add(v) => FusedSpec::BinPerCol(v.view(), BinOp::Add),
            });
        }
        // SAFETY (tract's matrix kernel API is unsafe): `out` is image `img` of `y`, `[n, m]`
        // f32: pixel `p` of channel `c` at `c·m + p` (row stride 1, column stride m), which is
        // every value the `m × n` store writes, and `y` outlives the run. B is packed by the kernel's
        // own format for `packing`; A's panels are `panel_bytes`, in the format of `packing`.
        #[allow(unsafe_code)]
        unsafe {
            let store = self
                .mmm
                .c_from_data_and_strides(4, 1, m as isize)
                .wrap(&out);
            specs.push(FusedSpec::Store(store));
            self.mmm.run_with_scratch_space(m, n, scratch, &specs)?;
        }
        drop(specs);
        Ok(a.planes)
    }
}

impl Op for PlaneConv {
    fn name(&self) -> StaticName {
        "PlaneConv".into()
    }

    fn info(&self) -> TractResult<Vec<String>> {
        let g = &self.geom;
        Ok(vec![format!(
            "{}→{} {}×{} stride {} pad {}, {}×{} → {}×{}, {}, bias {}",
            g.c_in,
            g.c_out,
            g.k,
            g.k,
            g.stride,
            g.pad,
            g.h,
            g.w,
            g.ho,
            g.wo,
            if self.direct.is_some() {
                "direct loop"
            } else {
                self.mmm.name()
            },
            self.post
                .iter()
                .map(PostOp::name)
                .collect::<Vec<_>>()
                .join(" ")
        )])
    }

    op_as_typed_op!();
}

/// What a [`PlaneConv`] keeps from one run to the next in a plan's state: its buffers (the
/// results never depend on them).
#[derive(Default)]
struct Buffers {
    planes: Vec<f32>,
    scratch: Option<Box<dyn ScratchSpace>>,
}

impl Clone for Buffers {
    /// A fresh, empty set: buffers are never shared between states.
    fn clone(&self) -> Self {
        Buffers::default()
    }
}

impl fmt::Debug for Buffers {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "PlaneConv buffers ({} plane values)", self.planes.len())
    }
}

impl OpState for Buffers {
    fn eval(
        &mut self,
        _ctx: &EvalContext,
        op: &dyn Op,
        inputs: TVec<TValue>,
    ) -> TractResult<TVec<TValue>> {
        let op = op
            .downcast_ref::<PlaneConv>()
            .context("PlaneConv buffers on another op")?;
        op.eval_with(self, inputs)
    }

    fn reset_lanes(&mut self, _lanes: &[LaneId]) -> TractResult<()> {
        Ok(())
    }
}

impl PlaneConv {
    /// Run a batch `[N, C_in, H, W]` with `buf`'s buffers (sized here on first use).
    fn eval_with(&self, buf: &mut Buffers, inputs: TVec<TValue>) -> TractResult<TVec<TValue>> {
        let x = args_1!(inputs);
        let g = &self.geom;
        let shape = x.shape();
        ensure!(
            shape.len() == 4 && shape[1..] == [g.c_in, g.h, g.w],
            "PlaneConv input {shape:?} for {g:?}"
        );
        let batch = shape[0];
        let xs = x.try_as_plain_ram()?;
        let xs = xs.as_slice::<f32>()?;
        if buf.planes.len() != self.planes_buffer_len() {
            buf.planes = vec![0f32; self.planes_buffer_len()];
        }
        let mut scratch = match buf.scratch.take() {
            // SAFETY: only asks whether the space was made by this kernel type.
            #[allow(unsafe_code)]
            Some(s) if unsafe { self.mmm.can_use_scratch_space(&*s) } => s,
            // SAFETY: a fresh space for this kernel.
            #[allow(unsafe_code)]
            _ => unsafe { self.mmm.allocate_scratch_space() },
        };
        // SAFETY: every value of `y` is written, image by image, by the matrix kernel's store
        // or by the direct loop.
        #[allow(unsafe_code)]
        let mut y = unsafe { Tensor::uninitialized::<f32>(&[batch, g.c_out, g.ho, g.wo])? };
        let xn = g.c_in * g.h * g.w;
        let mut planes = std::mem::take(&mut buf.planes);
        for img in 0..batch {
            g.split(&xs[img * xn..][..xn], &mut planes);
            match &self.direct {
                Some(d) => {
                    let mut view = y.try_as_plain_ram_mut()?;
                    let ys = view.as_slice_mut::<f32>()?;
                    let (m, n) = (g.m(), g.c_out);
                    self.run_direct(&planes, d, &mut ys[img * n * m..][..n * m]);
                }
                None => planes = self.run_image(planes, &y, img, &mut *scratch)?,
            }
        }
        buf.planes = planes;
        buf.scratch = Some(scratch);
        Ok(tvec!(y.into_tvalue()))
    }

    /// One image's output `y` (`[C_out, Ho·Wo]`) by the direct loop from its phase `planes`:
    /// block by block of pixels, every channel of a block while its taps' planes are in the
    /// first-level cache.
    fn run_direct(&self, planes: &[f32], d: &Direct, y: &mut [f32]) {
        let (m, depth, n) = (self.geom.m(), self.geom.depth(), self.geom.c_out);
        let per = d.steps.len() / n;
        for p0 in (0..m).step_by(DIRECT_BLOCK) {
            let len = DIRECT_BLOCK.min(m - p0);
            for c in 0..n {
                let w = &d.weights[c * depth..][..depth];
                let steps = &d.steps[c * per..][..per];
                let out = &mut y[c * m + p0..][..len];
                match <&mut [f32; DIRECT_BLOCK]>::try_from(&mut *out) {
                    Ok(block) => direct_block(planes, &self.taps, w, p0, steps, block),
                    // The image's last pixels: a whole block, of which the first `len` are kept.
                    Err(_) => {
                        let mut block = [0f32; DIRECT_BLOCK];
                        direct_block(planes, &self.taps, w, p0, steps, &mut block);
                        out.copy_from_slice(&block[..len]);
                    }
                }
            }
        }
    }

    /// Whether this convolution runs as the direct loop rather than on the matrix kernel.
    pub fn is_direct(&self) -> bool {
        self.direct.is_some()
    }
}

impl EvalOp for PlaneConv {
    op_out_of_plan!();

    fn eval(&self, _ctx: &EvalContext, inputs: TVec<TValue>) -> TractResult<TVec<TValue>> {
        self.eval_with(&mut Buffers::default(), inputs)
    }

    fn state(&self, _ctx: &EvalContext) -> TractResult<Option<Box<dyn OpState>>> {
        Ok(Some(Box::new(Buffers::default())))
    }
}

impl TypedOp for PlaneConv {
    fn output_facts(&self, inputs: &[&TypedFact]) -> TractResult<TVec<TypedFact>> {
        let g = &self.geom;
        let batch = inputs[0].shape[0].clone();
        Ok(tvec!(f32::fact([
            batch,
            g.c_out.to_dim(),
            g.ho.to_dim(),
            g.wo.to_dim()
        ])))
    }

    as_op!();
}

/// `v` as one value per output channel (`[C_out]`), when it broadcasts over an NCHW output as
/// a per-channel or a scalar operand.
fn per_channel(v: &Tensor, c_out: usize) -> TractResult<Option<Tensor>> {
    if v.datum_type() != DatumType::F32 || v.rank() > 4 {
        return Ok(None);
    }
    let mut dims = vec![1; 4 - v.rank()];
    dims.extend_from_slice(v.shape());
    if dims[0] != 1 || dims[2] != 1 || dims[3] != 1 || (dims[1] != 1 && dims[1] != c_out) {
        return Ok(None);
    }
    Ok(Some(channel_values(v, c_out)?))
}

/// The f32 values of `v` (one per channel, or one for all of them) as `[c_out]`.
fn channel_values(v: &Tensor, c_out: usize) -> TractResult<Tensor> {
    let vals = v.try_as_plain_ram()?;
    let vals = vals.as_slice::<f32>()?;
    ensure!(
        vals.len() == 1 || vals.len() == c_out,
        "{} values for {c_out} channels",
        vals.len()
    );
    Ok(tensor1(
        &(0..c_out).map(|c| vals[c % vals.len()]).collect::<Vec<_>>(),
    ))
}

/// The geometry, weights and bias of `node` when [`PlaneConv`] can run it.
fn servable(
    model: &TypedModel,
    node: &TypedNode,
) -> TractResult<Option<(PlaneGeom, Tensor, Tensor)>> {
    let Some(conv) = node.op_as::<Conv>() else {
        return Ok(None);
    };
    let spec = &conv.pool_spec;
    let ks = &spec.kernel_shape;
    let strides = spec.strides();
    if conv.q_params.is_some()
        || conv.group != 1
        || conv.kernel_fmt != KernelFormat::OIHW
        || spec.data_format != DataFormat::NCHW
        || ks.len() != 2
        || ks[0] != ks[1]
        || strides[0] != strides[1]
        || spec.dilations().iter().any(|&d| d != 1)
        || node.inputs.len() != 3
    {
        return Ok(None);
    }
    let x = model.outlet_fact(node.inputs[0])?;
    let y = model.outlet_fact(OutletId::new(node.id, 0))?;
    if x.datum_type != DatumType::F32 || y.datum_type != DatumType::F32 || x.rank() != 4 {
        return Ok(None);
    }
    let dims: Option<Vec<usize>> = x.shape.iter().skip(1).map(|d| d.to_usize().ok()).collect();
    let Some(&[c_in, h, w]) = dims.as_deref() else {
        return Ok(None);
    };
    let (Some(weights), Some(bias)) = (
        model.outlet_fact(node.inputs[1])?.konst.clone(),
        model.outlet_fact(node.inputs[2])?.konst.clone(),
    ) else {
        return Ok(None);
    };
    let pads = spec.computed_padding(&[h, w]);
    if pads[0].pad_before != pads[1].pad_before {
        return Ok(None);
    }
    let geom = PlaneGeom {
        c_in,
        c_out: spec.output_channels,
        k: ks[0],
        stride: strides[0],
        pad: pads[0].pad_before,
        h,
        w,
        ho: pads[0].convoluted,
        wo: pads[1].convoluted,
    };
    let out: Option<Vec<usize>> = y.shape.iter().skip(1).map(|d| d.to_usize().ok()).collect();
    if out.as_deref() != Some(&[geom.c_out, geom.ho, geom.wo][..])
        || weights.datum_type() != DatumType::F32
        || weights.shape() != [geom.c_out, c_in, geom.k, geom.k]
        || geom.pad >= geom.k
    {
        return Ok(None);
    }
    // A convolution's bias is one value per output channel, or one for all of them.
    if bias.datum_type() != DatumType::F32 || (bias.len() != geom.c_out && bias.len() != 1) {
        return Ok(None);
    }
    let bias = channel_values(&bias, geom.c_out)?;
    Ok(Some((geom, (*weights).clone(), bias)))
}

/// The element-wise op after `outlet` that a [`PlaneConv`] of `c_out` channels can take over.
fn absorbable(
    model: &TypedModel,
    outlet: OutletId,
    c_out: usize,
) -> TractResult<Option<(usize, PostOp)>> {
    let succ = model.outlet_successors(outlet);
    if succ.len() != 1 || model.outputs.contains(&outlet) {
        return Ok(None);
    }
    let next = &model.nodes[succ[0].node];
    let Some(bin) = next.op_as::<TypedBinOp>() else {
        return Ok(None);
    };
    let here = model.outlet_fact(outlet)?;
    let after = model.outlet_fact(OutletId::new(next.id, 0))?;
    if next.inputs.len() != 2 || after.datum_type != DatumType::F32 || after.shape != here.shape {
        return Ok(None);
    }
    let other = next.inputs[1 - succ[0].slot];
    let Some(k) = model.outlet_fact(other)?.konst.clone() else {
        return Ok(None);
    };
    let Some(v) = per_channel(&k, c_out)? else {
        return Ok(None);
    };
    let op = if bin.0.is::<Max>() && v.is_all_zero()? {
        PostOp::Relu
    } else if bin.0.is::<Mul>() {
        PostOp::Mul(Arc::new(v))
    } else if bin.0.is::<Add>() {
        PostOp::Add(Arc::new(v))
    } else {
        return Ok(None);
    };
    Ok(Some((next.id, op)))
}

/// Replace every convolution of a typed `model` that [`PlaneConv`] can serve, with the ReLU,
/// scale and shift that follow it, by one [`PlaneConv`]; returns how many were replaced.
pub fn fuse_convs(model: &mut TypedModel) -> TractResult<usize> {
    let mut count = 0;
    for id in model.eval_order()? {
        let Some((geom, weights, bias)) = servable(model, &model.nodes[id])? else {
            continue;
        };
        let mut last = OutletId::new(id, 0);
        let mut post = Vec::new();
        while let Some((next, op)) = absorbable(model, last, geom.c_out)? {
            post.push(op);
            last = OutletId::new(next, 0);
        }
        // No kernel for it on this machine: the convolution stays tract's.
        let Ok(op) = PlaneConv::new(geom, &weights, &bias, post) else {
            continue;
        };
        let node = &model.nodes[id];
        let mut patch = TypedModelPatch::default();
        let x = patch.tap_model(model, node.inputs[0])?;
        let y = patch.wire_node(&node.name, op, &[x])?[0];
        patch.shunt_outside(model, last, y)?;
        patch.apply(model)?;
        count += 1;
    }
    Ok(count)
}

#[cfg(test)]
mod tests {
    use super::*;
    use tract_onnx::tract_core::ops::cnn::{PaddingSpec, PoolSpec};
    use tract_onnx::tract_core::ops::math;

    /// Uniform values in [-0.5, 0.5) from a 64-bit LCG.
    fn noise(n: usize, seed: u64) -> Vec<f32> {
        let mut x = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
        (0..n)
            .map(|_| {
                x = x
                    .wrapping_mul(6_364_136_223_846_793_005)
                    .wrapping_add(1_442_695_040_888_963_407);
                (x >> 40) as f32 / (1u64 << 24) as f32 - 0.5
            })
            .collect()
    }

    /// One convolution case: `[batch, c_in, h, w]` → `c_out`, kernel `k`, stride `s`, pad `p`
    /// (`None` = SAME_UPPER), followed by ReLU and a per-channel scale and shift when `bn`.
    #[derive(Debug, Clone, Copy)]
    struct Case {
        batch: usize,
        c_in: usize,
        c_out: usize,
        h: usize,
        w: usize,
        k: usize,
        s: usize,
        p: Option<usize>,
        bn: bool,
    }

    fn model(c: Case, seed: u64) -> TractResult<TypedModel> {
        let mut m = TypedModel::default();
        let x = m.add_source("x", f32::fact([c.batch, c.c_in, c.h, c.w]))?;
        let wv = noise(c.c_out * c.c_in * c.k * c.k, seed);
        let w = m.add_const("w", Tensor::from_shape(&[c.c_out, c.c_in, c.k, c.k], &wv)?)?;
        let b = m.add_const("b", tensor1(&noise(c.c_out, seed + 1)))?;
        let padding = match c.p {
            Some(p) => PaddingSpec::Explicit(tvec!(p, p), tvec!(p, p)),
            None => PaddingSpec::SameUpper,
        };
        let conv = Conv {
            pool_spec: PoolSpec {
                data_format: DataFormat::NCHW,
                kernel_shape: tvec!(c.k, c.k),
                padding,
                dilations: None,
                strides: Some(tvec!(c.s, c.s)),
                input_channels: c.c_in,
                output_channels: c.c_out,
            },
            kernel_fmt: KernelFormat::OIHW,
            group: 1,
            q_params: None,
        };
        let mut y = m.wire_node("conv", conv, &[x, w, b])?[0];
        if c.bn {
            let zero = m.add_const("zero", Tensor::zero::<f32>(&[1, 1, 1, 1])?)?;
            y = m.wire_node("relu", math::max(), &[y, zero])?[0];
            let scale: Vec<f32> = noise(c.c_out, seed + 2).iter().map(|v| 1.5 + v).collect();
            let scale = m.add_const("scale", Tensor::from_shape(&[1, c.c_out, 1, 1], &scale)?)?;
            y = m.wire_node("mul", math::mul(), &[scale, y])?[0];
            let shift = Tensor::from_shape(&[1, c.c_out, 1, 1], &noise(c.c_out, seed + 3))?;
            let shift = m.add_const("shift", shift)?;
            y = m.wire_node("add", math::add(), &[y, shift])?[0];
        }
        m.select_output_outlets(&[y])?;
        Ok(m)
    }

    fn run(m: TypedModel, x: &Tensor) -> TractResult<Vec<f32>> {
        let plan = m.into_optimized()?.into_runnable()?;
        let y = plan.run(tvec!(x.clone().into_tvalue()))?;
        Ok(y[0].try_as_plain_ram()?.as_slice::<f32>()?.to_vec())
    }

    /// Largest |PlaneConv − tract's own plan| over the case's output, and how many nodes were
    /// replaced.
    fn compare(c: Case, seed: u64) -> TractResult<(f32, usize, usize)> {
        let x = Tensor::from_shape(
            &[c.batch, c.c_in, c.h, c.w],
            &noise(c.batch * c.c_in * c.h * c.w, seed + 9),
        )?;
        let want = run(model(c, seed)?, &x)?;
        let mut fused = model(c, seed)?.into_decluttered()?;
        let n = fuse_convs(&mut fused)?;
        let fused = fused.into_decluttered()?;
        let nodes = fused
            .nodes
            .iter()
            .filter(|node| !node.op_is::<tract_onnx::tract_core::ops::konst::Const>())
            .count();
        let got = run(fused, &x)?;
        assert_eq!(got.len(), want.len());
        let d = got
            .iter()
            .zip(&want)
            .map(|(a, b)| (a - b).abs())
            .fold(0f32, f32::max);
        Ok((d, n, nodes))
    }

    #[test]
    fn fusionnet_convolutions_match_tracts_own_within_1e5() -> TractResult<()> {
        for (i, (c_in, c_out, side)) in [
            (1, 24, 225),
            (24, 36, 113),
            (36, 48, 57),
            (48, 64, 29),
            (64, 64, 15),
        ]
        .into_iter()
        .enumerate()
        {
            for bn in [false, true] {
                let c = Case {
                    batch: 1,
                    c_in,
                    c_out,
                    h: side,
                    w: side,
                    k: 3,
                    s: 2,
                    p: Some(1),
                    bn,
                };
                let (d, n, nodes) = compare(c, i as u64)?;
                assert_eq!(n, 1, "{c:?} not replaced");
                // Source and the PlaneConv alone: ReLU, scale and shift were taken over.
                assert_eq!(nodes, 2, "{c:?}: {nodes} nodes left");
                assert!(d <= 1e-5, "{c:?}: max diff {d:e}");
            }
        }
        Ok(())
    }

    #[test]
    fn other_geometries_and_batches_match_tracts_own() -> TractResult<()> {
        let cases = [
            // stride 1, batch 2, channels that fill no tile exactly
            Case {
                batch: 2,
                c_in: 3,
                c_out: 7,
                h: 9,
                w: 11,
                k: 3,
                s: 1,
                p: Some(1),
                bn: true,
            },
            // 5×5 stride 2 pad 2, rectangular input
            Case {
                batch: 1,
                c_in: 4,
                c_out: 13,
                h: 20,
                w: 17,
                k: 5,
                s: 2,
                p: Some(2),
                bn: true,
            },
            // 2×2 stride 1 without padding (a 1×1 convolution is declutterd into a matmul)
            Case {
                batch: 3,
                c_in: 5,
                c_out: 6,
                h: 7,
                w: 8,
                k: 2,
                s: 1,
                p: Some(0),
                bn: false,
            },
            // stride 3 without padding; stride larger than half the kernel
            Case {
                batch: 1,
                c_in: 2,
                c_out: 5,
                h: 16,
                w: 14,
                k: 3,
                s: 3,
                p: Some(0),
                bn: true,
            },
            // SAME_UPPER padding on an even side (pads 0 before, 1 after)
            Case {
                batch: 2,
                c_in: 3,
                c_out: 4,
                h: 10,
                w: 10,
                k: 2,
                s: 2,
                p: None,
                bn: false,
            },
            // an output smaller than one tile
            Case {
                batch: 1,
                c_in: 8,
                c_out: 3,
                h: 3,
                w: 3,
                k: 3,
                s: 2,
                p: Some(1),
                bn: true,
            },
        ];
        for (i, c) in cases.into_iter().enumerate() {
            let (d, n, _) = compare(c, 100 + i as u64)?;
            assert_eq!(n, 1, "{c:?} not replaced");
            assert!(d <= 1e-5, "{c:?}: max diff {d:e}");
        }
        Ok(())
    }

    #[test]
    fn every_kernel_of_this_machine_gives_the_same_values() -> TractResult<()> {
        // Each output of a tile kernel of one family is one chain of fused multiply-adds in tap
        // order whatever the tile shape, so the choice among them never changes a logit.
        // (Matrix-vector kernels, one column wide, may split the chain; PlaneConv never picks
        // them for more than one output channel.)
        let g = PlaneGeom {
            c_in: 6,
            c_out: 10,
            k: 3,
            stride: 2,
            pad: 1,
            h: 23,
            w: 23,
            ho: 12,
            wo: 12,
        };
        let w = Tensor::from_shape(&[10, 6, 3, 3], &noise(540, 1))?;
        let b = tensor1(&noise(10, 2));
        let x = Tensor::from_shape(&[1, 6, 23, 23], &noise(6 * 23 * 23, 3))?.into_tvalue();
        let query = Query {
            weight: DatumType::F32.into(),
            activation: DatumType::F32,
            accumulators: tvec!(DatumType::F32),
            store: None,
            allow_extractor: false,
            m: Some(g.m()),
            k: Some(g.depth()),
            n: Some(g.c_out),
        };
        // The kernels PlaneConv chooses from (the best family of this machine).
        let mut suitable = tract_linalg::MmmDispatch::native().suitable(&query);
        retain_best(&mut suitable);
        let names: Vec<String> = suitable
            .into_iter()
            .filter(|(k, _, e)| e.is_none() && k.nr() > 1)
            .map(|(k, _, _)| k.name().to_string())
            .collect();
        assert!(!names.is_empty());
        eprintln!("kernels compared: {names:?}");
        let mut first: Option<Vec<f32>> = None;
        for name in &names {
            let op = PlaneConv::with_kernel(g, &w, &b, vec![PostOp::Relu], Some(name))?;
            let y = op.eval(&EvalContext::out_of_plan(), tvec!(x.clone()))?;
            let y = y[0].try_as_plain_ram()?.as_slice::<f32>()?.to_vec();
            match &first {
                None => first = Some(y),
                Some(f) => {
                    let same = f
                        .iter()
                        .zip(&y)
                        .filter(|(a, b)| a.to_bits() == b.to_bits())
                        .count();
                    assert_eq!(same, f.len(), "kernel {name} differs from {}", names[0]);
                }
            }
        }
        Ok(())
    }

    #[test]
    fn the_direct_loop_gives_the_matrix_kernels_values() -> TractResult<()> {
        // FusionNet's first convolution (depth 9) and a depth-27 one with all post-ops, on the
        // direct loop and on the matrix kernel PlaneConv would otherwise choose.
        for (c_in, side, c_out) in [(1, 225, 24), (3, 31, 10)] {
            let ho = (side + 2 - 3) / 2 + 1;
            let g = PlaneGeom {
                c_in,
                c_out,
                k: 3,
                stride: 2,
                pad: 1,
                h: side,
                w: side,
                ho,
                wo: ho,
            };
            let w = Tensor::from_shape(&[c_out, c_in, 3, 3], &noise(c_out * c_in * 9, 4))?;
            let b = tensor1(&noise(c_out, 5));
            let post = vec![
                PostOp::Relu,
                PostOp::Mul(Arc::new(tensor1(&noise(c_out, 6)))),
                PostOp::Add(Arc::new(tensor1(&noise(c_out, 7)))),
            ];
            let n = c_in * side * side;
            let x = Tensor::from_shape(&[2, c_in, side, side], &noise(2 * n, 8))?.into_tvalue();
            let direct = PlaneConv::new(g, &w, &b, post.clone())?;
            assert_eq!(direct.is_direct(), hardware_fma(), "{g:?}");
            let name = direct.kernel_name().to_string();
            let tiles = PlaneConv::with_kernel(g, &w, &b, post, Some(&name))?;
            assert!(!tiles.is_direct());
            let run = |op: &PlaneConv| -> TractResult<Vec<f32>> {
                let y = op.eval(&EvalContext::out_of_plan(), tvec!(x.clone()))?;
                Ok(y[0].try_as_plain_ram()?.as_slice::<f32>()?.to_vec())
            };
            let (a, t) = (run(&direct)?, run(&tiles)?);
            assert_eq!(a.len(), 2 * c_out * ho * ho);
            let worst = a
                .iter()
                .zip(&t)
                .map(|(p, q)| (p - q).abs())
                .fold(0f32, f32::max);
            let same = a
                .iter()
                .zip(&t)
                .filter(|(p, q)| p.to_bits() == q.to_bits())
                .count();
            eprintln!(
                "{g:?} on {name}: {same} of {} values the same bits, max diff {worst:e}",
                a.len()
            );
            assert!(worst <= 1e-5, "{g:?}: max diff {worst:e}");
        }
        // One tap more than the direct loop takes: the matrix kernel.
        let g = PlaneGeom {
            c_in: 4,
            c_out: 8,
            k: 3,
            stride: 2,
            pad: 1,
            h: 9,
            w: 9,
            ho: 5,
            wo: 5,
        };
        assert!(g.depth() > DIRECT_MAX_DEPTH);
        let w = Tensor::from_shape(&[8, 4, 3, 3], &noise(288, 9))?;
        assert!(!PlaneConv::new(g, &w, &tensor1(&noise(8, 10)), vec![])?.is_direct());
        Ok(())
    }

    #[test]
    fn convolutions_it_cannot_serve_stay_tracts() -> TractResult<()> {
        // A grouped convolution and a dilated one.
        for (group, dil) in [(2, 1), (1, 2)] {
            let mut m = TypedModel::default();
            let x = m.add_source("x", f32::fact([1, 4, 9, 9]))?;
            let w = m.add_const(
                "w",
                Tensor::from_shape(&[4, 4 / group, 3, 3], &noise(36 * 4 / group, 5))?,
            )?;
            let b = m.add_const("b", tensor1(&noise(4, 6)))?;
            let conv = Conv {
                pool_spec: PoolSpec {
                    data_format: DataFormat::NCHW,
                    kernel_shape: tvec!(3, 3),
                    padding: PaddingSpec::Explicit(tvec!(1, 1), tvec!(1, 1)),
                    dilations: Some(tvec!(dil, dil)),
                    strides: Some(tvec!(1, 1)),
                    input_channels: 4,
                    output_channels: 4,
                },
                kernel_fmt: KernelFormat::OIHW,
                group,
                q_params: None,
            };
            let y = m.wire_node("conv", conv, &[x, w, b])?;
            m.select_output_outlets(&y)?;
            assert_eq!(fuse_convs(&mut m)?, 0, "group {group} dilation {dil}");
        }
        Ok(())
    }

    #[test]
    fn a_value_used_twice_is_not_taken_over() -> TractResult<()> {
        // conv → relu, where the conv's output is also a model output: the relu stays a node
        // of its own and the conv output stays the plain convolution.
        let c = Case {
            batch: 1,
            c_in: 2,
            c_out: 3,
            h: 8,
            w: 8,
            k: 3,
            s: 2,
            p: Some(1),
            bn: false,
        };
        let mut m = model(c, 7)?;
        let conv = m.output_outlets()?[0];
        let zero = m.add_const("zero", Tensor::zero::<f32>(&[1, 1, 1, 1])?)?;
        let relu = m.wire_node("relu", math::max(), &[conv, zero])?[0];
        m.select_output_outlets(&[conv, relu])?;
        let x = Tensor::from_shape(&[1, 2, 8, 8], &noise(128, 8))?;
        let want = m
            .clone()
            .into_optimized()?
            .into_runnable()?
            .run(tvec!(x.clone().into_tvalue()))?;
        assert_eq!(fuse_convs(&mut m)?, 1);
        assert!(
            m.nodes.iter().any(|n| n.op_is::<TypedBinOp>()),
            "the relu was absorbed"
        );
        let got = m
            .into_optimized()?
            .into_runnable()?
            .run(tvec!(x.into_tvalue()))?;
        for (g, w) in got.iter().zip(&want) {
            let (g, w) = (g.try_as_plain_ram()?, w.try_as_plain_ram()?);
            let d = g
                .as_slice::<f32>()?
                .iter()
                .zip(w.as_slice::<f32>()?)
                .map(|(a, b)| (a - b).abs())
                .fold(0f32, f32::max);
            assert!(d <= 1e-5, "max diff {d:e}");
        }
        Ok(())
    }
}
