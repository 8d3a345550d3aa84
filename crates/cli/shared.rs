//! Helpers that several commands share (one place instead of commands importing each other):
//! simulator configuration and thread pools, iGPR feature extraction over a dataset, and the
//! training glue of `train` and `compare` (config errors, the default dataset, progress, frame
//! cache, export).
use std::path::Path;

use anyhow::Context;
use curb_data::{Dataset, LeddarRecord};
use curb_igpr::{FeatureExtractor, LeddarFeatures, LeddarParams};
use curb_sim::SimConfig;

use crate::bad_input;

/// Load the configuration of `--config`, or the default; errors are bad input (exit 2).
pub(crate) fn load_config(path: Option<&std::path::Path>) -> anyhow::Result<SimConfig> {
    match path {
        Some(p) => SimConfig::load(p).map_err(sim_error),
        None => Ok(SimConfig::default()),
    }
}

/// Map a curb-sim error to the CLI's exit codes: configuration and output-directory problems
/// are bad input (2); I/O and encoding failures are internal (1).
pub(crate) fn sim_error(e: curb_sim::Error) -> anyhow::Error {
    match e {
        curb_sim::Error::Config(_)
        | curb_sim::Error::OutDirNotEmpty { .. }
        | curb_sim::Error::OutNotDir { .. } => bad_input(e),
        other => anyhow::Error::new(other),
    }
}

/// Run `f` on a rayon pool of `threads` workers (or the global pool).
pub(crate) fn with_threads<T: Send>(
    threads: Option<usize>,
    f: impl FnOnce() -> T + Send,
) -> anyhow::Result<T> {
    match threads {
        Some(0) => Err(bad_input(anyhow::anyhow!("--threads must be at least 1"))),
        Some(n) => {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(n)
                .build()
                .context("cannot start the worker threads")?;
            Ok(pool.install(f))
        }
        None => Ok(f()),
    }
}

/// Read `LeddarParams` from a TOML file (missing keys take their defaults).
pub(crate) fn read_params(path: &Path) -> anyhow::Result<LeddarParams> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("{}: cannot read", path.display()))
        .map_err(bad_input)?;
    LeddarParams::from_toml_str(&text, &path.display().to_string()).map_err(bad_input)
}

/// The feature extractor for frames of `session`: its `[[leddar_sessions]]` mounting, else the
/// dataset's `[leddar]`. Fails (bad input) on an invalid geometry, naming the table.
pub(crate) fn session_extractor(
    ds: &Dataset,
    session: Option<&str>,
    params: &LeddarParams,
) -> anyhow::Result<FeatureExtractor> {
    let own = session.filter(|s| ds.meta.leddar_sessions.iter().any(|e| e.session == *s));
    FeatureExtractor::new(&ds.geometry_for_session(session), params.clone())
        .with_context(|| match own {
            Some(s) => format!("dataset.toml [[leddar_sessions]] session `{s}`"),
            None => "dataset.toml [leddar]".to_string(),
        })
        .map_err(bad_input)
}

/// Features of every Leddar frame of `ds`, in record order, each with its session's mounting.
/// Fails (bad input) on an invalid distance or geometry, naming the frame's line.
pub(crate) fn dataset_features(
    ds: &Dataset,
    params: &LeddarParams,
) -> anyhow::Result<Vec<LeddarFeatures>> {
    let recs = leddar_records(ds)?;
    let mut extractors: std::collections::HashMap<Option<&str>, FeatureExtractor> =
        std::collections::HashMap::new();
    recs.iter()
        .map(|r| {
            let session = r.session.as_deref();
            let ex = match extractors.entry(session) {
                std::collections::hash_map::Entry::Occupied(e) => e.into_mut(),
                std::collections::hash_map::Entry::Vacant(e) => {
                    e.insert(session_extractor(ds, session, params)?)
                }
            };
            ex.features(&r.distances)
                .with_context(|| format!("Leddar frame at line {}", r.line))
                .map_err(bad_input)
        })
        .collect()
}

pub(crate) fn leddar_records(ds: &Dataset) -> anyhow::Result<&[LeddarRecord]> {
    match &ds.leddar {
        Some(r) => Ok(r),
        None => Err(bad_input(anyhow::anyhow!(
            "{}: the dataset has no Leddar stream (leddar.csv or LJR)",
            ds.root.display()
        ))),
    }
}

/// Baseline predictions for `curbfuse compare`: fit the iGPR logistic baseline on the
/// features of `train` (features + labels) and predict `val`.
#[cfg(feature = "train")]
pub(crate) fn baseline(
    train: &[(LeddarFeatures, curb_data::Label)],
    val: &[LeddarFeatures],
) -> anyhow::Result<Vec<(curb_data::Label, f64)>> {
    Ok(curb_igpr::baseline_predict(train, val)?)
}

/// Training glue shared by `train` and `compare`.
#[cfg(feature = "train")]
pub(crate) mod training {
    use std::io::IsTerminal;
    use std::path::{Path, PathBuf};

    use anyhow::Context;
    use curb_model::Error as ModelError;
    use curb_model::config::{SimData, TrainConfig};
    use curb_model::train::{EpochRow, Observer};

    use crate::bad_input;
    use crate::progress::Progress;

    /// Where training runs, for the start line: `2 threads` on the CPU, else the device.
    pub(crate) fn where_it_runs(device: curb_model::DeviceChoice) -> String {
        match device {
            curb_model::DeviceChoice::Cpu => format!("{} threads", rayon::current_num_threads()),
            d => format!("on {d}"),
        }
    }

    /// Map a curb-model error to the CLI's exit codes (2 for bad input).
    pub(crate) fn model_err(e: ModelError) -> anyhow::Error {
        if e.is_bad_input() {
            bad_input(e)
        } else {
            anyhow::Error::new(e)
        }
    }

    /// The dataset directory of a config: `data.dir`, or the cached simulated default (made now when
    /// missing).
    pub(crate) fn dataset_dir(cfg: &TrainConfig) -> anyhow::Result<PathBuf> {
        match cfg.data_dir() {
            Some(d) => Ok(d),
            None => sim_dataset_dir(&cfg.builtin_data(), "the built-in default dataset"),
        }
    }

    /// The cached directory of a simulated dataset under `runs/datasets/`, simulated now when
    /// missing (`what` names it in the message).
    pub(crate) fn sim_dataset_dir(sim: &SimData, what: &str) -> anyhow::Result<PathBuf> {
        let SimData {
            frames,
            seed,
            interval_ms: interval,
            variety,
        } = *sim;
        // Keyed by the scene model's version too: a simulator that changed never reuses old frames.
        let version = curb_sim::SIM_VERSION;
        let tag = if variety { "-variety" } else { "" };
        let name = format!("default-{frames}-{seed}-{interval}ms{tag}-sim{version}");
        let dir = PathBuf::from("runs").join("datasets").join(&name);
        if dir.join("dataset.toml").is_file() {
            return Ok(dir);
        }
        let parent = dir.parent().unwrap_or(Path::new("."));
        std::fs::create_dir_all(parent)
            .with_context(|| format!("creating {}", parent.display()))?;
        // Simulate into a temp dir and rename: an interrupted simulation never looks complete.
        let tmp = parent.join(format!(".{name}.tmp-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&tmp);
        eprintln!(
            "simulating {what} ({frames} frames, seed {seed}, one frame every {interval} ms{}) \
             into {}",
            if variety {
                ", each walk with its own camera and Leddar unit"
            } else {
                ""
            },
            dir.display()
        );
        let mut bar = Progress::new("simulate", frames as u64);
        let mut sim_cfg = curb_sim::SimConfig {
            frame_interval_ms: interval,
            ..curb_sim::SimConfig::default()
        };
        sim_cfg.variety.enabled = variety;
        let res = curb_sim::simulate(&sim_cfg, &tmp, frames as u64, seed, &mut |done| {
            bar.set(done, "")
        });
        bar.finish();
        if let Err(e) = res {
            let _ = std::fs::remove_dir_all(&tmp);
            return Err(anyhow::Error::new(e).context(format!("simulating {what}")));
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
    pub(crate) struct CliObserver {
        bar: Option<Progress>,
        tty: bool,
        /// Prefix of every line (e.g. the branch name in `compare`).
        pub(crate) prefix: String,
    }

    impl CliObserver {
        /// A new observer.
        pub(crate) fn new(prefix: &str) -> Self {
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
    pub(crate) fn cache_dir() -> PathBuf {
        PathBuf::from("runs").join("cache")
    }

    /// Open, pair and split `data_dir` for `cfg`, building the frame cache with a progress bar;
    /// then add the config's simulated frames to the train split (`data.sim_mix`), simulating
    /// and caching them once.
    pub(crate) fn prepare(
        data_dir: &Path,
        cfg: &TrainConfig,
    ) -> anyhow::Result<curb_model::data::Prepared> {
        let mut data = with_cache_bar(|progress| {
            curb_model::data::Prepared::open(data_dir, cfg, &cache_dir(), progress)
        })?;
        if let Some(sim) = cfg.mixed_data() {
            let dir =
                sim_dataset_dir(&sim, "the frames mixed into the train split (data.sim_mix)")?;
            with_cache_bar(|progress| data.mix_in(&dir, cfg, &cache_dir(), progress))?;
        }
        Ok(data)
    }

    /// What a run trains and validates on: `N samples (pairing), train A / val B`, and the
    /// simulated frames mixed into train.
    pub(crate) fn describe(data: &curb_model::data::Prepared) -> String {
        let own = data.own_samples();
        let mixed = data.samples.len() - own;
        let mut s = format!(
            "{own} samples ({}), train {} / val {}",
            data.mode,
            data.train.len() - mixed,
            data.val.len()
        );
        if let Some(root) = data.mixed_root() {
            s.push_str(&format!(
                "; train also has {mixed} simulated frames ({})",
                root.display()
            ));
            if let Some(n) = data.mixed_per_epoch().filter(|&n| n < mixed) {
                s.push_str(&format!(", {n} of them drawn each epoch"));
            }
        }
        s
    }

    /// Run `f` with a progress callback that shows a frame-cache bar once the build starts.
    fn with_cache_bar<T>(
        f: impl FnOnce(&dyn Fn(usize, usize)) -> curb_model::Result<T>,
    ) -> anyhow::Result<T> {
        let bar = std::cell::RefCell::new(None::<Progress>);
        let progress = |done: usize, total: usize| {
            let mut b = bar.borrow_mut();
            let p = b.get_or_insert_with(|| Progress::new("cache frames", total as u64));
            p.set(done as u64, "");
        };
        let out = f(&progress).map_err(model_err);
        if let Some(p) = bar.into_inner() {
            p.finish();
        }
        out
    }

    /// Export `weights/best.ckpt` of a run to `best.onnx` (+ `model.json`) beside it, when this build
    /// has the exporter; failures are reported, not fatal (the burn weights are the result).
    pub(crate) fn export_best(run_dir: &Path) {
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
}
