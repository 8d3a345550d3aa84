//! `curbfuse predict`: run an exported `.onnx` model (tract) on one frame or every frame of a
//! dataset; class, probability, logits and latency per frame.
use std::path::{Path, PathBuf};
use std::time::Instant;

use curb_data::{Dataset, LeddarDistances, N_CHANNELS};
use curb_infer::{Batch, InferOptions, OnnxModel};
use curb_report::Prediction;
use serde::Serialize;

use crate::bad_input;
use crate::eval::{self, EvalOptions, SplitSel};

/// Arguments of `curbfuse predict`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The exported model (`.onnx`).
    #[arg(long)]
    pub model: PathBuf,
    /// One camera image (PNG/JPEG).
    #[arg(long, conflicts_with = "data")]
    pub image: Option<PathBuf>,
    /// One Leddar frame: 16 distances in metres, comma-separated, channel 1 first; an empty
    /// field or `-` is no echo.
    #[arg(long, conflicts_with = "data", allow_hyphen_values = true)]
    pub leddar: Option<String>,
    /// Predict every frame of this dataset directory.
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// Print JSON (`{"frames": [...]}`) instead of text.
    #[arg(long)]
    pub json: bool,
    /// tract worker threads.
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
    /// Also write the preprocessed inputs and tract's logits of every frame to this JSON file
    /// (`{"batch", "image", "leddar", "logits"}`, flat row-major), for ci/onnx_check.py.
    #[arg(long)]
    pub dump: Option<PathBuf>,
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
pub fn parse_leddar(s: &str) -> anyhow::Result<LeddarDistances> {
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

/// Every frame's preprocessed inputs and logits, for `--dump`.
#[derive(Debug, Default)]
struct Dump {
    inputs: Batch,
    logits: Vec<[f32; 2]>,
}

impl Dump {
    fn write(&self, path: &Path) -> anyhow::Result<()> {
        let opt = |v: &[f32]| (!v.is_empty()).then(|| v.to_vec());
        let doc = serde_json::json!({
            "batch": self.inputs.len(),
            "image": opt(self.inputs.image()),
            "leddar": opt(self.inputs.leddar()),
            "logits": self.logits,
        });
        std::fs::write(path, serde_json::to_string(&doc)?)
            .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
    }
}

/// Latency = preprocessing (normalization) + tract, not the image decode.
fn predict_one(
    model: &mut OnnxModel,
    batch: &mut Batch,
    image: Option<&curb_data::GrayFrame>,
    leddar: Option<&LeddarDistances>,
    dump: &mut Dump,
) -> anyhow::Result<([f32; 2], f64)> {
    let t0 = Instant::now();
    batch.clear();
    batch.push(model.branches(), &model.preprocess(), image, leddar)?;
    let l = model.run(batch)?;
    let ms = t0.elapsed().as_secs_f64() * 1e3;
    let logits = l.first().copied().unwrap_or([0.0, 0.0]);
    let b = model.branches();
    dump.inputs.push_normalized(
        b,
        b.uses_camera().then(|| batch.image()),
        b.uses_leddar().then(|| batch.leddar()),
    )?;
    dump.logits.push(logits);
    Ok((logits, ms))
}

fn frame(
    image: Option<String>,
    session: Option<String>,
    timestamp_ms: Option<i64>,
    logits: [f32; 2],
    latency_ms: f64,
) -> Frame {
    let p = Prediction::from_logits(curb_data::Label::Negative, logits, String::new());
    Frame {
        image,
        session,
        timestamp_ms,
        class: p.predicted.as_str(),
        p_positive: p.p_positive,
        logits,
        latency_ms,
    }
}

fn single(model: &mut OnnxModel, args: &Args, dump: &mut Dump) -> anyhow::Result<Vec<Frame>> {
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
    let mut batch = Batch::new();
    let (logits, ms) = predict_one(model, &mut batch, image.as_ref(), leddar.as_ref(), dump)?;
    let shown = args
        .image
        .as_deref()
        .filter(|_| b.uses_camera())
        .map(display);
    Ok(vec![frame(shown, None, None, logits, ms)])
}

fn display(p: &Path) -> String {
    p.display().to_string()
}

fn dataset(model: &mut OnnxModel, dir: &Path, dump: &mut Dump) -> anyhow::Result<Vec<Frame>> {
    let ds = Dataset::open(dir)?;
    let b = model.branches();
    let opts = EvalOptions {
        split: SplitSel::All,
        ..EvalOptions::default()
    };
    let samples = eval::select_samples(&ds, b, &opts)?;
    let mut batch = Batch::new();
    let mut out = Vec::with_capacity(samples.len());
    for s in &samples {
        let (img, led) = eval::sample_inputs(&ds, s, b)?;
        let (logits, ms) = predict_one(model, &mut batch, img.as_ref(), led.as_ref(), dump)?;
        let image = s
            .camera
            .and_then(|i| ds.camera.as_ref()?.get(i))
            .map(|r| r.path.display().to_string());
        out.push(frame(image, s.session.clone(), s.timestamp_ms, logits, ms));
    }
    Ok(out)
}

/// Run the command.
pub fn run(args: Args) -> anyhow::Result<()> {
    let mut model = OnnxModel::load(
        &args.model,
        InferOptions {
            threads: args.threads.max(1),
            // Frames run one at a time: a plan made for batch 1.
            batch: Some(1),
        },
    )
    .map_err(bad_input)?;
    let mut dump = Dump::default();
    let frames = match &args.data {
        Some(dir) => dataset(&mut model, dir, &mut dump)?,
        None => {
            if args.image.is_none() && args.leddar.is_none() {
                return Err(bad_input(anyhow::anyhow!(
                    "give --image PATH and/or --leddar d1,…,d16, or --data DIR"
                )));
            }
            single(&mut model, &args, &mut dump)?
        }
    };
    if let Some(p) = &args.dump {
        dump.write(p)?;
    }
    if args.json {
        let doc = serde_json::json!({ "frames": frames });
        println!("{}", serde_json::to_string_pretty(&doc)?);
        return Ok(());
    }
    for f in &frames {
        let id = match (&f.image, &f.session, f.timestamp_ms) {
            (Some(i), _, _) => i.clone(),
            (None, Some(s), Some(t)) => format!("{s}@{t}"),
            _ => "frame".into(),
        };
        println!(
            "{id}  {:<8} p_positive {:.4}  logits [{:.4}, {:.4}]  {:.2} ms",
            f.class, f.p_positive, f.logits[0], f.logits[1], f.latency_ms
        );
    }
    if frames.len() > 1 {
        let mut ms: Vec<f64> = frames.iter().map(|f| f.latency_ms).collect();
        ms.sort_by(f64::total_cmp);
        println!(
            "{} frames, latency median {:.2} ms (tract, {} thread(s))",
            frames.len(),
            ms[ms.len() / 2],
            model.threads()
        );
    }
    Ok(())
}
