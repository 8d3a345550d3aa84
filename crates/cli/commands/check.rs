//! `curbfuse check --data DIR`: validate a walker-dataset v1 directory and print its counts per
//! label / session / tag, the pairing that training would use and the split balance.
use std::path::PathBuf;

use curb_data::split::{DEFAULT_VAL_FRACTION, split_report};
use curb_data::{Dataset, PairOptions, default_mode, pair_with};

/// Arguments of `curbfuse check`.
#[derive(Debug, clap::Args)]
pub(crate) struct Args {
    /// Dataset root (the directory holding dataset.toml).
    #[arg(long)]
    pub(crate) data: PathBuf,
    /// Decode every image to catch corrupt, truncated or 0×0 files (`--verify-images false`
    /// skips it).
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
    pub(crate) verify_images: bool,
    /// Seed of the split (and of a by-label pairing draw).
    #[arg(long, default_value_t = 0)]
    pub(crate) seed: u64,
    /// Share of frames (sessions) in the validation split when there is no split column.
    #[arg(long, default_value_t = DEFAULT_VAL_FRACTION)]
    pub(crate) val_fraction: f64,
}

/// Run the command. Bad input (curb_data::Error) exits 2 with a message naming file, line and
/// field.
pub(crate) fn run(args: Args) -> anyhow::Result<()> {
    if !(0.0..=1.0).contains(&args.val_fraction) {
        return Err(crate::bad_input(anyhow::anyhow!(
            "--val-fraction must be in [0, 1], got {}",
            args.val_fraction
        )));
    }
    let ds = Dataset::open(&args.data)?;
    if args.verify_images {
        ds.verify_images()?;
    }
    out!("{}", ds.summary())?;
    let mode = default_mode(&ds);
    let pairing = pair_with(
        &ds,
        mode,
        PairOptions {
            seed: args.seed,
            val_fraction: args.val_fraction,
        },
    )?;
    outln!("pairing: {mode}")?;
    outln!("  {}", pairing.stats)?;
    let split = split_report(&pairing.samples, args.val_fraction, args.seed);
    outln!(
        "split: {} (val fraction {})",
        split.method,
        args.val_fraction
    )?;
    out!("{}", split.balance)?;
    let warnings: Vec<&String> = ds
        .warnings
        .iter()
        .chain(&pairing.warnings)
        .chain(&split.warnings)
        .collect();
    for w in &warnings {
        eprintln!("warning: {w}");
    }
    outln!(
        "ok: {} is a valid walker-dataset v{} ({} warning{})",
        args.data.display(),
        ds.meta.spec_version,
        warnings.len(),
        if warnings.len() == 1 { "" } else { "s" }
    )?;
    Ok(())
}
