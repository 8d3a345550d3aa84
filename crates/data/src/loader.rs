//! Batches for training, evaluation and benchmarks: cached gray frame → optional augmentation →
//! normalized `f32` image, Leddar distances → optional augmentation → normalized `f32` inputs.
//! Built in parallel (rayon); each sample's augmentation RNG (one stream for the camera, another
//! for the Leddar) is seeded from (seed, epoch, sample index), so a batch does not
//! depend on the thread count or on which other samples share the batch.
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use crate::augment::AugmentConfig;
use crate::cache::FrameCache;
use crate::contract::Branches;
use crate::error::{Error, Result};
use crate::pairing::Sample;
use crate::preprocess::{GrayFrame, IMAGE_PIXELS, N_CHANNELS, Preprocess, load_gray_frame};
use crate::read::Dataset;
use crate::spec::{LeddarDistances, LeddarGeometry};

/// One batch in the model I/O contract's layout, the one every runtime reads (burn in training,
/// tract on the device).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Batch {
    /// `[n, 1, 225, 225]` row-major normalized images (empty when camera inputs are off).
    pub images: Vec<f32>,
    /// `[n, 16]` normalized Leddar inputs (empty when Leddar inputs are off).
    pub leddar: Vec<f32>,
    /// Class index per sample (negative 0, positive 1); empty for frames without a truth
    /// (built with [`Batch::push`]).
    pub labels: Vec<usize>,
    /// Number of samples.
    pub n: usize,
}

impl Batch {
    /// An empty batch.
    pub fn new() -> Self {
        Batch::default()
    }

    /// `n` frames of seeded uniform values in [−1, 1] on both branches (already normalized),
    /// labels alternating negative, positive: inputs for benchmarks and tests, not images of
    /// anything.
    pub fn synthetic(n: usize, seed: u64) -> Self {
        use rand::Rng;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut draw =
            |k: usize| -> Vec<f32> { (0..k).map(|_| rng.random_range(-1.0f32..=1.0)).collect() };
        let images = draw(n * IMAGE_PIXELS);
        let leddar = draw(n * N_CHANNELS);
        Batch {
            images,
            leddar,
            labels: (0..n).map(|i| i % 2).collect(),
            n,
        }
    }

    /// Frames in the batch.
    pub fn len(&self) -> usize {
        self.n
    }

    /// True when the batch holds no frame.
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// Remove every frame (keeps the allocations).
    pub fn clear(&mut self) {
        self.n = 0;
        self.images.clear();
        self.leddar.clear();
        self.labels.clear();
    }

    /// Append one frame without a truth label, preprocessing it with `pre` (the one
    /// implementation); `geometry` is the mounting of the Leddar that measured `leddar` (a
    /// ground-profile input needs it). A branch the model does not use may be `None`; one it
    /// uses must be given.
    pub fn push(
        &mut self,
        branches: Branches,
        pre: &Preprocess,
        image: Option<&GrayFrame>,
        leddar: Option<&LeddarDistances>,
        geometry: &LeddarGeometry,
    ) -> Result<()> {
        let image = if branches.uses_camera() {
            let frame = image.ok_or_else(|| {
                Error::Frame(format!("a {branches} model needs a camera image per frame"))
            })?;
            if frame.0.len() != IMAGE_PIXELS {
                return Err(Error::Frame(format!(
                    "gray frame has {} pixels, expected 225×225 = {IMAGE_PIXELS}",
                    frame.0.len()
                )));
            }
            Some(frame)
        } else {
            None
        };
        let leddar = if branches.uses_leddar() {
            Some(leddar.ok_or_else(|| {
                Error::Frame(format!(
                    "a {branches} model needs 16 Leddar distances per frame"
                ))
            })?)
        } else {
            None
        };
        if let Some(frame) = image {
            let start = self.images.len();
            self.images.resize(start + IMAGE_PIXELS, 0.0);
            pre.image
                .normalize_into(&frame.0, &mut self.images[start..]);
        }
        if let Some(d) = leddar {
            self.leddar
                .extend_from_slice(&pre.leddar.apply(d, geometry));
        }
        self.n += 1;
        Ok(())
    }

    /// Append one frame whose inputs are already normalized (`image` 225·225 values, `leddar`
    /// 16 values); for tests and tools that feed raw tensors.
    pub fn push_normalized(
        &mut self,
        branches: Branches,
        image: Option<&[f32]>,
        leddar: Option<&[f32]>,
    ) -> Result<()> {
        let image = match (branches.uses_camera(), image) {
            (false, _) => None,
            (true, Some(v)) if v.len() == IMAGE_PIXELS => Some(v),
            (true, _) => {
                return Err(Error::Frame(format!(
                    "normalized image must have {IMAGE_PIXELS} values"
                )));
            }
        };
        let leddar = match (branches.uses_leddar(), leddar) {
            (false, _) => None,
            (true, Some(v)) if v.len() == N_CHANNELS => Some(v),
            (true, _) => {
                return Err(Error::Frame(format!(
                    "normalized leddar must have {N_CHANNELS} values"
                )));
            }
        };
        self.images.extend_from_slice(image.unwrap_or(&[]));
        self.leddar.extend_from_slice(leddar.unwrap_or(&[]));
        self.n += 1;
        Ok(())
    }

    /// The normalized image values, `[n, 1, 225, 225]` row-major (empty without a camera branch).
    pub fn image(&self) -> &[f32] {
        &self.images
    }

    /// The normalized Leddar values, `[n, 16]` (empty without a Leddar branch).
    pub fn leddar(&self) -> &[f32] {
        &self.leddar
    }
}

/// Which model inputs to fill; an input that is off is left empty (the model has no such
/// branch), one that is on must exist for every sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Inputs {
    /// Fill `images` (the model has a camera branch).
    pub camera: bool,
    /// Fill `leddar` (the model has a Leddar branch).
    pub leddar: bool,
}

impl Inputs {
    /// Both branches (FusionNet).
    pub const FUSION: Inputs = Inputs {
        camera: true,
        leddar: true,
    };
}

/// Mixed into the loader's seed for the Leddar augmentation's draws, so that they leave the
/// camera augmentation's stream as it is.
const LEDDAR_STREAM: u64 = 0x4c45_4444_4152_0001;

/// Per-(seed, epoch, sample) RNG seed (SplitMix64 finalizer over the three).
pub fn sample_seed(seed: u64, epoch: u64, sample: usize) -> u64 {
    let mut z = seed
        ^ epoch.wrapping_mul(0x9e37_79b9_7f4a_7c15)
        ^ (sample as u64).wrapping_mul(0xd1b5_4a32_d192_ed03);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// Builds batches of samples (see the module doc).
#[derive(Debug)]
pub struct Loader<'a> {
    ds: &'a Dataset,
    samples: &'a [Sample],
    cache: Option<&'a FrameCache>,
    preprocess: Preprocess,
    augment: Option<AugmentConfig>,
    inputs: Inputs,
    seed: u64,
}

impl<'a> Loader<'a> {
    /// A loader over `samples`. `cache` None decodes images from disk (slow; fine for a few
    /// frames). `augment` None or disabled = no augmentation (evaluation). Fails when an input
    /// that is on is missing from a sample, or the cache does not match the dataset.
    pub fn new(
        ds: &'a Dataset,
        samples: &'a [Sample],
        cache: Option<&'a FrameCache>,
        preprocess: Preprocess,
        augment: Option<AugmentConfig>,
        inputs: Inputs,
        seed: u64,
    ) -> Result<Self> {
        let bad = |m: String| Error::Dataset {
            path: ds.root.clone(),
            message: m,
        };
        preprocess
            .image
            .check()
            .and(preprocess.leddar.check())
            .map_err(&bad)?;
        if let Some(a) = &augment {
            a.check().map_err(&bad)?;
        }
        let n_cam = ds.camera.as_ref().map_or(0, Vec::len);
        let n_led = ds.leddar.as_ref().map_or(0, Vec::len);
        if let Some(c) = cache
            && c.len() != n_cam
        {
            return Err(bad(format!(
                "frame cache has {} frames, camera.csv {n_cam}",
                c.len()
            )));
        }
        for (i, s) in samples.iter().enumerate() {
            if inputs.camera && s.camera.is_none_or(|c| c >= n_cam) {
                return Err(bad(format!(
                    "sample {i} has no camera frame but the model has a camera branch"
                )));
            }
            if inputs.leddar && s.leddar.is_none_or(|l| l >= n_led) {
                return Err(bad(format!(
                    "sample {i} has no Leddar frame but the model has a Leddar branch"
                )));
            }
        }
        Ok(Loader {
            ds,
            samples,
            cache,
            preprocess,
            augment: augment.filter(|a| a.enabled),
            inputs,
            seed,
        })
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.samples.len()
    }

    /// True when there are no samples.
    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    /// The (augmented when configured) gray frame of sample `i` at `epoch` into `out`
    /// (225·225 bytes); `scratch` is a second buffer of the same size.
    pub fn gray_into(
        &self,
        i: usize,
        epoch: u64,
        out: &mut [u8],
        scratch: &mut [u8],
    ) -> Result<()> {
        let s = self.samples.get(i).ok_or_else(|| Error::Dataset {
            path: self.ds.root.clone(),
            message: format!("sample index {i} out of range ({})", self.samples.len()),
        })?;
        let Some(ci) = s.camera else {
            out.fill(0);
            return Ok(());
        };
        let target: &mut [u8] = if self.augment.is_some() { scratch } else { out };
        match self.cache {
            Some(c) => c.read_into(ci, target)?,
            None => {
                let cam = self.ds.camera.as_deref().unwrap_or(&[]);
                let rec = cam.get(ci).ok_or_else(|| Error::Dataset {
                    path: self.ds.root.clone(),
                    message: format!("camera index {ci} out of range"),
                })?;
                let f = load_gray_frame(&self.ds.image_path(rec))?;
                target.copy_from_slice(&f.0);
            }
        }
        if let Some(a) = &self.augment {
            let mut rng = ChaCha8Rng::seed_from_u64(sample_seed(self.seed, epoch, i));
            a.apply(scratch, out, &mut rng);
        }
        Ok(())
    }

    /// The batch of the samples at `indices`, for `epoch` (the augmentation draw).
    pub fn batch(&self, indices: &[usize], epoch: u64) -> Result<Batch> {
        let mut b = Batch::default();
        self.batch_into(indices, epoch, &mut b)?;
        Ok(b)
    }

    /// [`Loader::batch`] into an existing batch, reusing its buffers.
    pub fn batch_into(&self, indices: &[usize], epoch: u64, b: &mut Batch) -> Result<()> {
        let n = indices.len();
        b.n = n;
        b.images.clear();
        b.leddar.clear();
        b.labels.clear();
        for &i in indices {
            let s = self.samples.get(i).ok_or_else(|| Error::Dataset {
                path: self.ds.root.clone(),
                message: format!("sample index {i} out of range ({})", self.samples.len()),
            })?;
            b.labels.push(s.label.index());
        }
        if self.inputs.leddar {
            // A sample without a Leddar partner keeps zeros (pairing gives every sample one).
            b.leddar.resize(n * N_CHANNELS, 0.0);
            let led = self.ds.leddar.as_deref().unwrap_or(&[]);
            let reference = LeddarGeometry::default();
            for (out, &i) in b.leddar.chunks_mut(N_CHANNELS).zip(indices) {
                if let Some(r) = self.samples[i].leddar.and_then(|l| led.get(l)) {
                    // The frame's own mounting (its session's, else the dataset's); a range
                    // input does not use it.
                    let geometry = match self.ds.meta.leddar_for_session(r.session.as_deref()) {
                        Some(g) => g,
                        None if self.preprocess.leddar.ground.is_none() => &reference,
                        None => {
                            return Err(Error::Dataset {
                                path: self.ds.root.join("dataset.toml"),
                                message: "no [leddar] mounting geometry: the model's \
                                          ground-profile Leddar input needs the height and \
                                          channel angles"
                                    .into(),
                            });
                        }
                    };
                    let mut ranges = r.distances;
                    if let Some(a) = self.augment.as_ref().filter(|a| a.augments_leddar()) {
                        let seed = sample_seed(self.seed ^ LEDDAR_STREAM, epoch, i);
                        a.apply_leddar(&mut ranges, &mut ChaCha8Rng::seed_from_u64(seed));
                    }
                    out.copy_from_slice(&self.preprocess.leddar.apply(&ranges, geometry));
                }
            }
        }
        if self.inputs.camera {
            b.images.resize(n * IMAGE_PIXELS, 0.0);
            b.images
                .par_chunks_mut(IMAGE_PIXELS)
                .zip(indices.par_iter())
                .try_for_each_init(
                    || (vec![0u8; IMAGE_PIXELS], vec![0u8; IMAGE_PIXELS]),
                    |(g, scratch), (out, &i)| {
                        self.gray_into(i, epoch, g, scratch)?;
                        self.preprocess.image.normalize_into(g, out);
                        Ok::<(), Error>(())
                    },
                )?;
        }
        Ok(())
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use crate::pairing::{PairingMode, pair};
    use crate::write::{CameraCsvWriter, write_dataset_toml};
    use crate::{CameraRecord, DatasetToml, Label, Tags};
    use std::path::PathBuf;

    /// A camera-only dataset of `n` small PNGs of different sizes and colours.
    pub(crate) fn tiny_dataset(root: &std::path::Path, n: usize) -> Dataset {
        write_dataset_toml(
            root,
            &DatasetToml {
                spec_version: 1,
                name: "tiny".into(),
                description: None,
                leddar: None,
                ljr: vec![],
                leddar_sessions: vec![],
            },
        )
        .unwrap();
        std::fs::create_dir_all(root.join("img")).unwrap();
        let mut w = CameraCsvWriter::create(root, &[]).unwrap();
        for i in 0..n {
            let img = image::RgbImage::from_fn(20 + i as u32, 15, |x, y| {
                image::Rgb([(x * 9) as u8, (y * 13) as u8, (i * 40) as u8])
            });
            let rel = PathBuf::from(format!("img/{i}.png"));
            img.save(root.join(&rel)).unwrap();
            w.write(&CameraRecord {
                line: 0,
                path: rel,
                label: Label::from_index(i % 2),
                session: Some(format!("s{}", i / 2)),
                timestamp_ms: None,
                split: None,
                tags: Tags::new(),
            })
            .unwrap();
        }
        w.finish().unwrap();
        Dataset::open(root).unwrap()
    }

    #[test]
    fn cache_round_trips_and_is_reused() -> Result<()> {
        let dir = tempfile::tempdir().unwrap();
        let ds = tiny_dataset(dir.path(), 5);
        let calls = std::cell::Cell::new(0);
        let cache = FrameCache::open_or_build(&ds, &dir.path().join("cache"), &|_, _| {
            calls.set(calls.get() + 1)
        })?;
        assert_eq!(cache.len(), 5);
        let mut buf = vec![0u8; IMAGE_PIXELS];
        for (i, r) in ds.camera.as_ref().unwrap().iter().enumerate() {
            cache.read_into(i, &mut buf)?;
            assert_eq!(buf, load_gray_frame(&ds.image_path(r))?.0);
        }
        assert!(cache.read_into(5, &mut buf).is_err());
        let mtime = std::fs::metadata(cache.path()).unwrap().modified().unwrap();
        let again = FrameCache::open_or_build(&ds, &dir.path().join("cache"), &|_, _| {})?;
        assert_eq!(again.path(), cache.path());
        assert_eq!(
            std::fs::metadata(again.path()).unwrap().modified().unwrap(),
            mtime
        );
        Ok(())
    }

    #[test]
    fn batches_are_seeded_and_thread_count_independent() -> Result<()> {
        let dir = tempfile::tempdir().unwrap();
        let ds = tiny_dataset(dir.path(), 6);
        let cache = FrameCache::open_or_build(&ds, &dir.path().join("c"), &|_, _| {})?;
        let samples = pair(&ds, PairingMode::CameraOnly, 0)?;
        let inputs = Inputs {
            camera: true,
            leddar: false,
        };
        let aug = Some(AugmentConfig {
            blur_prob: 0.5,
            ..Default::default()
        });
        let l = Loader::new(
            &ds,
            &samples,
            Some(&cache),
            Preprocess::default(),
            aug,
            inputs,
            3,
        )?;
        let run = |threads: usize, idx: &[usize], epoch: u64| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| l.batch(idx, epoch))
        };
        let a = run(1, &[0, 1, 2, 3, 4, 5], 0)?;
        let b = run(2, &[0, 1, 2, 3, 4, 5], 0)?;
        assert_eq!(a, b);
        assert_eq!(a.n, 6);
        assert_eq!(a.images.len(), 6 * IMAGE_PIXELS);
        assert_eq!(a.labels, vec![0, 1, 0, 1, 0, 1]);
        assert!(a.leddar.is_empty(), "Leddar input off → empty");
        let c = run(2, &[3], 0)?;
        assert_eq!(c.images[..], a.images[3 * IMAGE_PIXELS..4 * IMAGE_PIXELS]);
        let d = run(2, &[3], 1)?;
        assert_ne!(d.images, c.images, "another epoch, another draw");
        // Without augmentation the loader gives the normalized cached frame.
        let plain = Loader::new(&ds, &samples, None, Preprocess::default(), None, inputs, 3)?;
        let e = plain.batch(&[2], 0)?;
        let f = load_gray_frame(&ds.image_path(&ds.camera.as_ref().unwrap()[2]))?;
        assert_eq!(e.images, Preprocess::default().image.normalize(&f));
        // A Leddar branch without Leddar frames is refused.
        assert!(
            Loader::new(
                &ds,
                &samples,
                None,
                Preprocess::default(),
                None,
                Inputs::FUSION,
                0
            )
            .is_err()
        );
        Ok(())
    }

    #[test]
    fn training_batches_perturb_the_leddar_ranges_and_evaluation_batches_do_not() -> Result<()> {
        use crate::{LeddarGeometry, LeddarRecord};
        let dir = tempfile::tempdir().unwrap();
        let records = (0..4).map(|i| LeddarRecord {
            line: 0,
            label: Label::from_index(i % 2),
            session: Some(format!("s{}", i / 2)),
            timestamp_ms: Some(i as i64 * 100),
            split: None,
            distances: std::array::from_fn(|k| Some(1.0 + 0.15 * k as f32)),
            amplitudes: None,
            tags: Tags::new(),
        });
        let ds = crate::read::tests::leddar_only_dataset(dir.path(), records)?;
        let samples = pair(&ds, PairingMode::LeddarOnly, 0)?;
        let inputs = Inputs {
            camera: false,
            leddar: true,
        };
        let loader = |augment| {
            Loader::new(
                &ds,
                &samples,
                None,
                Preprocess::default(),
                augment,
                inputs,
                9,
            )
        };
        let plain = loader(None)?.batch(&[0, 1, 2, 3], 0)?;
        let expected = Preprocess::default().leddar.apply(
            &std::array::from_fn(|k| Some(1.0 + 0.15 * k as f32)),
            &LeddarGeometry::default(),
        );
        assert!(plain.leddar.chunks(N_CHANNELS).all(|c| c == expected));
        // The camera augmentation alone leaves the Leddar inputs as they are.
        let camera_only = loader(Some(AugmentConfig::default()))?.batch(&[0, 1, 2, 3], 0)?;
        assert_eq!(camera_only.leddar, plain.leddar);
        let noisy = loader(Some(AugmentConfig {
            leddar_noise_m: 0.05,
            ..Default::default()
        }))?;
        let a = noisy.batch(&[0, 1, 2, 3], 0)?;
        assert_ne!(a.leddar, plain.leddar);
        // Seeded per (epoch, sample): the same sample in another batch draws the same noise,
        // another epoch draws other noise.
        assert_eq!(
            noisy.batch(&[2], 0)?.leddar[..],
            a.leddar[2 * N_CHANNELS..3 * N_CHANNELS]
        );
        assert_ne!(
            noisy.batch(&[2], 1)?.leddar[..],
            a.leddar[2 * N_CHANNELS..3 * N_CHANNELS]
        );
        Ok(())
    }
}
