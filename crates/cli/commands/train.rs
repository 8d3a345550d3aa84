//! `curbfuse train`: train FusionNet (or one branch) from a TOML config into `runs/train/<name>/`.
//!
//! Without `--data` (and no `data.dir` in the config) the built-in simulated dataset is made
//! once under `runs/datasets/default-<frames>-<seed>-<interval>ms-sim<version>/` and reused
//! (`<version>` is [`curb_sim::SIM_VERSION`], so data of an older simulator is never reused).
use std::io::IsTerminal;
use std::path::{Path, PathBuf};

use anyhow::Context;
use curb_model::config::TrainConfig;
use curb_model::train::{EpochRow, Observer};
use curb_model::{Branches, Error as ModelError};

use crate::bad_input;
use crate::progress::Progress;

/// Arguments of `curbfuse train`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// Training config (TOML); keys it omits take their defaults.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Walker-dataset v1 directory (default: the config's `data.dir`, else the simulated default).
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// Epochs (overrides `train.epochs`).
    #[arg(long)]
    pub epochs: Option<usize>,
    /// Batch size (overrides `train.batch_size`).
    #[arg(long)]
    pub batch_size: Option<usize>,
    /// `fusion`, `camera` or `leddar` (overrides `model.branches`).
    #[arg(long)]
    pub branches: Option<Branches>,
    /// Seed (overrides `train.seed`).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Parent directory of runs.
    #[arg(long, default_value = "runs/train")]
    pub project: PathBuf,
    /// Run name (default `exp`, then `exp2`, …).
    #[arg(long)]
    pub name: Option<String>,
    /// Reuse an existing run directory of that name instead of making `<name>2`.
    #[arg(long)]
    pub exist_ok: bool,
    /// Continue the run `--name` (default: the latest run) from its `weights/last.ckpt`.
    #[arg(long)]
    pub resume: bool,
    /// Skip the ONNX export at the end.
    #[arg(long)]
    pub no_export: bool,
}

/// Map a curb-model error to the CLI's exit codes (2 for bad input).
pub fn model_err(e: ModelError) -> anyhow::Error {
    if e.is_bad_input() {
        bad_input(e)
    } else {
        anyhow::Error::new(e)
    }
}

/// The config from `--config` (or defaults) with the command-line overrides applied and checked.
pub fn resolve_config(args: &Args) -> anyhow::Result<TrainConfig> {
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
    if let Some(e) = args.epochs {
        cfg.train.epochs = e;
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
}

/// The dataset directory of a config: `data.dir`, or the cached simulated default (made now when
/// missing).
pub fn dataset_dir(cfg: &TrainConfig) -> anyhow::Result<PathBuf> {
    if let Some(d) = cfg.data_dir() {
        return Ok(d);
    }
    let frames = cfg.data.frames as u64;
    let seed = cfg.data.sim_seed;
    let interval = cfg.data.sim_frame_interval_ms;
    // Keyed by the scene model's version too: a simulator that changed never reuses old frames.
    let version = curb_sim::SIM_VERSION;
    let name = format!("default-{frames}-{seed}-{interval}ms-sim{version}");
    let dir = PathBuf::from("runs").join("datasets").join(&name);
    if dir.join("dataset.toml").is_file() {
        return Ok(dir);
    }
    let parent = dir.parent().unwrap_or(Path::new("."));
    std::fs::create_dir_all(parent).with_context(|| format!("creating {}", parent.display()))?;
    // Simulate into a temp dir and rename: an interrupted simulation never looks complete.
    let tmp = parent.join(format!(".{name}.tmp-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    eprintln!(
        "simulating the built-in default dataset ({frames} frames, seed {seed}, one frame every \
         {interval} ms) into {}",
        dir.display()
    );
    let mut bar = Progress::new("simulate", frames);
    let sim_cfg = curb_sim::SimConfig {
        frame_interval_ms: interval,
        ..curb_sim::SimConfig::default()
    };
    let res = curb_sim::simulate(&sim_cfg, &tmp, frames, seed, &mut |done| bar.set(done, ""));
    bar.finish();
    if let Err(e) = res {
        let _ = std::fs::remove_dir_all(&tmp);
        return Err(anyhow::Error::new(e).context("simulating the default dataset"));
    }
    match std::fs::rename(&tmp, &dir) {
        Ok(()) => {}
        // Another process finished first: use its copy.
        Err(_) if dir.join("dataset.toml").is_file() => {
            let _ = std::fs::remove_dir_all(&tmp);
        }
        Err(e) => return Err(e).with_context(|| format!("renaming to {}", dir.display())),
    }
    Ok(dir)
}

/// Progress output: a bar per epoch on a TTY, and one plain summary line per epoch on stderr.
pub struct CliObserver {
    bar: Option<Progress>,
    tty: bool,
    /// Prefix of every line (e.g. the branch name in `compare`).
    pub prefix: String,
}

impl CliObserver {
    /// A new observer.
    pub fn new(prefix: &str) -> Self {
        CliObserver {
            bar: None,
            tty: std::io::stderr().is_terminal(),
            prefix: prefix.to_string(),
        }
    }
}

impl Observer for CliObserver {
    fn epoch_start(&mut self, epoch: usize, epochs: usize, steps: usize) {
        if self.tty {
            self.bar = Some(Progress::new(
                &format!("{}epoch {epoch}/{epochs}", self.prefix),
                steps as u64,
            ));
        }
    }
    fn step(&mut self, done: usize, loss: f64) {
        if let Some(b) = &mut self.bar {
            b.set(done as u64, &format!("loss {loss:.4}"));
        }
    }
    fn epoch_end(&mut self, r: &EpochRow, best: bool) {
        if let Some(b) = self.bar.take() {
            b.finish();
        }
        eprintln!(
            "{}epoch {:>3} [{}] {:>7.1}s  train loss {:.4} acc {:.4}  val loss {:.4} acc {:.4} \
             P/R pos {}/{}  lr {:.2e}{}",
            self.prefix,
            r.epoch,
            r.stage,
            r.time_s,
            r.train_loss,
            r.train_acc,
            r.val_loss,
            r.val_acc,
            curb_report::metrics::fmt_metric(r.val_precision_pos),
            curb_report::metrics::fmt_metric(r.val_recall_pos),
            r.lr,
            if best { "  *best" } else { "" }
        );
    }
    fn note(&mut self, msg: &str) {
        eprintln!("{}{msg}", self.prefix);
    }
}

/// Where decoded camera frames are cached (curb-data's u8 frame cache, one file per dataset,
/// keyed by the dataset's content): `runs/cache`, beside `runs/datasets`.
pub fn cache_dir() -> PathBuf {
    PathBuf::from("runs").join("cache")
}

/// Open, pair and split `data_dir` for `cfg`, building the frame cache with a progress bar.
pub fn prepare(data_dir: &Path, cfg: &TrainConfig) -> anyhow::Result<curb_model::data::Prepared> {
    let bar = std::cell::RefCell::new(None::<Progress>);
    let progress = |done: usize, total: usize| {
        let mut b = bar.borrow_mut();
        let p = b.get_or_insert_with(|| Progress::new("cache frames", total as u64));
        p.set(done as u64, "");
    };
    let data =
        curb_model::data::Prepared::open(data_dir, cfg, &cache_dir(), &progress).map_err(model_err);
    if let Some(p) = bar.into_inner() {
        p.finish();
    }
    data
}

/// Export `weights/best.ckpt` of a run to `best.onnx` (+ `model.json`) beside it, when this build
/// has the exporter; failures are reported, not fatal (the burn weights are the result).
pub fn export_best(run_dir: &Path) {
    let best = run_dir.join("weights").join("best.ckpt");
    let out = run_dir.join("best.onnx");
    let res = curb_model::Trained::load(&best)
        .and_then(|t| curb_model::export::export_trained(&t, &out, env!("CARGO_PKG_VERSION")));
    match res {
        Ok(_) => eprintln!("exported {}", out.display()),
        Err(e) => eprintln!(
            "note: ONNX export failed ({e}); the burn weights are in {}",
            best.display()
        ),
    }
}

/// Run the command.
pub fn run(args: Args) -> anyhow::Result<()> {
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
        "train: {} → {} ({}, {} threads)",
        data_dir.display(),
        run_dir.display(),
        cfg.model.to_burn().summary(),
        rayon::current_num_threads()
    );
    let mut data = prepare(&data_dir, &cfg)?;
    eprintln!(
        "data: {} samples ({}), train {} / val {}",
        data.samples.len(),
        data.mode,
        data.train.len(),
        data.val.len()
    );
    for w in &data.warnings {
        eprintln!("warning: {w}");
    }
    let mut obs = CliObserver::new("");
    let outcome = curb_model::train::train(&cfg, &mut data, &run_dir, args.resume, &mut obs)
        .map_err(model_err)?;
    if let Some(r) = &outcome.best_report {
        outln!(
            "best epoch {} (val loss {:.5})",
            outcome.best_epoch,
            outcome
                .rows
                .iter()
                .find(|row| row.epoch == outcome.best_epoch)
                .map_or(f64::NAN, |row| row.val_loss)
        )?;
        out!("{}", r.to_text())?;
    }
    if !args.no_export {
        export_best(&run_dir);
    }
    outln!("results in {}", run_dir.display())?;
    Ok(())
}
