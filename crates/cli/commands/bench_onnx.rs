//! `curbfuse bench --model FILE.onnx`: tract latency at batch 1 (median, p99) and throughput at
//! batch 32, on deterministic pseudo-random inputs. bench/ort_bench.py measures onnxruntime on
//! the same file for the side-by-side ratio.
use std::path::Path;
use std::time::{Duration, Instant};

use curb_data::N_CHANNELS;
use curb_data::preprocess::IMAGE_PIXELS;
use curb_infer::{Batch, InferOptions, OnnxModel};
use serde::Serialize;

use crate::bad_input;

/// The `--json` document.
#[derive(Debug, Clone, Serialize)]
pub struct BenchResult {
    /// Median batch-1 latency, milliseconds.
    pub batch1_median_ms: f64,
    /// 99th-percentile batch-1 latency, milliseconds.
    pub batch1_p99_ms: f64,
    /// Frames per second at batch 32.
    pub batch32_fps: f64,
    /// tract worker threads.
    pub threads: usize,
}

/// Deterministic inputs in [-1, 1] (xorshift), `n` frames.
fn batch(model: &OnnxModel, n: usize, seed: u64) -> anyhow::Result<Batch> {
    let mut s = seed | 1;
    let mut next = || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0
    };
    let mut b = Batch::new();
    for _ in 0..n {
        let img: Vec<f32> = (0..IMAGE_PIXELS).map(|_| next()).collect();
        let led: Vec<f32> = (0..N_CHANNELS).map(|_| next()).collect();
        b.push_normalized(model.branches(), Some(img.as_slice()), Some(led.as_slice()))?;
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

/// Measure `model` and return the numbers (batch 1: ≥ 300 runs or 3 s; batch 32: ≥ 5 runs or 3 s,
/// after warm-up).
pub fn measure(model: &mut OnnxModel) -> anyhow::Result<BenchResult> {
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
    let fps = (runs * 32) as f64 / start.elapsed().as_secs_f64();
    Ok(BenchResult {
        batch1_median_ms: percentile(&ms, 0.5),
        batch1_p99_ms: percentile(&ms, 0.99),
        batch32_fps: fps,
        threads: model.threads(),
    })
}

/// Run the benchmark on `model` with `threads` tract threads; print it and write `json`.
pub fn run(model: &Path, threads: usize, json: Option<&Path>) -> anyhow::Result<()> {
    let mut m = OnnxModel::load(
        model,
        InferOptions {
            threads: threads.max(1),
        },
    )
    .map_err(bad_input)?;
    let r = measure(&mut m)?;
    println!(
        "tract {} ({} model, {} thread(s)): batch 1 median {:.3} ms, p99 {:.3} ms ({:.0} frames/s); \
         batch 32 {:.1} frames/s",
        model.display(),
        m.branches(),
        r.threads,
        r.batch1_median_ms,
        r.batch1_p99_ms,
        1e3 / r.batch1_median_ms.max(1e-9),
        r.batch32_fps
    );
    if let Some(j) = json {
        std::fs::write(j, serde_json::to_string_pretty(&r)?)
            .map_err(|e| anyhow::anyhow!("{}: {e}", j.display()))?;
    }
    Ok(())
}
