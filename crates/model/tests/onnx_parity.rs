//! burn vs tract parity of the ONNX export: the exported file, loaded by curb-infer (tract),
//! gives the burn model's logits to ≤ 1e-4 max abs difference, for fusion and single-branch
//! models (with and without BatchNorm), at batch 1 and batch > 1, on random and on structured
//! image-like frames.
#![allow(clippy::unwrap_used, clippy::expect_used)]
use burn::module::Module;
use burn::prelude::*;
use curb_data::preprocess::IMAGE_PIXELS;
use curb_data::{GrayFrame, N_CHANNELS, Preprocess};
use curb_infer::{Batch, InferOptions, OnnxModel};
use curb_model::export::export_onnx;
use curb_model::{Branches, FusionNet, FusionNetConfig};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const TOL: f32 = 1e-4;

type R<T> = std::result::Result<T, Box<dyn std::error::Error>>;

/// A curb-like gray frame: a vertical brightness gradient, a step edge at a frame-dependent row
/// and texture noise.
fn structured(seed: u64) -> GrayFrame {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    let edge = 60 + (seed as usize * 37) % 120;
    GrayFrame(
        (0..IMAGE_PIXELS)
            .map(|i| {
                let (y, x) = (i / 225, i % 225);
                let base = if y > edge + x / 8 { 170.0 } else { 90.0 };
                (base + 0.2 * y as f32 + 25.0 * r.random::<f32>()).clamp(0.0, 255.0) as u8
            })
            .collect(),
    )
}

fn burn_logits(net: &FusionNet, b: &Batch, br: Branches) -> Vec<[f32; 2]> {
    let device = curb_model::default_device();
    let n = b.len();
    let img = br.uses_camera().then(|| {
        Tensor::<4>::from_data(
            TensorData::new(b.image().to_vec(), [n, 1, 225, 225]),
            &device,
        )
    });
    let led = br.uses_leddar().then(|| {
        Tensor::<2>::from_data(
            TensorData::new(b.leddar().to_vec(), [n, N_CHANNELS]),
            &device,
        )
    });
    let v: Vec<f32> = net
        .forward(img, led)
        .into_data()
        .try_into_vec::<f32>()
        .expect("burn logits are f32");
    v.chunks_exact(2).map(|c| [c[0], c[1]]).collect()
}

fn max_diff(a: &[[f32; 2]], b: &[[f32; 2]]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .flat_map(|(x, y)| [(x[0] - y[0]).abs(), (x[1] - y[1]).abs()])
        .fold(0.0, f32::max)
}

fn check(branches: Branches, batchnorm: bool, seed: u64) -> R<f32> {
    let device = curb_model::default_device();
    device.seed(seed);
    let net = FusionNetConfig::new()
        .with_branches(branches)
        .with_batchnorm(batchnorm)
        .init(&device)
        .valid();
    let meta = curb_infer::ModelMeta::new("test", Preprocess::default(), branches, "parity");
    // Exporting traces the module on burn's capture device, which leaves BatchNorm's running
    // statistics there: compute every burn reference before exporting.
    let pre = Preprocess::default();
    let mut rng = ChaCha8Rng::seed_from_u64(seed * 7919 + 13);
    let mut worst = 0.0f32;
    // Random normalized inputs (batch 6), then structured frames through curb-data's
    // preprocessing (batch 5), each also frame by frame (batch 1).
    let mut random = Batch::new();
    for _ in 0..6 {
        let img: Vec<f32> = (0..IMAGE_PIXELS)
            .map(|_| rng.random_range(-1.0f32..1.0))
            .collect();
        let led: Vec<f32> = (0..N_CHANNELS)
            .map(|_| rng.random_range(-1.0f32..3.0))
            .collect();
        random.push_normalized(branches, Some(img.as_slice()), Some(led.as_slice()))?;
    }
    let mut real = Batch::new();
    for s in 0..5 {
        let mut d = [None; N_CHANNELS];
        for (i, v) in d.iter_mut().enumerate() {
            if (i + s) % 6 != 0 {
                *v = Some(0.8 + 0.15 * i as f32 + 0.3 * rng.random::<f32>());
            }
        }
        real.push(
            branches,
            &pre,
            Some(&structured(s as u64 + seed)),
            Some(&d),
            &curb_data::LeddarGeometry::default(),
        )?;
    }
    let wants = [
        burn_logits(&net, &random, branches),
        burn_logits(&net, &real, branches),
    ];
    let ex = export_onnx(&net, &meta, &device)?;
    let dir = tempfile::tempdir()?;
    let path = dir.path().join("m.onnx");
    std::fs::write(&path, &ex.bytes)?;
    let model = OnnxModel::load(&path, InferOptions::default())?;
    assert_eq!(model.fixed_batch(), None, "batch axis must be symbolic");

    // The same file with the batch axis left symbolic, and specialized to batch 1 and 4 (a
    // batch of another size then runs in zero-padded chunks).
    let mut models = vec![model];
    for n in [1, 4] {
        let m = OnnxModel::load(
            &path,
            InferOptions {
                batch: Some(n),
                ..InferOptions::default()
            },
        )?;
        assert_eq!(m.fixed_batch(), Some(n));
        models.push(m);
    }
    for model in &mut models {
        for (batch, want) in [&random, &real].into_iter().zip(&wants) {
            let got = model.run(batch)?;
            assert_eq!(got.len(), batch.len());
            worst = worst.max(max_diff(&got, want));
            for i in 0..batch.len() {
                let mut one = Batch::new();
                let (im, le) = (
                    batch.image().get(i * IMAGE_PIXELS..(i + 1) * IMAGE_PIXELS),
                    batch.leddar().get(i * N_CHANNELS..(i + 1) * N_CHANNELS),
                );
                one.push_normalized(branches, im, le)?;
                let g1 = model.run(&one)?;
                worst = worst.max(max_diff(&g1, &want[i..i + 1]));
            }
        }
    }
    // The plan `val` runs (`FRAMES_BATCH` frames a run, the last one padded; two workers) gives
    // every frame the very bits of the batch-1 plan that `predict` runs.
    let mut frames = OnnxModel::load(&path, InferOptions::frames(2))?;
    assert_eq!(frames.fixed_batch(), Some(curb_infer::FRAMES_BATCH));
    for batch in [&random, &real] {
        let bits = |v: Vec<[f32; 2]>| v.iter().flatten().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(
            bits(frames.run(batch)?),
            bits(models[1].run(batch)?),
            "{branches} bn={batchnorm}: the frames plan differs from the batch-1 plan"
        );
    }
    // curb-infer's convolution against tract's own on the same file: within 1e-5 (the bits
    // on the machines measured).
    let mut own = OnnxModel::load(
        &path,
        InferOptions {
            tract_conv: true,
            ..InferOptions::stream(1)
        },
    )?;
    for batch in [&random, &real] {
        let (a, b) = (own.run(batch)?, models[1].run(batch)?);
        let d = max_diff(&a, &b);
        let same = a
            .iter()
            .flatten()
            .zip(b.iter().flatten())
            .filter(|(x, y)| x.to_bits() == y.to_bits())
            .count();
        eprintln!(
            "{branches} bn={batchnorm}: PlaneConv against tract's convolution: {same} of {} logits the same bits, max diff {d:e}",
            2 * a.len()
        );
        assert!(
            d <= 1e-5,
            "{branches} bn={batchnorm}: PlaneConv against tract's convolution: {d:e}"
        );
    }
    assert!(
        worst <= TOL,
        "{branches} bn={batchnorm}: max |burn - tract| = {worst:e} > {TOL:e}"
    );
    eprintln!("{branches} bn={batchnorm}: max |burn - tract| = {worst:e}");
    Ok(worst)
}

#[test]
fn fusion_matches() -> R<()> {
    check(Branches::Fusion, false, 1)?;
    check(Branches::Fusion, true, 2)?;
    Ok(())
}

#[test]
fn camera_only_matches() -> R<()> {
    check(Branches::Camera, false, 3)?;
    Ok(())
}

#[test]
fn leddar_only_matches() -> R<()> {
    check(Branches::Leddar, false, 4)?;
    Ok(())
}
