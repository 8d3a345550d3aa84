//! `curbfuse train`: train FusionNet (or one branch) from a TOML config into `runs/train/<name>/`.
//!
//! Without `--data` (and no `data.dir` in the config) the built-in simulated dataset is made
//! once under `runs/datasets/default-<frames>-<seed>-<interval>ms-sim<version>/` and reused
//! (`<version>` is [`curb_sim::SIM_VERSION`], so data of an older simulator is never reused).
//! With `--data DIR` the simulated frames of `data.sim_mix` are made and cached the same way and
//! join the train split.
use std::path::PathBuf;

use curb_model::Branches;
use curb_model::config::TrainConfig;

use crate::bad_input;
use crate::shared::training::{
    CliObserver, dataset_dir, describe, export_best, model_err, prepare,
};

/// Arguments of `curbfuse train`.
#[derive(Debug, Clone, clap::Args)]
pub(crate) struct Args {
    /// Training config (TOML); keys it omits take their defaults.
    #[arg(long)]
    pub(crate) config: Option<PathBuf>,
    /// Walker-dataset v1 directory (default: the config's `data.dir`, else the simulated default);
    /// its train split also gets `data.sim_mix` simulated frames of the widest variety.
    #[arg(long)]
    pub(crate) data: Option<PathBuf>,
    /// Epochs (overrides `train.epochs`, and turns `train.min_steps` off: the count is yours).
    #[arg(long)]
    pub(crate) epochs: Option<usize>,
    /// Start from these weights and fine-tune (overrides `train.weights`): a checkpoint such as
    /// a simulation-pretrained `runs/train/pretrain/weights/best`, or a run directory.
    #[arg(long)]
    pub(crate) weights: Option<PathBuf>,
    /// Choose the decision threshold on the val split that reaches this positive recall
    /// (overrides `train.target_recall`); it goes into the checkpoint and the export.
    #[arg(long, value_name = "RECALL")]
    pub(crate) target_recall: Option<f64>,
    /// Batch size (overrides `train.batch_size`).
    #[arg(long)]
    pub(crate) batch_size: Option<usize>,
    /// `fusion`, `camera` or `leddar` (overrides `model.branches`).
    #[arg(long)]
    pub(crate) branches: Option<Branches>,
    /// Seed (overrides `train.seed`).
    #[arg(long)]
    pub(crate) seed: Option<u64>,
    /// Where burn runs: `cpu`, `wgpu`, `cuda`, `cuda:N` (overrides `train.device`; GPU
    /// backends need the build's `wgpu` or `cuda` feature). A run resumes on any device.
    #[arg(long)]
    pub(crate) device: Option<curb_model::DeviceChoice>,
    /// Parent directory of runs.
    #[arg(long, default_value = "runs/train")]
    pub(crate) project: PathBuf,
    /// Run name (default `exp`, then `exp2`, …).
    #[arg(long)]
    pub(crate) name: Option<String>,
    /// Reuse an existing run directory of that name instead of making `<name>2`.
    #[arg(long)]
    pub(crate) exist_ok: bool,
    /// Continue the run `--name` (default: the latest run) from its `weights/last.ckpt`.
    #[arg(long)]
    pub(crate) resume: bool,
    /// Skip the ONNX export at the end.
    #[arg(long)]
    pub(crate) no_export: bool,
}

/// The config from `--config` (or defaults) with the command-line overrides applied and checked.
pub(crate) fn resolve_config(args: &Args) -> anyhow::Result<TrainConfig> {
    let mut cfg = match &args.config {
        Some(p) => TrainConfig::load(p).map_err(model_err)?,
        None => TrainConfig::default(),
    };
    apply_overrides(&mut cfg, args);
    cfg.check().map_err(model_err)?;
    Ok(cfg)
}

fn apply_overrides(cfg: &mut TrainConfig, args: &Args) {
    if let Some(d) = &args.data {
        cfg.data.dir = d.display().to_string();
    }
    if let Some(w) = &args.weights {
        cfg.train.weights = w.display().to_string();
    }
    if let Some(r) = args.target_recall {
        cfg.train.target_recall = Some(r);
    }
    if let Some(e) = args.epochs {
        cfg.train.epochs = e;
        cfg.train.min_steps = 0;
        // A curriculum's last stage absorbs a changed epoch count.
        let others: usize = cfg.curriculum.iter().rev().skip(1).map(|s| s.epochs).sum();
        if let Some(last) = cfg.curriculum.last_mut() {
            last.epochs = e.saturating_sub(others).max(1);
        }
    }
    if let Some(b) = args.batch_size {
        cfg.train.batch_size = b;
    }
    if let Some(b) = args.branches {
        cfg.model.branches = b;
    }
    if let Some(s) = args.seed {
        cfg.train.seed = s;
    }
    if let Some(d) = args.device {
        cfg.train.device = d;
    }
}

/// Run the command.
pub(crate) fn run(args: Args) -> anyhow::Result<()> {
    let (cfg, run_dir) = if args.resume {
        let dir = match &args.name {
            Some(n) => args.project.join(n),
            None => curb_model::train::latest_run(&args.project).ok_or_else(|| {
                bad_input(anyhow::anyhow!(
                    "--resume: no run with weights/last.ckpt under {}",
                    args.project.display()
                ))
            })?,
        };
        let stored = dir.join("config.toml");
        if !dir.join("weights").join("last.ckpt").is_file() {
            return Err(bad_input(anyhow::anyhow!(
                "--resume: {} has no weights/last.ckpt",
                dir.display()
            )));
        }
        let mut cfg = match &args.config {
            Some(p) => TrainConfig::load(p).map_err(model_err)?,
            None => TrainConfig::load(&stored).map_err(model_err)?,
        };
        apply_overrides(&mut cfg, &args);
        cfg.check().map_err(model_err)?;
        (cfg, dir)
    } else {
        let cfg = resolve_config(&args)?;
        let name = args.name.clone().unwrap_or_else(|| "exp".into());
        (
            cfg,
            curb_model::train::next_run_dir(&args.project, &name, args.exist_ok),
        )
    };
    let data_dir = dataset_dir(&cfg)?;
    curb_model::train::set_threads(cfg.train.threads);
    eprintln!(
        "train: {} → {} ({}, {})",
        data_dir.display(),
        run_dir.display(),
        cfg.model.to_burn().summary(),
        crate::shared::training::where_it_runs(cfg.train.device)
    );
    let mut data = prepare(&data_dir, &cfg)?;
    eprintln!("data: {}", describe(&data));
    for w in &data.warnings {
        eprintln!("warning: {w}");
    }
    let mut cfg = cfg;
    if let Some(note) = cfg.scale_to(data.epoch_train_len()) {
        eprintln!("note: {note}");
    }
    let mut obs = CliObserver::new("");
    let outcome = curb_model::train::train(&cfg, &mut data, &run_dir, args.resume, &mut obs)
        .map_err(model_err)?;
    if let Some(r) = &outcome.best_report {
        let row = outcome
            .rows
            .iter()
            .find(|row| row.epoch == outcome.best_epoch);
        outln!(
            "{} (val loss {:.5}, val acc {:.4})",
            cfg.train.monitor.kept_epoch(outcome.best_epoch),
            row.map_or(f64::NAN, |row| row.val_loss),
            row.map_or(f64::NAN, |row| row.val_acc)
        )?;
        out!("{}", r.to_text())?;
        if let Some(m) = read_operating(&run_dir) {
            outln!("{m}")?;
        }
    }
    if !args.no_export {
        export_best(&run_dir);
    }
    outln!("results in {}", run_dir.display())?;
    Ok(())
}

/// The decision threshold of the run's best checkpoint and the calibration of its val
/// probabilities, as `metrics.json` records them, with the operating point when
/// `train.target_recall` chose the threshold.
fn read_operating(run_dir: &std::path::Path) -> Option<String> {
    let text = std::fs::read_to_string(run_dir.join("metrics.json")).ok()?;
    let v: serde_json::Value = serde_json::from_str(&text).ok()?;
    let t = v.get("threshold")?.as_f64()?;
    let mut s = format!("decision threshold {t:.4}");
    if let Some(c) = v
        .get("calibration")
        .and_then(|c| serde_json::from_value::<curb_report::Calibration>(c.clone()).ok())
    {
        s.push_str(&format!("; {}", c.to_text()));
    }
    if let Some(o) = v
        .get("operating_point")
        .and_then(|o| serde_json::from_value::<curb_report::OperatingPoint>(o.clone()).ok())
    {
        s.push_str(&format!("\n{}", o.to_text()));
    }
    Some(s)
}
