//! `curbfuse bench onnx --model FILE.onnx`: tract latency at batch 1 (median, p99) and throughput
//! on batches of 32 frames (a plan for `curb_infer::FRAMES_BATCH` frames, one state per worker
//! thread, as `val` runs; and for comparison a plan made for batch 32), on deterministic
//! pseudo-random inputs. bench/ort_bench.py measures onnxruntime on the same file for the
//! side-by-side ratio.
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use curb_data::N_CHANNELS;
use curb_data::preprocess::IMAGE_PIXELS;
use curb_infer::{Batch, InferOptions, OnnxModel};
use serde::Serialize;

use crate::bad_input;

/// Arguments of `curbfuse bench onnx`.
#[derive(Debug, clap::Args)]
pub(crate) struct Args {
    /// Exported `.onnx` model: tract batch-1 latency (median, p99) and batch-32 throughput.
    #[arg(long)]
    model: PathBuf,
    /// Threads: the batch-1 latency runs one frame with this many tract threads, the
    /// throughput this many workers, each on its own share of the frames (1 = the device
    /// default).
    #[arg(long, default_value_t = 1)]
    threads: usize,
    /// Write the figures as JSON (`{"batch1_median_ms", "batch1_p99_ms", "batch32_fps",
    /// "threads", "batch1_symbolic_median_ms", "batch32_plan_fps", "profile", "conv"}`).
    #[arg(long)]
    json: Option<PathBuf>,
    /// Also time every node of tract's batch-1 plan and print where the time goes (per node and
    /// per operator kind).
    #[arg(long)]
    profile: bool,
    /// Run the convolutions on tract's own plan (Pad + im2col + matrix kernel) instead of
    /// curb-infer's `PlaneConv`, to compare the two.
    #[arg(long)]
    tract_conv: bool,
}

/// The `--json` document.
#[derive(Debug, Clone, Serialize)]
pub(crate) struct BenchResult {
    /// Median batch-1 latency, milliseconds (plan specialized to batch 1).
    pub(crate) batch1_median_ms: f64,
    /// 99th-percentile batch-1 latency, milliseconds (plan specialized to batch 1).
    pub(crate) batch1_p99_ms: f64,
    /// Frames per second on batches of 32: the plan `val` runs (`curb_infer::FRAMES_BATCH`
    /// frames a run), one state per worker.
    pub(crate) batch32_fps: f64,
    /// Threads (of one run for the latency, workers for the throughput).
    pub(crate) threads: usize,
    /// Median batch-1 latency of the plan optimized with the batch axis left symbolic, ms.
    pub(crate) batch1_symbolic_median_ms: f64,
    /// Frames per second at batch 32 on a plan specialized to batch 32 (`threads` tract
    /// threads inside each run).
    pub(crate) batch32_plan_fps: f64,
    /// The build the figures come from: `release` (no debug assertions in curbfuse or its
    /// dependencies) or `dev`.
    pub(crate) profile: &'static str,
    /// Which convolution ran: `plane` (curb-infer's `PlaneConv`) or `tract`.
    pub(crate) conv: &'static str,
}

/// Deterministic inputs in [-1, 1] ([`Batch::synthetic`]), `n` frames, for the model's branches.
fn batch(model: &OnnxModel, n: usize, seed: u64) -> anyhow::Result<Batch> {
    let s = Batch::synthetic(n, seed);
    let mut b = Batch::new();
    for (img, led) in s
        .images
        .chunks_exact(IMAGE_PIXELS)
        .zip(s.leddar.chunks_exact(N_CHANNELS))
    {
        b.push_normalized(model.branches(), Some(img), Some(led))?;
    }
    Ok(b)
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    let i = ((sorted.len() - 1) as f64 * q).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

/// Batch-1 latencies of `model`, sorted, ms (≥ 300 runs or 3 s after 20 warm-up runs).
pub(crate) fn latencies(model: &mut OnnxModel) -> anyhow::Result<Vec<f64>> {
    let one = batch(model, 1, 7)?;
    for _ in 0..20 {
        model.run(&one)?;
    }
    let mut ms = Vec::new();
    let start = Instant::now();
    while ms.len() < 300 || (start.elapsed() < Duration::from_secs(3) && ms.len() < 5000) {
        let t = Instant::now();
        model.run(&one)?;
        ms.push(t.elapsed().as_secs_f64() * 1e3);
        if start.elapsed() > Duration::from_secs(20) {
            break;
        }
    }
    ms.sort_by(f64::total_cmp);
    Ok(ms)
}

/// Frames/s of `model` at batch 32 (≥ 5 runs or 3 s after one warm-up run).
pub(crate) fn throughput32(model: &mut OnnxModel) -> anyhow::Result<f64> {
    let b32 = batch(model, 32, 11)?;
    model.run(&b32)?;
    let (mut runs, start) = (0usize, Instant::now());
    while runs < 5 || start.elapsed() < Duration::from_secs(3) {
        model.run(&b32)?;
        runs += 1;
        if start.elapsed() > Duration::from_secs(20) {
            break;
        }
    }
    Ok((runs * 32) as f64 / start.elapsed().as_secs_f64())
}

/// Measure the model at `path`: batch-1 latency with a plan specialized to batch 1 (what
/// `predict` runs on a device), throughput on batches of 32 with the plan for
/// `curb_infer::FRAMES_BATCH` frames and one state per worker (what `val` runs), and for
/// comparison batch-1 latency of the symbolic-batch plan and throughput of a plan specialized
/// to 32.
pub(crate) fn measure(
    path: &Path,
    threads: usize,
    tract_conv: bool,
) -> anyhow::Result<(BenchResult, OnnxModel)> {
    let threads = threads.max(1);
    let load = |opts| OnnxModel::load(path, opts).map_err(bad_input);
    let single = |batch| InferOptions {
        threads,
        workers: 1,
        batch,
        tract_conv,
    };
    let mut one = load(single(Some(1)))?;
    let ms = latencies(&mut one)?;
    let fps = throughput32(&mut load(InferOptions {
        tract_conv,
        ..InferOptions::frames(threads)
    })?)?;
    let sym = latencies(&mut load(single(None))?)?;
    let plan32 = throughput32(&mut load(single(Some(32)))?)?;
    Ok((
        BenchResult {
            batch1_median_ms: percentile(&ms, 0.5),
            batch1_p99_ms: percentile(&ms, 0.99),
            batch32_fps: fps,
            threads,
            batch1_symbolic_median_ms: percentile(&sym, 0.5),
            batch32_plan_fps: plan32,
            profile: crate::build_profile(),
            conv: if tract_conv { "tract" } else { "plane" },
        },
        one,
    ))
}

/// Run the benchmark on `model` with `threads` tract threads; print it and write `json`.
pub(crate) fn run(args: Args) -> anyhow::Result<()> {
    let (r, mut m) = measure(&args.model, args.threads, args.tract_conv)?;
    outln!(
        "tract {} ({} model, {} thread(s), {} build, {} convolution): batch 1 median {:.3} ms, \
         p99 {:.3} ms \
         ({:.0} frames/s); batches of 32 {:.1} frames/s (plan for {} frame(s), {} worker(s)); \
         for comparison: batch 1 on the symbolic-batch plan {:.3} ms, a plan for batch 32 \
         {:.1} frames/s",
        args.model.display(),
        m.branches(),
        r.threads,
        r.profile,
        r.conv,
        r.batch1_median_ms,
        r.batch1_p99_ms,
        1e3 / r.batch1_median_ms.max(1e-9),
        r.batch32_fps,
        curb_infer::FRAMES_BATCH,
        r.threads,
        r.batch1_symbolic_median_ms,
        r.batch32_plan_fps
    )?;
    if args.profile {
        print_profile(&mut m)?;
    }
    if let Some(j) = args.json.as_deref() {
        std::fs::write(j, serde_json::to_string_pretty(&r)?)
            .map_err(|e| anyhow::anyhow!("{}: {e}", j.display()))?;
    }
    Ok(())
}

/// Print where tract's batch-1 plan spends its time: by operator kind, then the slowest nodes.
fn print_profile(m: &mut OnnxModel) -> anyhow::Result<()> {
    const RUNS: usize = 100;
    let one = batch(m, 1, 7)?;
    m.node_profile(&one, 10)?;
    let nodes = m.node_profile(&one, RUNS)?;
    let total: f64 = nodes.iter().map(|n| n.ms).sum();
    let mut by_op: std::collections::BTreeMap<&str, (f64, usize)> = Default::default();
    for n in &nodes {
        let e = by_op.entry(n.op.as_str()).or_default();
        e.0 += n.ms;
        e.1 += 1;
    }
    let mut ops: Vec<_> = by_op.into_iter().collect();
    ops.sort_by(|a, b| b.1.0.total_cmp(&a.1.0));
    outln!(
        "profile: batch-1 plan, {} nodes, {total:.3} ms per run inside nodes ({RUNS} runs)",
        nodes.len()
    )?;
    outln!("  by operator:")?;
    for (op, (ms, count)) in ops.iter().filter(|o| o.1.0 > 0.0).take(12) {
        outln!(
            "    {op:<24} {count:>3} nodes {ms:>8.3} ms {:>5.1} %",
            100.0 * ms / total.max(1e-12)
        )?;
    }
    outln!("  slowest nodes:")?;
    for n in nodes.iter().take(12) {
        let detail: String = n.detail.chars().take(220).collect();
        outln!(
            "    {:>8.3} ms {:>5.1} %  {} ({})  {detail}",
            n.ms,
            100.0 * n.ms / total.max(1e-12),
            n.name,
            n.op
        )?;
    }
    Ok(())
}
