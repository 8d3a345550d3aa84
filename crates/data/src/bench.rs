//! Loader benchmark: frames/s of cache read + augmentation + normalization over the whole cache,
//! and the peak resident memory (VmHWM) while iterating. Used by `curbfuse bench data`.
use std::time::Instant;

use curb_fs::AtPath;

use crate::augment::AugmentConfig;
use crate::cache::FrameCache;
use crate::error::{Error, Result};
use crate::loader::{Batch, Inputs, Loader};
use crate::pairing::Sample;
use crate::preprocess::Preprocess;
use crate::read::Dataset;

/// Result of [`bench_loader`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoaderBench {
    /// Frames delivered.
    pub frames: usize,
    /// Wall time, seconds.
    pub seconds: f64,
    /// Frames per second.
    pub frames_per_s: f64,
    /// Peak resident set size of the process after the run, KiB (`VmHWM`; 0 if unknown).
    pub vm_hwm_kib: u64,
    /// Rayon threads used.
    pub threads: usize,
}

impl std::fmt::Display for LoaderBench {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "loader: {} frames in {:.2} s = {:.0} frames/s on {} threads; peak RSS {:.1} MiB",
            self.frames,
            self.seconds,
            self.frames_per_s,
            self.threads,
            self.vm_hwm_kib as f64 / 1024.0
        )
    }
}

/// A `/proc/self/status` field in KiB (`VmHWM`, `VmRSS`), 0 when unavailable.
pub fn proc_status_kib(key: &str) -> u64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines().find_map(|l| {
                l.strip_prefix(key)
                    .and_then(|r| r.strip_prefix(':'))
                    .and_then(|r| r.trim().trim_end_matches("kB").trim().parse().ok())
            })
        })
        .unwrap_or(0)
}

/// Iterate every sample once in batches of `batch` on a pool of `threads` rayon threads,
/// camera input only, with `augment` (None = plain).
pub fn bench_loader(
    ds: &Dataset,
    samples: &[Sample],
    cache: &FrameCache,
    augment: Option<AugmentConfig>,
    batch: usize,
    threads: usize,
) -> Result<LoaderBench> {
    let inputs = Inputs {
        camera: true,
        leddar: false,
    };
    let loader = Loader::new(
        ds,
        samples,
        Some(cache),
        Preprocess::default(),
        augment,
        inputs,
        0,
    )?;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads.max(1))
        .build()
        .map_err(|e| Error::Dataset {
            path: ds.root.clone(),
            message: format!("cannot start {threads} threads: {e}"),
        })?;
    let idx: Vec<usize> = (0..samples.len()).collect();
    let t = Instant::now();
    let mut b = Batch::default();
    let mut checksum = 0f64;
    pool.install(|| -> Result<()> {
        for chunk in idx.chunks(batch.max(1)) {
            loader.batch_into(chunk, 0, &mut b)?;
            checksum += b.images.first().copied().unwrap_or(0.0) as f64;
        }
        Ok(())
    })?;
    let seconds = t.elapsed().as_secs_f64();
    std::hint::black_box(checksum);
    Ok(LoaderBench {
        frames: idx.len(),
        seconds,
        frames_per_s: idx.len() as f64 / seconds.max(1e-9),
        vm_hwm_kib: proc_status_kib("VmHWM"),
        threads: threads.max(1),
    })
}

/// Distinct images the synthetic benchmark dataset cycles over.
const DISTINCT: usize = 64;

/// Build (or reuse) a synthetic camera dataset of `frames` rows in `work` (cycling over 64
/// distinct 640×480 RGB PNGs), its frame cache, then time the loader plain and augmented on
/// `threads` threads. Returns the report lines.
pub fn synthetic_loader_bench(
    work: &std::path::Path,
    frames: usize,
    threads: usize,
) -> Result<Vec<String>> {
    use crate::pairing::{PairingMode, pair};
    use crate::spec::{CameraRecord, DatasetToml, Label, Tags};
    use crate::write::{CameraCsvWriter, write_dataset_toml};
    let root = work.join("bench-data");
    std::fs::create_dir_all(root.join("img")).at(&root)?;
    write_dataset_toml(
        &root,
        &DatasetToml {
            spec_version: 1,
            name: "bench".into(),
            description: None,
            leddar: None,
            ljr: vec![],
            leddar_sessions: vec![],
        },
    )?;
    for i in 0..DISTINCT {
        let p = root.join(format!("img/{i}.png"));
        if !p.exists() {
            let img = image::RgbImage::from_fn(640, 480, |x, y| {
                image::Rgb([
                    (x + i as u32) as u8,
                    (y * 2) as u8,
                    ((x ^ y) + 7 * i as u32) as u8,
                ])
            });
            img.save(&p).map_err(|e| Error::Image {
                path: p.clone(),
                message: e.to_string(),
            })?;
        }
    }
    let mut w = CameraCsvWriter::create(&root, &[])?;
    for i in 0..frames {
        w.write(&CameraRecord {
            line: 0,
            path: format!("img/{}.png", i % DISTINCT).into(),
            label: Label::from_index(i % 2),
            session: Some(format!("s{}", i / 100)),
            timestamp_ms: None,
            split: None,
            tags: Tags::new(),
        })?;
    }
    w.finish()?;
    let ds = Dataset::open(&root)?;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads.max(1))
        .build()
        .map_err(|e| Error::Dataset {
            path: root.clone(),
            message: e.to_string(),
        })?;
    let t = Instant::now();
    let cache = pool.install(|| FrameCache::open_or_build(&ds, &work.join("cache"), &|_, _| {}))?;
    let build_s = t.elapsed().as_secs_f64();
    let mut out = vec![format!(
        "cache: {} frames (640x480 PNG decode + gray + resize, or reuse) in {build_s:.1} s = {:.0} frames/s on {threads} threads",
        cache.len(),
        cache.len() as f64 / build_s.max(1e-9)
    )];
    let samples = pair(&ds, PairingMode::CameraOnly, 0)?;
    let rss_before = proc_status_kib("VmRSS");
    let plain = bench_loader(&ds, &samples, &cache, None, 32, threads)?;
    out.push(format!("plain   {plain}"));
    let aug = bench_loader(
        &ds,
        &samples,
        &cache,
        Some(AugmentConfig::default()),
        32,
        threads,
    )?;
    out.push(format!("augment {aug}"));
    out.push(format!(
        "RSS before iterating {:.1} MiB, after {:.1} MiB",
        rss_before as f64 / 1024.0,
        proc_status_kib("VmRSS") as f64 / 1024.0
    ));
    Ok(out)
}
