//! `curbfuse bench train`: images per second of FusionNet's training step (forward, loss,
//! backward, AdamW) on synthetic batches, with the time split into its parts. Compare with
//! `bench/pytorch_train.py` (the same network in PyTorch) on the same machine.
use std::path::PathBuf;

use curb_model::{Branches, FusionNetConfig};

/// Arguments of `curbfuse bench train`.
#[derive(Debug, Clone, clap::Args)]
pub(crate) struct Args {
    /// Frames per step.
    #[arg(long, default_value_t = 32)]
    pub(crate) batch_size: usize,
    /// CPU threads (rayon's pool; 0 = all cores).
    #[arg(long, default_value_t = 2)]
    pub(crate) threads: usize,
    /// Measured steps.
    #[arg(long, default_value_t = 10)]
    pub(crate) steps: usize,
    /// Unmeasured warm-up steps.
    #[arg(long, default_value_t = 2)]
    pub(crate) warmup: usize,
    /// `fusion`, `camera` or `leddar`.
    #[arg(long, default_value = "fusion")]
    pub(crate) branches: Branches,
    /// BatchNorm after each conv.
    #[arg(long)]
    pub(crate) batchnorm: bool,
    /// Where burn runs: `cpu`, `wgpu`, `cuda`, `cuda:N` (GPU backends need the build's
    /// `wgpu` or `cuda` feature).
    #[arg(long, default_value = "cpu")]
    pub(crate) device: curb_model::DeviceChoice,
    /// Also write the numbers as JSON.
    #[arg(long)]
    pub(crate) json: Option<PathBuf>,
}

/// Run the benchmark.
pub(crate) fn run(args: Args) -> anyhow::Result<()> {
    curb_model::train::set_threads(args.threads);
    let net = FusionNetConfig::new()
        .with_branches(args.branches)
        .with_batchnorm(args.batchnorm);
    let t = curb_model::bench::bench_train_step(
        &net,
        args.batch_size,
        args.warmup,
        args.steps,
        args.device,
    )
    .map_err(crate::shared::training::model_err)?;
    let backend = match args.device {
        curb_model::DeviceChoice::Cpu => format!("burn-flex, {} threads", t.threads),
        d => format!("burn on {d}"),
    };
    outln!(
        "train step, {} (batch {}, {backend}): {:.1} images/s ({:.1} ms/step: \
         forward+loss {:.1}, backward {:.1}, optimizer {:.1}); inference {:.1} images/s",
        net.summary(),
        t.batch,
        t.images_per_s,
        t.step_ms,
        t.forward_ms,
        t.backward_ms,
        t.optim_ms,
        t.infer_images_per_s
    )?;
    if let Some(p) = &args.json {
        std::fs::write(p, serde_json::to_string_pretty(&t)?)?;
    }
    Ok(())
}
