//! Loading an exported model (load → check the contract → optimize once → runnable) and running
//! it on single frames or batches with tract.
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use curb_data::preprocess::IMAGE_PIXELS;
use curb_data::{GrayFrame, LeddarDistances, N_CHANNELS, Preprocess};
use curb_fs::AtPath;
use rayon::prelude::*;
use tract_onnx::prelude::multithread::Executor;
use tract_onnx::prelude::{
    DatumType, Framework, InferenceModelExt, RunOptions, TDim, TValue, Tensor as TractTensor,
    TypedFact, TypedRunnableModel, TypedSimpleState, tvec,
};

use crate::error::{Error, Result};
use curb_data::Batch;
use curb_data::contract::{BATCH_DIM, Branches, IMAGE_INPUT, LOGITS_OUTPUT, ModelMeta};

/// How to run a model.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct InferOptions {
    /// Threads inside one run, for tract's matrix kernels (1 = run on the calling thread, the
    /// device default). Helps the latency of a single frame; for many frames `workers` scales
    /// better.
    pub threads: usize,
    /// Frames run in parallel: this many threads, each with its own state of the one optimized
    /// plan, take contiguous shares of a batch (1 = every frame on the calling thread). Results
    /// come back in frame order and do not depend on the count.
    pub workers: usize,
    /// Specialize a graph whose batch axis is symbolic to this many frames before optimizing
    /// (None = keep it symbolic). tract plans buffers and kernels for concrete shapes; batches
    /// of another size are still accepted (run in chunks of this size, the last zero-padded). A
    /// symbolic plan runs a whole share of a batch at once.
    pub batch: Option<usize>,
    /// Convolutions on tract's own plan (Pad + im2col + matrix kernel) instead of
    /// [`crate::conv::PlaneConv`]; for comparisons, the logits agree within 1e-5.
    pub tract_conv: bool,
}

impl Default for InferOptions {
    fn default() -> Self {
        InferOptions {
            threads: 1,
            workers: 1,
            batch: None,
            tract_conv: false,
        }
    }
}

/// Frames in one run of the plan that [`InferOptions::frames`] makes. A plan for several frames
/// reads the fully connected layers' weights once per run instead of once per frame, but the
/// activations of all its frames no longer stay in the cache (10 MB after the first
/// convolution for 8 frames): on one core of an AMD EPYC (Zen 2), 1 frame a run gave 672–696
/// frames/s against 627–688 for 4 and 625–642 for 8. Every frame's logits are those of a
/// batch-1 run whatever the value (a batch longer than a run goes in chunks, the last one
/// zero-padded).
pub const FRAMES_BATCH: usize = 1;

impl InferOptions {
    /// Many frames on `workers` threads: a plan made for [`FRAMES_BATCH`] frames, one state
    /// per worker (what `val` and `bench` run).
    pub fn frames(workers: usize) -> Self {
        InferOptions {
            threads: 1,
            workers: workers.max(1),
            batch: Some(FRAMES_BATCH),
            tract_conv: false,
        }
    }

    /// Frames one at a time on `workers` threads: a plan made for batch 1, one state per
    /// worker (what `predict --data` runs, so that each frame's latency is that of its own
    /// run, as on a device).
    pub fn stream(workers: usize) -> Self {
        InferOptions {
            batch: Some(1),
            ..Self::frames(workers)
        }
    }
}

/// Time spent in one node of the optimized plan (see [`OnnxModel::node_profile`]).
#[derive(Debug, Clone, PartialEq)]
pub struct NodeTime {
    /// Node name in the plan.
    pub name: String,
    /// tract operator name (e.g. `OptMatMul`, `Im2col`).
    pub op: String,
    /// tract's one-line description of the operator (kernel, geometry).
    pub detail: String,
    /// Mean time per run, milliseconds.
    pub ms: f64,
}

/// What a graph input carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum InputKind {
    Image,
    Leddar,
}

/// An exported model, checked against the contract and optimized once, ready to run.
#[derive(Debug)]
pub struct OnnxModel {
    path: PathBuf,
    meta: ModelMeta,
    inputs: Vec<InputKind>,
    /// `Some(n)` when the graph was exported with a fixed batch size `n` instead of `batch`.
    fixed_batch: Option<usize>,
    plan: Arc<TypedRunnableModel>,
    /// One state of `plan` per worker (at least one).
    states: Vec<TypedSimpleState>,
    /// The threads that run the workers' shares when there are several, kept from run to run
    /// (threads made for each run, each starting from an empty allocator heap, ran 5–15 %
    /// slower on two cores).
    pool: Option<rayon::ThreadPool>,
    threads: usize,
}

/// What a run needs besides its state: the file (for messages) and the graph's inputs.
struct RunCtx<'a> {
    path: &'a Path,
    inputs: &'a [InputKind],
    nodes: usize,
}

fn onnx_err(path: &Path, e: impl std::fmt::Debug) -> Error {
    Error::Onnx {
        path: path.to_path_buf(),
        message: format!("{e:?}"),
    }
}

fn contract(path: &Path, message: String) -> Error {
    Error::Contract {
        path: path.to_path_buf(),
        message,
    }
}

/// Check one fact against `[batch, rest...]` f32; returns the fixed batch size if dim 0 is a
/// number instead of the `batch` symbol.
fn check_fact(path: &Path, what: &str, fact: &TypedFact, rest: &[usize]) -> Result<Option<usize>> {
    let dims: Vec<TDim> = fact.shape.iter().cloned().collect();
    let want = format!(
        "[{BATCH_DIM}, {}]",
        rest.iter()
            .map(|d| d.to_string())
            .collect::<Vec<_>>()
            .join(", ")
    );
    let shown = format!(
        "[{}]",
        dims.iter()
            .map(|d| d.to_string())
            .collect::<Vec<_>>()
            .join(", ")
    );
    if fact.datum_type != DatumType::F32 {
        return Err(contract(
            path,
            format!(
                "{what} has element type {:?}, expected f32",
                fact.datum_type
            ),
        ));
    }
    if dims.len() != rest.len() + 1 {
        return Err(contract(
            path,
            format!("{what} has shape {shown}, expected {want}"),
        ));
    }
    for (d, &r) in dims[1..].iter().zip(rest) {
        if d.to_i64().ok() != Some(r as i64) {
            return Err(contract(
                path,
                format!("{what} has shape {shown}, expected {want}"),
            ));
        }
    }
    match dims[0].to_i64() {
        Ok(n) if n >= 1 => Ok(Some(n as usize)),
        Ok(_) => Err(contract(
            path,
            format!("{what} has shape {shown}, expected {want}"),
        )),
        Err(_) => Ok(None),
    }
}

impl OnnxModel {
    /// Load `path`, read and check its contract metadata, check its inputs and output against
    /// the contract, and optimize it once for `opts`.
    pub fn load(path: &Path, opts: InferOptions) -> Result<Self> {
        let bytes = std::fs::read(path).at(path)?;
        let onnx = tract_onnx::onnx();
        let proto = onnx
            .proto_model_for_read(&mut bytes.as_slice())
            .map_err(|e| onnx_err(path, e))?;
        let props: BTreeMap<String, String> = proto
            .metadata_props
            .iter()
            .map(|e| (e.key.clone(), e.value.clone()))
            .collect();
        let meta = ModelMeta::from_props(&props, path)?;

        let graph = proto
            .graph
            .as_ref()
            .ok_or_else(|| contract(path, "the file has no graph".into()))?;
        let initializers: std::collections::HashSet<&str> =
            graph.initializer.iter().map(|t| t.name.as_str()).collect();
        let names: Vec<&str> = graph
            .input
            .iter()
            .map(|i| i.name.as_str())
            .filter(|n| !initializers.contains(n))
            .collect();
        let expected = meta.branches.input_names();
        if names != expected {
            return Err(contract(
                path,
                format!(
                    "graph inputs are {names:?}; a {} model must have exactly {expected:?}",
                    meta.branches
                ),
            ));
        }
        let outs: Vec<&str> = graph.output.iter().map(|o| o.name.as_str()).collect();
        if outs != [LOGITS_OUTPUT] {
            return Err(contract(
                path,
                format!("graph outputs are {outs:?}; expected [\"{LOGITS_OUTPUT}\"]"),
            ));
        }

        let model = onnx
            .model_for_proto_model(&proto)
            .map_err(|e| onnx_err(path, e))?;
        let mut typed = model.into_typed().map_err(|e| onnx_err(path, e))?;
        let mut inputs = Vec::new();
        let mut fixed = None;
        for (ix, name) in expected.iter().enumerate() {
            let fact = typed.input_fact(ix).map_err(|e| onnx_err(path, e))?;
            let (kind, rest): (InputKind, &[usize]) = if *name == IMAGE_INPUT {
                (InputKind::Image, &[1, 225, 225])
            } else {
                (InputKind::Leddar, &[N_CHANNELS])
            };
            let f = check_fact(path, &format!("input `{name}`"), fact, rest)?;
            if let Some(n) = f {
                if fixed.is_some_and(|m| m != n) {
                    return Err(contract(path, "inputs disagree on the batch size".into()));
                }
                fixed = Some(n);
            }
            inputs.push(kind);
        }
        let out = typed.output_fact(0).map_err(|e| onnx_err(path, e))?;
        check_fact(path, "output `logits`", out, &[2])?;

        if let (None, Some(n)) = (fixed, opts.batch.filter(|&n| n >= 1)) {
            let fact = typed.input_fact(0).map_err(|e| onnx_err(path, e))?;
            if let Some(TDim::Sym(sym)) = fact.shape.iter().next().cloned() {
                let subs = std::collections::HashMap::from([(sym, TDim::Val(n as i64))]);
                typed = typed.set_symbols(&subs).map_err(|e| onnx_err(path, e))?;
                fixed = Some(n);
            }
        }
        if !opts.tract_conv {
            typed = typed.into_decluttered().map_err(|e| onnx_err(path, e))?;
            crate::conv::fuse_convs(&mut typed).map_err(|e| onnx_err(path, e))?;
        }
        let threads = opts.threads.max(1);
        let run_opts = RunOptions {
            executor: (threads > 1).then(|| Executor::multithread(threads)),
            ..RunOptions::default()
        };
        let plan = typed
            .into_optimized()
            .and_then(|m| m.into_runnable_with_options(&run_opts))
            .map_err(|e| onnx_err(path, e))?;
        let states = (0..opts.workers.max(1))
            .map(|_| plan.spawn().map_err(|e| onnx_err(path, e)))
            .collect::<Result<Vec<_>>>()?;
        let pool = (states.len() > 1)
            .then(|| {
                rayon::ThreadPoolBuilder::new()
                    .num_threads(states.len())
                    .thread_name(|i| format!("curb-infer-{i}"))
                    .build()
                    .map_err(|e| Error::Input(format!("{} worker threads: {e}", states.len())))
            })
            .transpose()?;
        Ok(OnnxModel {
            path: path.to_path_buf(),
            meta,
            inputs,
            fixed_batch: fixed,
            plan,
            states,
            pool,
            threads,
        })
    }

    /// The contract metadata.
    pub fn meta(&self) -> &ModelMeta {
        &self.meta
    }

    /// The branches (which inputs each frame needs).
    pub fn branches(&self) -> Branches {
        self.meta.branches
    }

    /// The preprocessing the model was trained with.
    pub fn preprocess(&self) -> Preprocess {
        self.meta.preprocess()
    }

    /// Threads inside one run (tract's matrix kernels).
    pub fn threads(&self) -> usize {
        self.threads
    }

    /// Frames run in parallel (one plan state each).
    pub fn workers(&self) -> usize {
        self.states.len()
    }

    /// The model file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Fixed batch size of the graph, `None` when the batch axis is symbolic.
    pub fn fixed_batch(&self) -> Option<usize> {
        self.fixed_batch
    }

    /// The optimized tract plan (for benchmarks and plan dumps).
    pub fn plan(&self) -> &Arc<TypedRunnableModel> {
        &self.plan
    }

    /// Logits `[negative, positive]` of every frame in `batch`, in frame order. With several
    /// workers, each takes a contiguous share of the frames on its own state.
    pub fn run(&mut self, batch: &Batch) -> Result<Vec<[f32; 2]>> {
        let ctx = RunCtx {
            path: &self.path,
            inputs: &self.inputs,
            nodes: self.plan.model().nodes().len(),
        };
        let fixed = self.fixed_batch;
        // A symbolic plan runs each worker's share at once.
        let chunk = fixed.unwrap_or(batch.n.div_ceil(self.states.len()).max(1));
        let runs = batch.n.div_ceil(chunk);
        let workers = self.states.len().min(runs);
        if workers <= 1 {
            let mut out = Vec::with_capacity(batch.n);
            run_share(
                &ctx,
                &mut self.states[0],
                batch,
                0..batch.n,
                fixed,
                &mut out,
            )?;
            return Ok(out);
        }
        // Whole runs to each worker, as evenly as they go, each worker on a thread of its own.
        let per = runs.div_ceil(workers) * chunk;
        let Some(pool) = &self.pool else {
            return Err(Error::Input(format!("{workers} workers without threads")));
        };
        let states = &mut self.states[..workers];
        let shares: Vec<Result<Vec<[f32; 2]>>> = pool.install(|| {
            states
                .par_iter_mut()
                .with_max_len(1)
                .enumerate()
                .map(|(w, state)| {
                    let range = (w * per).min(batch.n)..((w + 1) * per).min(batch.n);
                    let mut out = Vec::with_capacity(range.len());
                    run_share(&ctx, state, batch, range, fixed, &mut out).map(|()| out)
                })
                .collect()
        });
        let mut out = Vec::with_capacity(batch.n);
        for s in shares {
            out.extend(s?);
        }
        Ok(out)
    }

    /// Time every node of the optimized plan over `runs` runs of `batch` (which must fit one
    /// run: at most the fixed batch size). Returns the nodes by falling time per run, ms.
    pub fn node_profile(&mut self, batch: &Batch, runs: usize) -> Result<Vec<NodeTime>> {
        let padded = self.fixed_batch.unwrap_or(batch.n);
        if batch.n == 0 || batch.n > padded {
            return Err(Error::Input(format!(
                "node_profile: {} frames do not fit a plan for batch {padded}",
                batch.n
            )));
        }
        let mut acc = Vec::new();
        let mut out = Vec::new();
        let ctx = RunCtx {
            path: &self.path,
            inputs: &self.inputs,
            nodes: self.plan.model().nodes().len(),
        };
        for _ in 0..runs.max(1) {
            out.clear();
            run_chunk(
                &ctx,
                &mut self.states[0],
                batch,
                0,
                batch.n,
                padded,
                &mut out,
                Some(&mut acc),
            )?;
        }
        let nodes = self.plan.model().nodes();
        let mut v: Vec<NodeTime> = acc
            .iter()
            .zip(nodes)
            .map(|(ms, n)| NodeTime {
                name: n.name.clone(),
                op: n.op.name().to_string(),
                detail: n.op.info().map(|i| i.join("; ")).unwrap_or_default(),
                ms: ms / runs.max(1) as f64,
            })
            .collect();
        v.sort_by(|a, b| b.ms.total_cmp(&a.ms));
        Ok(v)
    }

    /// Logits of one frame, preprocessed with the model's own parameters; `geometry` is the
    /// mounting of the Leddar that measured `leddar` (a ground-profile input needs it).
    pub fn run_frame(
        &mut self,
        image: Option<&GrayFrame>,
        leddar: Option<&LeddarDistances>,
        geometry: &curb_data::LeddarGeometry,
    ) -> Result<[f32; 2]> {
        let mut b = Batch::new();
        b.push(self.branches(), &self.preprocess(), image, leddar, geometry)?;
        let v = self.run(&b)?;
        v.first()
            .copied()
            .ok_or_else(|| Error::Input("model returned no logits".into()))
    }
}

/// Run frames `start..start + len` of `batch`, zero-padded to `padded` frames.
#[allow(clippy::too_many_arguments)]
fn run_chunk(
    ctx: &RunCtx<'_>,
    state: &mut TypedSimpleState,
    batch: &Batch,
    start: usize,
    len: usize,
    padded: usize,
    out: &mut Vec<[f32; 2]>,
    node_ms: Option<&mut Vec<f64>>,
) -> Result<()> {
    if len == 0 {
        return Ok(());
    }
    let path = ctx.path.to_path_buf();
    let run_err = |e: tract_onnx::prelude::TractError| Error::Run {
        path: path.clone(),
        message: format!("{e:?}"),
    };
    let mut values = tvec![];
    for kind in ctx.inputs {
        let (src, per, shape): (&[f32], usize, Vec<usize>) = match kind {
            InputKind::Image => (&batch.images, IMAGE_PIXELS, vec![padded, 1, 225, 225]),
            InputKind::Leddar => (&batch.leddar, N_CHANNELS, vec![padded, N_CHANNELS]),
        };
        if src.len() < (start + len) * per {
            return Err(Error::Input(format!(
                "the batch holds {} values of input `{}` for {} frames, the model needs {per} \
                 a frame",
                src.len(),
                match kind {
                    InputKind::Image => IMAGE_INPUT,
                    InputKind::Leddar => curb_data::contract::LEDDAR_INPUT,
                },
                batch.n
            )));
        }
        let slice = &src[start * per..(start + len) * per];
        let t = if padded == len {
            TractTensor::from_shape(&shape, slice)
        } else {
            let mut v = slice.to_vec();
            v.resize(padded * per, 0.0);
            TractTensor::from_shape(&shape, &v)
        }
        .map_err(run_err)?;
        values.push(TValue::from(t));
    }
    let res = match node_ms {
        None => state.run(values).map_err(run_err)?,
        Some(acc) => {
            acc.resize(ctx.nodes, 0.0);
            state
                .run_plan_with_eval(values, |ctx, st, node, input| {
                    let t = std::time::Instant::now();
                    let r = tract_onnx::tract_core::plan::eval(ctx, st, node, input);
                    if let Some(a) = acc.get_mut(node.id) {
                        *a += t.elapsed().as_secs_f64() * 1e3;
                    }
                    r
                })
                .map_err(run_err)?
        }
    };
    let logits = res
        .first()
        .ok_or_else(|| Error::Input("model returned no output".into()))?;
    let view = logits.to_plain_array_view::<f32>().map_err(run_err)?;
    let flat: Vec<f32> = view.iter().copied().collect();
    if flat.len() != padded * 2 {
        return Err(Error::Run {
            path: ctx.path.to_path_buf(),
            message: format!(
                "logits have {} values for {padded} frames, expected {}",
                flat.len(),
                padded * 2
            ),
        });
    }
    out.extend(flat.chunks_exact(2).take(len).map(|c| [c[0], c[1]]));
    Ok(())
}

/// Run frames `range` of `batch` on `state`: in runs of the plan's fixed batch size (the last
/// zero-padded), or all at once on a symbolic plan.
fn run_share(
    ctx: &RunCtx<'_>,
    state: &mut TypedSimpleState,
    batch: &Batch,
    range: std::ops::Range<usize>,
    fixed: Option<usize>,
    out: &mut Vec<[f32; 2]>,
) -> Result<()> {
    let size = fixed.unwrap_or(range.len().max(1));
    let mut start = range.start;
    while start < range.end {
        let len = size.min(range.end - start);
        run_chunk(ctx, state, batch, start, len, size, out, None)?;
        start += len;
    }
    Ok(())
}

impl curb_report::LogitsSource for OnnxModel {
    fn branches(&self) -> Branches {
        OnnxModel::branches(self)
    }
    fn preprocess(&self) -> Preprocess {
        OnnxModel::preprocess(self)
    }
    fn logits(
        &mut self,
        batch: &Batch,
    ) -> std::result::Result<Vec<[f32; 2]>, curb_report::eval::SourceError> {
        Ok(self.run(batch)?)
    }
    fn runtime(&self) -> &'static str {
        "tract"
    }
    fn threshold(&self) -> f64 {
        self.meta().decision_threshold
    }
}
