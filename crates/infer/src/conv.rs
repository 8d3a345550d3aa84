//! The camera branch's convolutions (with their ReLU and per-channel scale and shift) as one
//! tract op each, [`PlaneConv`], on the broadcast tiles of [`crate::broadcast`].
//!
//! tract plans a convolution at batch 1 as Pad + lazy im2col + its matrix kernel: every panel
//! of the image operand is gathered one scalar at a time, and each result tile is stored with a
//! stride of one image plane between neighbouring pixels. A [`PlaneConv`] gathers nothing: it
//! reads its input channel-last with the zero padding in place, broadcasts each tap's input
//! value to a tile of output-channel vectors, and applies the bias, ReLU, scale and shift
//! while the tile is in registers.
//!
//! Between two `PlaneConv`s the activation stays channel-last: the first one writes its output
//! straight into the layout the second one reads ([`Layout::Padded`], zero border included), so
//! only the first convolution of a chain reorders its NCHW input (for FusionNet's gray image,
//! one channel, a padded copy) and only the last one writes NCHW for the rest of the graph.
//!
//! Every output is one chain of fused multiply-adds in tap order, as in tract's own plan, so
//! the values agree with tract's convolution (bit for bit on this machine's kernels; the tests
//! allow 1e-5).
//!
//! [`fuse_convs`] rewrites a decluttered model: every 2-D `Conv` it can serve (float, NCHW, one
//! group, square kernel, one stride, no dilation, constant weights and bias), with the
//! element-wise chain that follows it (`max(·, 0)`, a per-channel or scalar `mul` and `add`, as
//! exported ReLU and BatchNorm become), turns into one [`PlaneConv`]; then every `PlaneConv`
//! whose output feeds one other `PlaneConv` alone hands it over channel-last. Anything else
//! stays tract's, and so does every convolution on a machine without vector fused
//! multiply-adds.
use std::fmt;
use std::sync::Arc;

use tract_onnx::prelude::*;
use tract_onnx::tract_core::internal::*;
use tract_onnx::tract_core::ops::binary::TypedBinOp;
use tract_onnx::tract_core::ops::cnn::{Conv, KernelFormat};
use tract_onnx::tract_core::ops::math::{Add, Max, Mul};
use tract_onnx::tract_core::ops::nn::DataFormat;

use crate::broadcast::{Kernel, MAX_TILE, StepKind, Store};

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
    /// Output pixels of one image.
    fn m(&self) -> usize {
        self.ho * self.wo
    }

    /// Taps per output value, `C·k·k`.
    fn depth(&self) -> usize {
        self.c_in * self.k * self.k
    }

    /// The channel-last layout this convolution reads with channel stride `cs`: its zero
    /// padding before, and enough rows and columns after for its last output's taps.
    fn padded_input(&self, cs: usize) -> Padded {
        let (s, k, p) = (self.stride, self.k, self.pad);
        Padded {
            pad: p,
            hp: (p + self.h).max((self.ho - 1) * s + k),
            wp: (p + self.w).max((self.wo - 1) * s + k),
            cs,
        }
    }
}

/// A channel-last image with a zero border: pixel `(y, x)`'s channel `c` at
/// `((y + pad)·wp + x + pad)·cs + c`; every other element is zero.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Padded {
    /// Rows and columns of zeros before the image, pixels.
    pub pad: usize,
    /// Rows, padding included.
    pub hp: usize,
    /// Columns, padding included.
    pub wp: usize,
    /// Channel stride (at least the channel count).
    pub cs: usize,
}

impl Padded {
    /// Elements of one image.
    fn len(&self) -> usize {
        self.hp * self.wp * self.cs
    }

    /// Zero everything of `y` (one image) outside its `h × w` pixels.
    fn zero_border(&self, h: usize, w: usize, y: &mut [f32]) {
        let row = self.wp * self.cs;
        let (top, bottom) = (self.pad, self.pad + h);
        y[..top * row].fill(0.0);
        y[bottom * row..].fill(0.0);
        for r in top..bottom {
            let line = &mut y[r * row..][..row];
            line[..self.pad * self.cs].fill(0.0);
            line[(self.pad + w) * self.cs..].fill(0.0);
        }
    }
}

/// How the input or the output of a [`PlaneConv`] lies in memory.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Layout {
    /// `[N, C, H, W]`, as the rest of the graph has it.
    Nchw,
    /// `[N, hp, wp, cs]`: channel-last with the reading convolution's zero padding in place.
    Padded(Padded),
}

/// What follows the convolution's sum, per output channel or for all of them, in order.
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

/// The f32 values of `t`.
fn values(t: &Tensor) -> TractResult<Vec<f32>> {
    Ok(t.try_as_plain_ram()?.as_slice::<f32>()?.to_vec())
}

/// One convolution (+ bias + [`PostOp`]s) on broadcast tiles. Input and output f32, each as
/// its [`Layout`] says (both NCHW unless [`fuse_convs`] linked it to a neighbour).
#[derive(Clone)]
pub struct PlaneConv {
    geom: PlaneGeom,
    input: Layout,
    output: Layout,
    /// `[C_out, C_in, k, k]` (OIHW).
    weights: Arc<Tensor>,
    /// `[C_out]`.
    bias: Arc<Tensor>,
    post: Vec<PostOp>,
    kernel: Arc<Kernel>,
    /// The channel-last layout the kernel reads (the input's, or the copy an NCHW input is
    /// reordered into).
    read: Padded,
    /// Offset of every output pixel's first tap in `read`, padded to whole tiles.
    bases: Arc<Vec<usize>>,
    /// Offset of every output pixel in a channel-last output.
    out_pos: Arc<Vec<usize>>,
}

impl PartialEq for PlaneConv {
    fn eq(&self, other: &Self) -> bool {
        self.geom == other.geom
            && self.input == other.input
            && self.output == other.output
            && self.weights == other.weights
            && self.bias == other.bias
            && self.post == other.post
    }
}

impl Eq for PlaneConv {}

impl fmt::Debug for PlaneConv {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "PlaneConv({:?}, {:?} → {:?}, post {:?})",
            self.geom, self.input, self.output, self.post
        )
    }
}

impl PlaneConv {
    /// A convolution of geometry `geom` with weights `[C_out, C_in, k, k]` (OIHW), bias
    /// `[C_out]` and `post` after it, NCHW in and out.
    pub fn new(
        geom: PlaneGeom,
        weights: &Tensor,
        bias: &Tensor,
        post: Vec<PostOp>,
    ) -> TractResult<Self> {
        ensure!(
            geom.k >= 1 && geom.stride >= 1 && geom.ho >= 1 && geom.wo >= 1,
            "empty kernel, stride or output: {geom:?}"
        );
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
        Self::build(
            geom,
            Layout::Nchw,
            Layout::Nchw,
            Arc::new(weights.clone()),
            Arc::new(bias.clone()),
            post,
        )
    }

    /// This convolution reading `input` and writing `output`.
    pub fn with_layouts(&self, input: Layout, output: Layout) -> TractResult<Self> {
        Self::build(
            self.geom,
            input,
            output,
            self.weights.clone(),
            self.bias.clone(),
            self.post.clone(),
        )
    }

    /// The op with its tables for `input` and `output`.
    fn build(
        geom: PlaneGeom,
        input: Layout,
        output: Layout,
        weights: Arc<Tensor>,
        bias: Arc<Tensor>,
        post: Vec<PostOp>,
    ) -> TractResult<Self> {
        let g = &geom;
        for p in &post {
            if let PostOp::Mul(v) | PostOp::Add(v) = p {
                ensure!(
                    v.len() == g.c_out,
                    "{} {} values for {} channels",
                    p.name(),
                    v.len(),
                    g.c_out
                );
            }
        }
        let read = match input {
            Layout::Nchw => g.padded_input(g.c_in),
            Layout::Padded(p) => {
                ensure!(
                    p.cs >= g.c_in && p.pad == g.pad && p == g.padded_input(p.cs),
                    "{p:?} is not the layout {g:?} reads"
                );
                p
            }
        };
        let (s, wp, cs) = (g.stride, read.wp, read.cs);
        let mut taps = Vec::with_capacity(g.depth());
        for c in 0..g.c_in {
            for ky in 0..g.k {
                for kx in 0..g.k {
                    taps.push((ky * wp + kx) * cs + c);
                }
            }
        }
        let mut bases: Vec<usize> = (0..g.m())
            .map(|p| ((p / g.wo * s) * wp + p % g.wo * s) * cs)
            .collect();
        let last = bases.last().copied().unwrap_or(0);
        bases.resize(g.m() + MAX_TILE, last);
        let steps = post
            .iter()
            .map(|p| {
                Ok(match p {
                    PostOp::Relu => (StepKind::Max, vec![0.0; g.c_out]),
                    PostOp::Mul(v) => (StepKind::Mul, values(v)?),
                    PostOp::Add(v) => (StepKind::Add, values(v)?),
                })
            })
            .collect::<TractResult<Vec<_>>>()?;
        let kernel = Kernel::new(g.c_out, &values(&weights)?, taps, &values(&bias)?, &steps);
        ensure!(last + kernel.reach() < read.len(), "taps outside {read:?}");
        let out_pos = match output {
            Layout::Nchw => Vec::new(),
            Layout::Padded(o) => {
                ensure!(
                    o.cs == kernel.stride() && o.pad + g.ho <= o.hp && o.pad + g.wo <= o.wp,
                    "{o:?} cannot hold {g:?}'s output"
                );
                (0..g.m())
                    .map(|p| ((p / g.wo + o.pad) * o.wp + p % g.wo + o.pad) * o.cs)
                    .collect()
            }
        };
        Ok(PlaneConv {
            geom,
            input,
            output,
            weights,
            bias,
            post,
            kernel: Arc::new(kernel),
            read,
            bases: Arc::new(bases),
            out_pos: Arc::new(out_pos),
        })
    }

    /// The convolution's geometry.
    pub fn geom(&self) -> &PlaneGeom {
        &self.geom
    }

    /// How its input lies in memory.
    pub fn input_layout(&self) -> Layout {
        self.input
    }

    /// How its output lies in memory.
    pub fn output_layout(&self) -> Layout {
        self.output
    }

    /// The shape of `batch` images of `channels` × `h` × `w` laid out as `layout`.
    fn shape(layout: Layout, batch: TDim, channels: usize, h: usize, w: usize) -> TVec<TDim> {
        match layout {
            Layout::Nchw => tvec!(batch, channels.to_dim(), h.to_dim(), w.to_dim()),
            Layout::Padded(p) => tvec!(batch, p.hp.to_dim(), p.wp.to_dim(), p.cs.to_dim()),
        }
    }

    /// Run a batch with `buf`'s buffers (sized here on first use).
    fn eval_with(&self, buf: &mut Buffers, inputs: TVec<TValue>) -> TractResult<TVec<TValue>> {
        let x = args_1!(inputs);
        let g = &self.geom;
        let shape = x.shape();
        ensure!(shape.len() == 4, "PlaneConv input {shape:?} for {g:?}");
        let batch = shape[0];
        let want = Self::shape(self.input, batch.to_dim(), g.c_in, g.h, g.w);
        ensure!(
            want.iter()
                .zip(shape)
                .all(|(d, &n)| d.to_usize().ok() == Some(n)),
            "PlaneConv input {shape:?} for {g:?} as {:?}",
            self.input
        );
        let xs = x.try_as_plain_ram()?;
        let xs = xs.as_slice::<f32>()?;
        let out_shape: Vec<usize> = Self::shape(self.output, batch.to_dim(), g.c_out, g.ho, g.wo)
            .iter()
            .map(|d| d.to_usize().map_err(|e| format_err!("{e:?}")))
            .collect::<TractResult<_>>()?;
        // SAFETY: every value of `y` is written below, image by image: by the kernel's stores
        // (every pixel, every channel of the layout's stride) and the zero border.
        #[allow(unsafe_code)]
        let mut y = unsafe { Tensor::uninitialized::<f32>(&out_shape)? };
        let y_len = out_shape[1..].iter().product::<usize>();
        let x_len = xs.len() / batch.max(1);
        let mut view = y.try_as_plain_ram_mut()?;
        let ys = view.as_slice_mut::<f32>()?;
        for img in 0..batch {
            let xi = &xs[img * x_len..][..x_len];
            let read: &[f32] = match self.input {
                Layout::Padded(_) => xi,
                Layout::Nchw => {
                    if buf.padded.len() != self.read.len() {
                        // Zeroed once: each image rewrites the same pixels, the border stays.
                        buf.padded = vec![0f32; self.read.len()];
                    }
                    reorder(g, &self.read, xi, &mut buf.padded);
                    &buf.padded
                }
            };
            let yi = &mut ys[img * y_len..][..y_len];
            let store = match self.output {
                Layout::Nchw => Store::ChannelFirst { y: yi },
                Layout::Padded(o) => {
                    o.zero_border(g.ho, g.wo, yi);
                    Store::ChannelLast {
                        y: yi,
                        pos: &self.out_pos,
                    }
                }
            };
            self.kernel.run(read, &self.bases, g.m(), store);
        }
        Ok(tvec!(y.into_tvalue()))
    }
}

/// Copy one NCHW image `x` (`[C, H, W]`) into `dst`, laid out as `p` (its border untouched).
fn reorder(g: &PlaneGeom, p: &Padded, x: &[f32], dst: &mut [f32]) {
    let plane = g.h * g.w;
    for iy in 0..g.h {
        let row = &mut dst[((iy + p.pad) * p.wp + p.pad) * p.cs..][..g.w * p.cs];
        if p.cs == 1 {
            row.copy_from_slice(&x[iy * g.w..][..g.w]);
            continue;
        }
        for c in 0..g.c_in {
            let src = &x[c * plane + iy * g.w..][..g.w];
            for (d, &v) in row[c..].iter_mut().step_by(p.cs).zip(src) {
                *d = v;
            }
        }
    }
}

impl Op for PlaneConv {
    fn name(&self) -> StaticName {
        "PlaneConv".into()
    }

    fn info(&self) -> TractResult<Vec<String>> {
        let g = &self.geom;
        let layout = |l: Layout| match l {
            Layout::Nchw => "NCHW",
            Layout::Padded(_) => "channel-last",
        };
        Ok(vec![format!(
            "{}→{} {}×{} stride {} pad {}, {}×{} → {}×{}, {} → {}, bias {}",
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
            layout(self.input),
            layout(self.output),
            self.post
                .iter()
                .map(PostOp::name)
                .collect::<Vec<_>>()
                .join(" ")
        )])
    }

    op_as_typed_op!();
}

/// What a [`PlaneConv`] keeps from one run to the next in a plan's state: the channel-last copy
/// of an NCHW input (the results never depend on it).
#[derive(Default)]
struct Buffers {
    padded: Vec<f32>,
}

impl Clone for Buffers {
    /// A fresh, empty set: buffers are never shared between states.
    fn clone(&self) -> Self {
        Buffers::default()
    }
}

impl fmt::Debug for Buffers {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "PlaneConv buffers ({} values)", self.padded.len())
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
        Ok(tvec!(f32::fact(Self::shape(
            self.output,
            batch,
            g.c_out,
            g.ho,
            g.wo
        ))))
    }

    as_op!();
}

/// Whether this machine fuses multiply-adds in vector hardware that the tiles are built for
/// (AVX2 with FMA, or NEON): without it every multiply-add would be a library call.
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
/// scale and shift that follow it, by one [`PlaneConv`], and hand every activation from one
/// `PlaneConv` to the next channel-last; returns how many convolutions were replaced (none on
/// a machine without vector fused multiply-adds).
pub fn fuse_convs(model: &mut TypedModel) -> TractResult<usize> {
    if !hardware_fma() {
        return Ok(0);
    }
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
    link(model)?;
    Ok(count)
}

/// Make every [`PlaneConv`] whose output is read by one other `PlaneConv` alone (and is no
/// model output) write it in the channel-last layout that one reads; returns the links made.
fn link(model: &mut TypedModel) -> TractResult<usize> {
    let mut links = 0;
    for id in model.eval_order()? {
        let Some(reader) = model.nodes[id].op_as::<PlaneConv>() else {
            continue;
        };
        let src = model.nodes[id].inputs[0];
        let Some(writer) = model.nodes[src.node].op_as::<PlaneConv>() else {
            continue;
        };
        if reader.input != Layout::Nchw
            || writer.output != Layout::Nchw
            || model.outlet_successors(src).len() != 1
            || model.outputs.contains(&src)
            || writer.geom.c_out != reader.geom.c_in
        {
            continue;
        }
        let g = &reader.geom;
        let layout = Layout::Padded(g.padded_input(writer.kernel.stride()));
        let reader = reader.with_layouts(layout, reader.output)?;
        let writer = writer.with_layouts(writer.input, layout)?;
        let writer_in = model.outlet_fact(model.nodes[src.node].inputs[0])?.clone();
        let fact = writer.output_facts(&[&writer_in])?.remove(0);
        let node = &mut model.nodes[src.node];
        node.op = Box::new(writer);
        node.outputs[0].fact = fact;
        model.nodes[id].op = Box::new(reader);
        links += 1;
    }
    Ok(links)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::broadcast::LANES;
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

    /// Convolutions a machine replaces per servable one: none without vector fused
    /// multiply-adds.
    fn served() -> usize {
        usize::from(hardware_fma())
    }

    fn run(m: TypedModel, x: &Tensor) -> TractResult<Vec<f32>> {
        let plan = m.into_optimized()?.into_runnable()?;
        let y = plan.run(tvec!(x.clone().into_tvalue()))?;
        values(&y[0])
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
                assert_eq!(n, served(), "{c:?} not replaced");
                if n == 1 {
                    // Source and the PlaneConv alone: ReLU, scale and shift were taken over.
                    assert_eq!(nodes, 2, "{c:?}: {nodes} nodes left");
                }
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
            assert_eq!(n, served(), "{c:?} not replaced");
            assert!(d <= 1e-5, "{c:?}: max diff {d:e}");
        }
        Ok(())
    }

    /// FusionNet's camera branch on a `side × side` image: 3×3 stride-2 convolutions to each of
    /// `channels`, each with ReLU, a per-channel scale and a shift; the output of convolution
    /// `shared` (when given) is a model output too.
    fn chain(
        batch: usize,
        side: usize,
        channels: &[usize],
        shared: Option<usize>,
    ) -> TractResult<TypedModel> {
        let mut m = TypedModel::default();
        let mut y = m.add_source("x", f32::fact([batch, 1, side, side]))?;
        let mut outputs = Vec::new();
        let mut c_in = 1;
        for (i, &c_out) in channels.iter().enumerate() {
            let seed = 20 + 4 * i as u64;
            let n = c_out * c_in * 9;
            // Weights of about 1/√fan-in, so that the values keep their size down the chain.
            let wv: Vec<f32> = noise(n, seed)
                .iter()
                .map(|v| v * 3.0 / (c_in as f32 * 9.0).sqrt())
                .collect();
            let w = m.add_const(
                format!("w{i}"),
                Tensor::from_shape(&[c_out, c_in, 3, 3], &wv)?,
            )?;
            let b = m.add_const(format!("b{i}"), tensor1(&noise(c_out, seed + 1)))?;
            let conv = Conv {
                pool_spec: PoolSpec {
                    data_format: DataFormat::NCHW,
                    kernel_shape: tvec!(3, 3),
                    padding: PaddingSpec::Explicit(tvec!(1, 1), tvec!(1, 1)),
                    dilations: None,
                    strides: Some(tvec!(2, 2)),
                    input_channels: c_in,
                    output_channels: c_out,
                },
                kernel_fmt: KernelFormat::OIHW,
                group: 1,
                q_params: None,
            };
            y = m.wire_node(format!("conv{i}"), conv, &[y, w, b])?[0];
            let zero = m.add_const(format!("zero{i}"), Tensor::zero::<f32>(&[1, 1, 1, 1])?)?;
            y = m.wire_node(format!("relu{i}"), math::max(), &[y, zero])?[0];
            let scale: Vec<f32> = noise(c_out, seed + 2).iter().map(|v| 1.5 + v).collect();
            let scale = m.add_const(
                format!("scale{i}"),
                Tensor::from_shape(&[1, c_out, 1, 1], &scale)?,
            )?;
            y = m.wire_node(format!("mul{i}"), math::mul(), &[y, scale])?[0];
            let shift = Tensor::from_shape(&[1, c_out, 1, 1], &noise(c_out, seed + 3))?;
            let shift = m.add_const(format!("shift{i}"), shift)?;
            y = m.wire_node(format!("add{i}"), math::add(), &[y, shift])?[0];
            if shared == Some(i) {
                outputs.push(y);
            }
            c_in = c_out;
        }
        outputs.push(y);
        m.select_output_outlets(&outputs)?;
        Ok(m)
    }

    /// Every output by tract's own plan, every output after [`fuse_convs`], and the fused
    /// model's PlaneConvs in order.
    type BothWays = (Vec<Vec<f32>>, Vec<Vec<f32>>, Vec<PlaneConv>);

    /// Every output of `m` by tract's own plan and after [`fuse_convs`], the fused model's
    /// PlaneConvs in order.
    fn both_ways(m: TypedModel, x: &Tensor) -> TractResult<BothWays> {
        let outputs = |m: TypedModel| -> TractResult<Vec<Vec<f32>>> {
            let plan = m.into_optimized()?.into_runnable()?;
            plan.run(tvec!(x.clone().into_tvalue()))?
                .iter()
                .map(|t| values(t))
                .collect()
        };
        let want = outputs(m.clone())?;
        let mut fused = m.into_decluttered()?;
        fuse_convs(&mut fused)?;
        let ops = fused
            .eval_order()?
            .into_iter()
            .filter_map(|id| fused.nodes[id].op_as::<PlaneConv>().cloned())
            .collect();
        Ok((want, outputs(fused)?, ops))
    }

    /// Largest |a − b| over `a`'s largest |value|, and how many values have the same bits.
    fn relative(a: &[f32], b: &[f32]) -> (f32, usize) {
        assert_eq!(a.len(), b.len());
        let top = a
            .iter()
            .fold(0f32, |m, v| m.max(v.abs()))
            .max(f32::MIN_POSITIVE);
        let d = a
            .iter()
            .zip(b)
            .map(|(p, q)| (p - q).abs())
            .fold(0f32, f32::max);
        let same = a
            .iter()
            .zip(b)
            .filter(|(p, q)| p.to_bits() == q.to_bits())
            .count();
        (d / top, same)
    }

    #[test]
    fn a_chain_of_convolutions_hands_its_activations_over_channel_last() -> TractResult<()> {
        let channels = [24, 36, 48, 64, 64];
        for (batch, side) in [(1, 225), (2, 61)] {
            let x = Tensor::from_shape(&[batch, 1, side, side], &noise(batch * side * side, 30))?;
            let (want, got, ops) = both_ways(chain(batch, side, &channels, None)?, &x)?;
            let (d, same) = relative(&want[0], &got[0]);
            eprintln!(
                "batch {batch}, {side}×{side}: {same} of {} outputs the same bits, max diff {d:e} of the largest",
                got[0].len()
            );
            assert!(d <= 1e-5, "batch {batch}: max diff {d:e}");
            assert_eq!(ops.len(), channels.len() * served());
            if ops.is_empty() {
                continue;
            }
            // NCHW into the first and out of the last; channel-last, padded for the reader,
            // between them.
            assert_eq!(ops[0].input_layout(), Layout::Nchw);
            assert_eq!(ops[4].output_layout(), Layout::Nchw);
            for pair in ops.windows(2) {
                let Layout::Padded(p) = pair[0].output_layout() else {
                    panic!("{:?} hands NCHW to {:?}", pair[0], pair[1]);
                };
                assert_eq!(pair[1].input_layout(), Layout::Padded(p));
                let g = pair[1].geom();
                assert_eq!((p.pad, p.cs % LANES), (1, 0), "{p:?}");
                assert!(
                    p.cs >= g.c_in && p.hp > g.h && p.wp > g.w,
                    "{p:?} for {g:?}"
                );
            }
        }
        Ok(())
    }

    #[test]
    fn an_activation_read_elsewhere_too_stays_nchw() -> TractResult<()> {
        // The second convolution's output is a model output as well as the third's input.
        let x = Tensor::from_shape(&[1, 1, 33, 33], &noise(33 * 33, 31))?;
        let (want, got, ops) = both_ways(chain(1, 33, &[8, 12, 16], Some(1))?, &x)?;
        assert_eq!(got.len(), 2);
        for (w, g) in want.iter().zip(&got) {
            let (d, _) = relative(w, g);
            assert!(d <= 1e-5, "max diff {d:e}");
        }
        if served() == 0 {
            return Ok(());
        }
        let layouts: Vec<(Layout, Layout)> = ops
            .iter()
            .map(|o| (o.input_layout(), o.output_layout()))
            .collect();
        assert!(
            matches!(layouts[0], (Layout::Nchw, Layout::Padded(_))),
            "{layouts:?}"
        );
        assert_eq!(layouts[1], (layouts[0].1, Layout::Nchw));
        assert_eq!(layouts[2], (Layout::Nchw, Layout::Nchw));
        // A layout that is not the one a convolution reads is refused.
        let wrong = Padded {
            pad: 0,
            hp: 17,
            wp: 17,
            cs: 8,
        };
        assert!(
            ops[1]
                .with_layouts(Layout::Padded(wrong), Layout::Nchw)
                .is_err()
        );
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
        assert_eq!(fuse_convs(&mut m)?, served());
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
