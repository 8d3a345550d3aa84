//! Training-step throughput on synthetic batches (no dataset): images per second of the full
//! step (forward, cross-entropy, backward, AdamW update) and where the time goes.
use std::time::Instant;

use burn::module::Module;
use burn::nn::loss::CrossEntropyLossConfig;
use burn::optim::GradientsParams;

use crate::config::TrainConfig;
use crate::data::Batch;
use crate::error::Result;
use crate::model::{FusionNetConfig, IMAGE_SIZE, N_CHANNELS};
use crate::train::{batch_tensors, optimizer};

/// Timings of one configuration, milliseconds per step (medians over the measured steps).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct StepTimes {
    /// Frames per step.
    pub batch: usize,
    /// Threads of rayon's pool.
    pub threads: usize,
    /// Forward pass and loss, ms.
    pub forward_ms: f64,
    /// Backward pass (gradients), ms.
    pub backward_ms: f64,
    /// Optimizer update, ms.
    pub optim_ms: f64,
    /// Whole step, ms.
    pub step_ms: f64,
    /// `batch / step` in images per second.
    pub images_per_s: f64,
    /// Validation-mode forward alone (inference), images per second.
    pub infer_images_per_s: f64,
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    if v.is_empty() { 0.0 } else { v[v.len() / 2] }
}

/// A deterministic synthetic batch (values in [−1, 1], alternating labels).
pub fn synthetic_batch(n: usize) -> Batch {
    let px = IMAGE_SIZE * IMAGE_SIZE;
    let mut s = 0x1234_5678u32;
    let mut next = move || {
        s ^= s << 13;
        s ^= s >> 17;
        s ^= s << 5;
        (s as f32 / u32::MAX as f32) * 2.0 - 1.0
    };
    Batch {
        images: (0..n * px).map(|_| next()).collect(),
        leddar: (0..n * N_CHANNELS).map(|_| next()).collect(),
        labels: (0..n).map(|i| i % 2).collect(),
        n,
    }
}

/// Time `steps` training steps of `net` at `batch` frames after `warmup` unmeasured steps, on
/// rayon's current pool (see [`crate::train::set_threads`]).
pub fn bench_train_step(
    net: &FusionNetConfig,
    batch: usize,
    warmup: usize,
    steps: usize,
) -> Result<StepTimes> {
    net.check()?;
    let plain = crate::default_device();
    let device = plain.clone().autodiff();
    device.seed(0);
    let mut model = net.init(&device);
    let mut optim = optimizer(&TrainConfig::default());
    let b = synthetic_batch(batch);
    let loss_fn = CrossEntropyLossConfig::new().init(&device);
    let (mut fw, mut bw, mut op, mut tot) = (vec![], vec![], vec![], vec![]);
    for i in 0..warmup + steps {
        let t0 = Instant::now();
        let (img, led, y) = batch_tensors(&b, &device);
        let logits = model.forward(img, led);
        let loss = loss_fn.forward(logits, y);
        // Reading the loss forces the forward pass to finish.
        let _ = loss.clone().into_data();
        let t1 = Instant::now();
        let grads = GradientsParams::from_grads(loss.backward(), &model);
        let t2 = Instant::now();
        model = optim.step(1e-3, model, grads);
        // Reading one parameter waits for the update.
        if let Some(fc) = model.head.last() {
            let _ = fc.weight.val().into_data();
        }
        let t3 = Instant::now();
        if i >= warmup {
            fw.push((t1 - t0).as_secs_f64() * 1e3);
            bw.push((t2 - t1).as_secs_f64() * 1e3);
            op.push((t3 - t2).as_secs_f64() * 1e3);
            tot.push((t3 - t0).as_secs_f64() * 1e3);
        }
    }
    let vm = model.valid();
    let mut inf = vec![];
    for i in 0..warmup.max(1) + steps {
        let t0 = Instant::now();
        let (img, led, _) = batch_tensors(&b, &plain);
        let _ = vm.forward(img, led).into_data();
        if i >= warmup.max(1) {
            inf.push(t0.elapsed().as_secs_f64() * 1e3);
        }
    }
    let step_ms = median(&mut tot);
    let inf_ms = median(&mut inf);
    Ok(StepTimes {
        batch,
        threads: rayon::current_num_threads(),
        forward_ms: median(&mut fw),
        backward_ms: median(&mut bw),
        optim_ms: median(&mut op),
        step_ms,
        images_per_s: batch as f64 / (step_ms / 1e3),
        infer_images_per_s: batch as f64 / (inf_ms / 1e3),
    })
}
