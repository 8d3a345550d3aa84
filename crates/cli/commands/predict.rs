//! `curbfuse predict`: run an exported `.onnx` model (tract) on one frame or every frame of a
//! dataset; class, probability, logits and latency per frame.
use std::path::{Path, PathBuf};
use std::time::Instant;

use curb_data::{Branches, Dataset, LeddarDistances, N_CHANNELS};
use curb_infer::{Batch, InferOptions, OnnxModel};
use curb_report::eval::{self, BatchDone, EvalOptions, SplitChoice};
use serde::Serialize;

use crate::bad_input;

/// Arguments of `curbfuse predict`.
#[derive(Debug, clap::Args)]
pub(crate) struct Args {
    /// The exported model (`.onnx`).
    #[arg(long)]
    pub(crate) model: PathBuf,
    /// One camera image (PNG/JPEG).
    #[arg(long, conflicts_with = "data")]
    pub(crate) image: Option<PathBuf>,
    /// One Leddar frame: 16 distances in metres, comma-separated, channel 1 first; an empty
    /// field or `-` is no echo.
    #[arg(long, conflicts_with = "data", allow_hyphen_values = true)]
    pub(crate) leddar: Option<String>,
    /// The mounting of the Leddar that measured `--leddar`: a TOML file with `mount_height_m` and
    /// `channel_depression_deg` (the `[leddar]` table of a dataset.toml, or the dataset.toml
    /// itself); default the walker's reference mounting (0.9 m, 14°–44°). Only a model whose
    /// Leddar input is a ground profile uses it.
    #[arg(long, conflicts_with = "data")]
    pub(crate) leddar_geometry: Option<PathBuf>,
    /// Predict every frame of this dataset directory.
    #[arg(long)]
    pub(crate) data: Option<PathBuf>,
    /// Write JSON (`{"frames": [...]}`) instead of text: to PATH, or to stdout when no PATH (or
    /// `-`) is given. Frames are written as they are predicted.
    #[arg(long, value_name = "PATH", num_args = 0..=1, default_missing_value = "-")]
    pub(crate) json: Option<PathBuf>,
    /// Threads: with --data, frames run side by side, one per thread; a single frame runs with
    /// them all inside tract.
    #[arg(long, default_value_t = 1)]
    pub(crate) threads: usize,
    /// Decide at this threshold on p(positive) instead of the model's own (its
    /// `decision_threshold` metadata).
    #[arg(long)]
    pub(crate) threshold: Option<f64>,
    /// Also write the preprocessed inputs and tract's logits of every frame to this JSON file
    /// (`{"batch", "image", "leddar", "logits"}`, flat row-major), for ci/onnx_check.py.
    #[arg(long)]
    pub(crate) dump: Option<PathBuf>,
}

/// One predicted frame (the JSON format).
#[derive(Debug, Serialize)]
struct Frame {
    image: Option<String>,
    session: Option<String>,
    timestamp_ms: Option<i64>,
    class: &'static str,
    p_positive: f32,
    logits: [f32; 2],
    latency_ms: f64,
}

/// Parse `d1,…,d16` (metres; empty or `-` = no echo).
pub(crate) fn parse_leddar(s: &str) -> anyhow::Result<LeddarDistances> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    if parts.len() != N_CHANNELS {
        anyhow::bail!(
            "--leddar: expected {N_CHANNELS} comma-separated distances, got {}",
            parts.len()
        );
    }
    let mut d = [None; N_CHANNELS];
    for (i, (p, o)) in parts.iter().zip(d.iter_mut()).enumerate() {
        if p.is_empty() || *p == "-" {
            continue;
        }
        let v: f32 = p
            .parse()
            .map_err(|_| anyhow::anyhow!("--leddar: channel {}: `{p}` is not a number", i + 1))?;
        if !v.is_finite() || v < 0.0 {
            anyhow::bail!(
                "--leddar: channel {}: distance {v} must be ≥ 0 metres",
                i + 1
            );
        }
        *o = Some(v);
    }
    Ok(d)
}

/// Every frame's preprocessed inputs and logits, for `--dump` (held in memory only then).
#[derive(Debug, Default)]
struct Dump {
    inputs: Batch,
    logits: Vec<[f32; 2]>,
}

impl Dump {
    fn add(&mut self, b: Branches, batch: &Batch, logits: &[[f32; 2]]) {
        if b.uses_camera() {
            self.inputs.images.extend_from_slice(batch.image());
        }
        if b.uses_leddar() {
            self.inputs.leddar.extend_from_slice(batch.leddar());
        }
        self.inputs.n += batch.len();
        self.logits.extend_from_slice(logits);
    }

    fn write(&self, path: &Path) -> anyhow::Result<()> {
        let opt = |v: &[f32]| (!v.is_empty()).then(|| v.to_vec());
        let doc = serde_json::json!({
            "batch": self.inputs.len(),
            "image": opt(self.inputs.image()),
            "leddar": opt(self.inputs.leddar()),
            "logits": self.logits,
        });
        curb_data::write::write_atomic(path, serde_json::to_string(&doc)?.as_bytes())?;
        Ok(())
    }
}

fn frame(
    image: Option<String>,
    session: Option<String>,
    timestamp_ms: Option<i64>,
    logits: [f32; 2],
    latency_ms: f64,
    threshold: f64,
) -> Frame {
    Frame {
        image,
        session,
        timestamp_ms,
        class: curb_data::contract::decide(logits, threshold).as_str(),
        p_positive: curb_data::contract::p_positive(logits),
        logits,
        latency_ms,
    }
}

/// Prints frames as they come: text lines, or one JSON document `{"frames": [...]}` written
/// frame by frame (the same bytes `serde_json::to_string_pretty` gives for the whole document).
struct Printer {
    json: bool,
    /// `--json FILE`: the document, written atomically at the end.
    file: Option<(PathBuf, String)>,
    count: usize,
    latencies_ms: Vec<f64>,
}

impl Printer {
    fn new(json: Option<&Path>) -> Self {
        Printer {
            json: json.is_some(),
            file: json
                .filter(|p| p.as_os_str() != "-")
                .map(|p| (p.to_path_buf(), String::new())),
            count: 0,
            latencies_ms: Vec::new(),
        }
    }

    /// JSON text to stdout, or to the `--json FILE` document.
    fn emit(&mut self, text: &str) -> anyhow::Result<()> {
        match &mut self.file {
            Some((_, doc)) => doc.push_str(text),
            None => out!("{text}")?,
        }
        Ok(())
    }

    fn frame(&mut self, f: &Frame) -> anyhow::Result<()> {
        if self.json {
            // Through a `Value`, as the whole document was: sorted keys, numbers as f64.
            let body = serde_json::to_string_pretty(&serde_json::to_value(f)?)?;
            let sep = if self.count == 0 {
                "{\n  \"frames\": [\n"
            } else {
                ",\n"
            };
            self.emit(&format!("{sep}{}", indent(&body, "    ")))?;
        } else {
            let id = match (&f.image, &f.session, f.timestamp_ms) {
                (Some(i), _, _) => i.clone(),
                (None, Some(s), Some(t)) => format!("{s}@{t}"),
                _ => "frame".into(),
            };
            outln!(
                "{id}  {:<8} p_positive {:.4}  logits [{:.4}, {:.4}]  {:.2} ms",
                f.class,
                f.p_positive,
                f.logits[0],
                f.logits[1],
                f.latency_ms
            )?;
        }
        self.count += 1;
        self.latencies_ms.push(f.latency_ms);
        Ok(())
    }

    fn finish(mut self, threads: usize) -> anyhow::Result<()> {
        if self.json {
            if self.count == 0 {
                self.emit("{\n  \"frames\": []\n}\n")?;
            } else {
                self.emit("\n  ]\n}\n")?;
            }
            if let Some((path, doc)) = &self.file {
                curb_data::write::write_atomic(path, doc.as_bytes())?;
                outln!("{} frames written to {}", self.count, path.display())?;
            }
            return Ok(());
        }
        if self.count > 1 {
            self.latencies_ms.sort_by(f64::total_cmp);
            outln!(
                "{} frames, latency median {:.2} ms (tract, {threads} thread(s))",
                self.count,
                self.latencies_ms[self.latencies_ms.len() / 2]
            )?;
        }
        Ok(())
    }
}

/// `text` with every line prefixed by `pad`.
fn indent(text: &str, pad: &str) -> String {
    text.lines()
        .map(|l| format!("{pad}{l}"))
        .collect::<Vec<_>>()
        .join("\n")
}

/// The decision threshold: `--threshold`, else the model's.
fn threshold(model: &OnnxModel, args: &Args) -> f64 {
    args.threshold.unwrap_or(model.meta().decision_threshold)
}

fn single(model: &mut OnnxModel, args: &Args, dump: &mut Dump) -> anyhow::Result<Frame> {
    let b = model.branches();
    let image = match (&args.image, b.uses_camera()) {
        (Some(p), true) => Some(curb_data::preprocess::load_gray_frame(p)?),
        (None, true) => {
            return Err(bad_input(anyhow::anyhow!(
                "a {b} model needs --image PATH (or --data DIR)"
            )));
        }
        _ => None,
    };
    let leddar = match (&args.leddar, b.uses_leddar()) {
        (Some(s), true) => Some(parse_leddar(s).map_err(bad_input)?),
        (None, true) => {
            return Err(bad_input(anyhow::anyhow!(
                "a {b} model needs --leddar d1,…,d16 (or --data DIR)"
            )));
        }
        _ => None,
    };
    // Latency = preprocessing (normalization) + tract, not the image decode.
    let t0 = Instant::now();
    let mut batch = Batch::new();
    let geometry = match &args.leddar_geometry {
        Some(p) => curb_data::read::read_geometry_toml(p).map_err(bad_input)?,
        None => curb_data::LeddarGeometry::default(),
    };
    batch.push(
        b,
        &model.preprocess(),
        image.as_ref(),
        leddar.as_ref(),
        &geometry,
    )?;
    let l = model.run(&batch)?;
    let ms = t0.elapsed().as_secs_f64() * 1e3;
    let logits = l.first().copied().unwrap_or([0.0, 0.0]);
    dump.add(b, &batch, &[logits]);
    let shown = args
        .image
        .as_deref()
        .filter(|_| b.uses_camera())
        .map(|p| p.display().to_string());
    Ok(frame(shown, None, None, logits, ms, threshold(model, args)))
}

/// Every frame of a dataset through the evaluation path, one frame per tract run (a frame for
/// each worker at a time), printed as it is predicted.
fn dataset(
    model: &mut OnnxModel,
    dir: &Path,
    dump: Option<&mut Dump>,
    printer: &mut Printer,
    threshold: f64,
) -> anyhow::Result<()> {
    let ds = Dataset::open(dir)?;
    let b = model.branches();
    let chosen = eval::choose(
        &ds,
        b,
        model.meta().run_split.as_ref(),
        SplitChoice::All,
        None,
    )
    .map_err(crate::eval::report_err)?;
    let samples = &chosen.selection.samples;
    let workers = model.workers();
    let mut dump = dump;
    let mut failure: Option<anyhow::Error> = None;
    let mut observe = |done: BatchDone<'_>| -> eval::ObserverResult {
        if let Some(d) = dump.as_deref_mut() {
            let logits: Vec<[f32; 2]> = done.predictions.iter().filter_map(|p| p.logits).collect();
            d.add(b, done.batch, &logits);
        }
        // The workers run their frames side by side: a frame's latency is the batch's time over
        // the frames each worker ran.
        let rounds = done.indices.len().div_ceil(workers).max(1);
        let ms = done.took.as_secs_f64() * 1e3 / rounds as f64;
        for (&i, p) in done.indices.iter().zip(done.predictions) {
            let s = &samples[i];
            let image = s
                .camera
                .and_then(|c| ds.camera.as_ref()?.get(c))
                .map(|r| r.path.display().to_string());
            let f = frame(
                image,
                s.session.clone(),
                s.timestamp_ms,
                p.logits.unwrap_or([0.0, 0.0]),
                ms,
                threshold,
            );
            if let Err(e) = printer.frame(&f) {
                let msg = e.to_string();
                failure = Some(e);
                return Err(msg.into());
            }
        }
        Ok(())
    };
    let opts = EvalOptions {
        batch_size: workers,
        worst_errors: 0,
        threshold: Some(threshold),
        ..EvalOptions::default()
    };
    let res = eval::run(
        model,
        &ds,
        samples,
        &chosen.indices,
        None,
        &opts,
        Some(&mut observe),
    );
    match (res, failure) {
        (_, Some(e)) => Err(e),
        (Err(e), None) => Err(crate::eval::report_err(e)),
        (Ok(_), None) => Ok(()),
    }
}

/// Run the command.
pub(crate) fn run(args: Args) -> anyhow::Result<()> {
    // A plan made for batch 1: a dataset's frames run one at a time on one state per thread
    // (each frame's latency is its own run's), a single frame with every thread inside its run.
    let threads = args.threads.max(1);
    let opts = if args.data.is_some() {
        InferOptions::stream(threads)
    } else {
        InferOptions {
            threads,
            workers: 1,
            batch: Some(1),
            tract_conv: false,
        }
    };
    let mut model = OnnxModel::load(&args.model, opts).map_err(bad_input)?;
    if let Some(t) = args.threshold {
        curb_data::contract::check_threshold(t)
            .map_err(|m| bad_input(anyhow::anyhow!("--threshold: {m}")))?;
    }
    let mut dump = args.dump.as_ref().map(|_| Dump::default());
    let mut printer = Printer::new(args.json.as_deref());
    match &args.data {
        Some(dir) => {
            let t = threshold(&model, &args);
            dataset(&mut model, dir, dump.as_mut(), &mut printer, t)?
        }
        None => {
            if args.image.is_none() && args.leddar.is_none() {
                return Err(bad_input(anyhow::anyhow!(
                    "give --image PATH and/or --leddar d1,…,d16, or --data DIR"
                )));
            }
            let mut d = Dump::default();
            let f = single(&mut model, &args, &mut d)?;
            if dump.is_some() {
                dump = Some(d);
            }
            printer.frame(&f)?;
        }
    }
    printer.finish(threads)?;
    if let (Some(p), Some(d)) = (&args.dump, &dump) {
        d.write(p)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streamed_json_is_what_serde_writes_for_the_whole_document() {
        let frames: Vec<Frame> = (0..3)
            .map(|i| {
                frame(
                    Some(format!("f{i}.png")),
                    None,
                    Some(i),
                    [0.1, i as f32],
                    1.5,
                    0.5,
                )
            })
            .collect();
        let whole = serde_json::to_string_pretty(&serde_json::json!({ "frames": frames })).unwrap();
        let mut streamed = String::new();
        for (k, f) in frames.iter().enumerate() {
            let sep = if k == 0 {
                "{\n  \"frames\": [\n"
            } else {
                ",\n"
            };
            streamed.push_str(sep);
            let v = serde_json::to_value(f).unwrap();
            streamed.push_str(&indent(&serde_json::to_string_pretty(&v).unwrap(), "    "));
        }
        streamed.push_str("\n  ]\n}");
        assert_eq!(streamed, whole);
        let empty: Vec<Frame> = Vec::new();
        assert_eq!(
            serde_json::to_string_pretty(&serde_json::json!({ "frames": empty })).unwrap(),
            "{\n  \"frames\": []\n}"
        );
    }
}
