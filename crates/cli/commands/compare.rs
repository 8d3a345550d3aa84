//! `curbfuse compare`: train camera-only, Leddar-only and fusion on the same samples, split and
//! seed, and write one table of their val metrics (`compare.md`, `compare.csv`) into
//! `runs/compare/<name>/` (each model's run directory beside it).
use std::path::PathBuf;

/// Arguments of `curbfuse compare`.
#[derive(Debug, Clone, clap::Args)]
pub(crate) struct Args {
    /// Walker-dataset v1 directory (default: the config's `data.dir`, else the simulated default).
    #[arg(long)]
    pub(crate) data: Option<PathBuf>,
    /// Training config (TOML) shared by the three models (`model.branches` is ignored).
    #[arg(long)]
    pub(crate) config: Option<PathBuf>,
    /// Epochs (overrides `train.epochs`).
    #[arg(long)]
    pub(crate) epochs: Option<usize>,
    /// Seed (overrides `train.seed`).
    #[arg(long)]
    pub(crate) seed: Option<u64>,
    /// Where burn runs: `cpu`, `wgpu`, `cuda`, `cuda:N` (overrides `train.device`).
    #[arg(long)]
    pub(crate) device: Option<curb_model::DeviceChoice>,
    /// Parent directory of comparisons.
    #[arg(long, default_value = "runs/compare")]
    pub(crate) project: PathBuf,
    /// Comparison name (default `exp`, then `exp2`, …).
    #[arg(long)]
    pub(crate) name: Option<String>,
    /// Reuse an existing directory of that name.
    #[arg(long)]
    pub(crate) exist_ok: bool,
}

/// Rows added to the table after the three trained models: the iGPR feature baseline
/// (logistic regression on the Leddar curb features, fitted on the train samples' Leddar frames
/// and evaluated on the same val samples as the networks). No row when the data has no Leddar.
pub(crate) fn extra_rows(
    data: &curb_model::data::Prepared,
    _cfg: &curb_model::TrainConfig,
) -> anyhow::Result<Vec<(String, curb_report::Report)>> {
    if data.ds.leddar.is_none() {
        eprintln!("compare: no Leddar stream, so no iGPR baseline row");
        return Ok(Vec::new());
    }
    let feats = crate::shared::dataset_features(&data.ds, &curb_igpr::LeddarParams::default())?;
    let with_leddar = |idx: &[usize]| -> Vec<usize> {
        idx.iter()
            .copied()
            .filter(|&i| data.samples[i].leddar.is_some_and(|l| l < feats.len()))
            .collect()
    };
    // The baseline is fitted on the dataset's own train frames: mixed-in simulated samples
    // index another dataset's Leddar frames.
    let own: Vec<usize> = data
        .train
        .iter()
        .copied()
        .filter(|&i| i < data.own_samples())
        .collect();
    let (train, val) = (with_leddar(&own), with_leddar(&data.val));
    let leddar_of = |i: usize| data.samples[i].leddar.unwrap_or(0);
    let fit: Vec<_> = train
        .iter()
        .map(|&i| (feats[leddar_of(i)].clone(), data.samples[i].label))
        .collect();
    let query: Vec<_> = val.iter().map(|&i| feats[leddar_of(i)].clone()).collect();
    let decided = crate::shared::baseline(&fit, &query)?;
    let preds: Vec<curb_report::Prediction> = val
        .iter()
        .zip(decided)
        .map(|(&i, (predicted, p))| {
            let s = &data.samples[i];
            curb_report::Prediction {
                truth: s.label,
                predicted,
                p_positive: p as f32,
                logits: None,
                session: s.session.clone(),
                timestamp_ms: s.timestamp_ms,
                tags: s.tags.clone(),
                id: format!("leddar#{}", leddar_of(i)),
            }
        })
        .collect();
    Ok(vec![(
        "igpr-baseline".to_string(),
        curb_report::evaluate(&preds),
    )])
}

/// Run the command.
pub(crate) fn run(args: Args) -> anyhow::Result<()> {
    use crate::shared::training::{CliObserver, dataset_dir, describe, model_err, prepare};
    use curb_model::Branches;

    let mut cfg = match &args.config {
        Some(p) => curb_model::TrainConfig::load(p).map_err(model_err)?,
        None => curb_model::TrainConfig::default(),
    };
    if let Some(d) = &args.data {
        cfg.data.dir = d.display().to_string();
    }
    if let Some(e) = args.epochs {
        cfg.train.epochs = e;
        cfg.train.min_steps = 0;
        cfg.curriculum.clear();
    }
    if let Some(s) = args.seed {
        cfg.train.seed = s;
    }
    if let Some(d) = args.device {
        cfg.train.device = d;
    }
    // One pairing and split for all three: made with the fusion config, so every model sees the
    // same val frames (single-branch models use their half of each sample).
    cfg.model.branches = Branches::Fusion;
    cfg.check().map_err(model_err)?;
    let data_dir = dataset_dir(&cfg)?;
    curb_model::train::set_threads(cfg.train.threads);
    let name = args.name.clone().unwrap_or_else(|| "exp".into());
    let out = curb_model::train::next_run_dir(&args.project, &name, args.exist_ok);
    std::fs::create_dir_all(&out)?;
    let mut data = prepare(&data_dir, &cfg)?;
    eprintln!("compare: {} → {}", describe(&data), out.display());
    for w in &data.warnings {
        eprintln!("warning: {w}");
    }
    if let Some(note) = cfg.scale_to(data.epoch_train_len()) {
        eprintln!("note: {note}");
    }
    let mut table = curb_report::ComparisonTable::default();
    for b in Branches::ALL {
        let mut c = cfg.clone();
        c.model.branches = b;
        let mut obs = CliObserver::new(&format!("[{b}] "));
        let outcome =
            curb_model::train::train(&c, &mut data, &out.join(b.as_str()), false, &mut obs)
                .map_err(model_err)?;
        match outcome.best_report {
            Some(r) => table.push(b.as_str(), r),
            None => anyhow::bail!("{b}: training produced no validation report"),
        }
    }
    for (n, r) in extra_rows(&data, &cfg)? {
        table.push(n, r);
    }
    table.write(&out, "compare")?;
    out!("{}", table.to_markdown())?;
    outln!("table in {}", out.join("compare.md").display())?;
    Ok(())
}
