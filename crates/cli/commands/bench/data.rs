//! `curbfuse bench data` (dispatched from bench.rs): the curb-data loader benchmark — cache
//! build (decode + gray + resize), then cache read + augmentation + normalization frames/s and
//! peak RSS (VmHWM) while iterating every cached frame.
use std::path::Path;

/// Run the loader benchmark in the scratch directory `work` with `frames` camera rows on
/// `threads` rayon threads (`curbfuse bench data` defaults: 40 000 frames, 2 threads); prints
/// the report.
pub(crate) fn run_loader_bench(work: &Path, frames: usize, threads: usize) -> anyhow::Result<()> {
    for line in curb_data::bench::synthetic_loader_bench(work, frames, threads)? {
        outln!("{line}")?;
    }
    Ok(())
}
