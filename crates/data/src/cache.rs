//! Decoded-frame cache: every camera image of a dataset, preprocessed once to its 225×225 gray
//! `u8` frame, in one file read back with positioned reads (`pread`), so an epoch re-decodes
//! nothing and holds no f32 copies (40 000 frames = 2.0 GB on disk, a few MB resident).
//!
//! File layout (little-endian): magic `CURBFC01` (8 bytes), `PREPROCESS_VERSION` u32, side u32
//! (225), frame count u64, key u64, then `count` frames of 225·225 bytes in camera.csv order.
//! The key (FNV-1a 64) covers the dataset root, the camera.csv bytes, the preprocessing version
//! and each image's size and modification time; any change builds a new file. The file is
//! written to a temp name, fsynced and renamed, so a crash never leaves a bad cache.
use std::fs::File;
use std::io::{BufWriter, Write};
use std::os::unix::fs::FileExt;
use std::path::{Path, PathBuf};

use curb_fs::AtPath;
use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::preprocess::{IMAGE_PIXELS, IMAGE_SIZE, PREPROCESS_VERSION, load_gray_frame};
use crate::read::{CAMERA_CSV, Dataset};

const MAGIC: &[u8; 8] = b"CURBFC01";
/// Bytes before the first frame.
pub const HEADER_LEN: u64 = 32;
/// Frames decoded per parallel chunk while building (bounds memory to ~13 MB).
const CHUNK: usize = 256;

/// An open frame cache (see the module doc).
#[derive(Debug)]
pub struct FrameCache {
    file: File,
    path: PathBuf,
    len: usize,
}

/// FNV-1a 64-bit, stable across Rust versions (unlike `DefaultHasher`).
#[derive(Debug, Clone, Copy)]
pub struct Fnv64(u64);

impl Default for Fnv64 {
    fn default() -> Self {
        Fnv64(0xcbf2_9ce4_8422_2325)
    }
}

impl Fnv64 {
    /// Mix bytes in.
    pub fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 ^= b as u64;
            self.0 = self.0.wrapping_mul(0x0000_0100_0000_01b3);
        }
    }

    /// The hash so far.
    pub fn finish(&self) -> u64 {
        self.0
    }
}

/// The cache key of a dataset's camera stream (see the module doc).
pub fn cache_key(ds: &Dataset) -> Result<u64> {
    let mut h = Fnv64::default();
    let root = ds.root.canonicalize().unwrap_or_else(|_| ds.root.clone());
    h.write(root.to_string_lossy().as_bytes());
    h.write(&[0]);
    let csv_path = ds.root.join(CAMERA_CSV);
    let csv = std::fs::read(&csv_path).at(&csv_path)?;
    h.write(&csv);
    h.write(&PREPROCESS_VERSION.to_le_bytes());
    for r in ds.camera.as_deref().unwrap_or(&[]) {
        let p = ds.image_path(r);
        let m = std::fs::metadata(&p).at(&p)?;
        h.write(&m.len().to_le_bytes());
        let t = m
            .modified()
            .ok()
            .and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok())
            .map(|d| d.as_nanos() as u64)
            .unwrap_or(0);
        h.write(&t.to_le_bytes());
    }
    Ok(h.finish())
}

fn header(count: u64, key: u64) -> [u8; HEADER_LEN as usize] {
    let mut b = [0u8; HEADER_LEN as usize];
    b[..8].copy_from_slice(MAGIC);
    b[8..12].copy_from_slice(&PREPROCESS_VERSION.to_le_bytes());
    b[12..16].copy_from_slice(&(IMAGE_SIZE as u32).to_le_bytes());
    b[16..24].copy_from_slice(&count.to_le_bytes());
    b[24..32].copy_from_slice(&key.to_le_bytes());
    b
}

impl FrameCache {
    /// Open the cache of `ds` in `cache_dir`, building it first (decoding every image in
    /// parallel) when it is missing or stale. `progress(done, total)` is called from this thread
    /// after each chunk. A bad image fails the build with its path.
    pub fn open_or_build(
        ds: &Dataset,
        cache_dir: &Path,
        progress: &dyn Fn(usize, usize),
    ) -> Result<FrameCache> {
        let cam = ds.camera.as_deref().ok_or_else(|| Error::Dataset {
            path: ds.root.clone(),
            message: "no camera.csv: nothing to cache".into(),
        })?;
        let key = cache_key(ds)?;
        let path = cache_dir.join(format!("frames-{key:016x}.u8"));
        let want = header(cam.len() as u64, key);
        if let Some(c) = Self::try_open(&path, &want, cam.len()) {
            progress(cam.len(), cam.len());
            return Ok(c);
        }
        std::fs::create_dir_all(cache_dir).at(cache_dir)?;
        let tmp = cache_dir.join(format!(".frames-{key:016x}.tmp-{}", std::process::id()));
        let built = Self::build(ds, &tmp, &want, progress);
        if let Err(e) = built {
            let _ = std::fs::remove_file(&tmp);
            return Err(e);
        }
        std::fs::rename(&tmp, &path).at(&path)?;
        if let Ok(d) = File::open(cache_dir) {
            let _ = d.sync_all();
        }
        Self::try_open(&path, &want, cam.len()).ok_or_else(|| Error::Dataset {
            path: path.clone(),
            message: "frame cache unreadable right after it was built".into(),
        })
    }

    fn try_open(path: &Path, want: &[u8; HEADER_LEN as usize], n: usize) -> Option<FrameCache> {
        let file = File::open(path).ok()?;
        let mut got = [0u8; HEADER_LEN as usize];
        file.read_exact_at(&mut got, 0).ok()?;
        let len = file.metadata().ok()?.len();
        if &got != want || len != HEADER_LEN + (n * IMAGE_PIXELS) as u64 {
            return None;
        }
        Some(FrameCache {
            file,
            path: path.to_path_buf(),
            len: n,
        })
    }

    fn build(
        ds: &Dataset,
        tmp: &Path,
        head: &[u8; HEADER_LEN as usize],
        progress: &dyn Fn(usize, usize),
    ) -> Result<()> {
        let cam = ds.camera.as_deref().unwrap_or(&[]);
        let f = File::create(tmp).at(tmp)?;
        let mut w = BufWriter::with_capacity(1 << 20, f);
        w.write_all(head).at(tmp)?;
        progress(0, cam.len());
        for (k, chunk) in cam.chunks(CHUNK).enumerate() {
            let frames: Vec<Result<crate::GrayFrame>> = chunk
                .par_iter()
                .map(|r| load_gray_frame(&ds.image_path(r)))
                .collect();
            for fr in frames {
                w.write_all(&fr?.0).at(tmp)?;
            }
            progress((k * CHUNK + chunk.len()).min(cam.len()), cam.len());
        }
        let f = w
            .into_inner()
            .map_err(|e| curb_fs::IoError::new(tmp, std::io::Error::other(e.to_string())))?;
        Ok(f.sync_all().at(tmp)?)
    }

    /// Number of frames (= camera.csv rows).
    pub fn len(&self) -> usize {
        self.len
    }

    /// True when the dataset has no camera frames.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The cache file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Read frame `camera_index` (225·225 bytes) into `out`. Safe to call from many threads.
    pub fn read_into(&self, camera_index: usize, out: &mut [u8]) -> Result<()> {
        if camera_index >= self.len || out.len() != IMAGE_PIXELS {
            return Err(Error::Dataset {
                path: self.path.clone(),
                message: format!(
                    "frame {camera_index} of {} requested into a buffer of {} bytes (needs {})",
                    self.len,
                    out.len(),
                    IMAGE_PIXELS
                ),
            });
        }
        let off = HEADER_LEN + (camera_index * IMAGE_PIXELS) as u64;
        Ok(self.file.read_exact_at(out, off).at(&self.path)?)
    }
}
