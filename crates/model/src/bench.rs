//! Training-step throughput on synthetic batches (no dataset): images per second of the full
//! step (forward, cross-entropy, backward, AdamW update) and where the time goes.
use std::time::Instant;

use burn::module::Module;
use burn::nn::loss::CrossEntropyLossConfig;
use burn::optim::GradientsParams;

use crate::config::TrainConfig;
use crate::data::Batch;
use crate::error::Result;
use crate::model::FusionNetConfig;
use crate::train::{batch_tensors, optimizer};
use curb_gp::robust::median;

/// Timings of one configuration, milliseconds per step (medians over the measured steps).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct StepTimes {
    /// Where it ran (`cpu`, `wgpu`, `cuda:N`).
    pub device: String,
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

/// Time `steps` training steps of `net` at `batch` frames after `warmup` unmeasured steps on
/// `device` (on the CPU: rayon's current pool, see [`crate::train::set_threads`]). Every step
/// reads its loss and one updated weight back, so GPU work is waited for.
pub fn bench_train_step(
    net: &FusionNetConfig,
    batch: usize,
    warmup: usize,
    steps: usize,
    on: crate::DeviceChoice,
) -> Result<StepTimes> {
    net.check()?;
    let plain = crate::device::open(on)?;
    let device = plain.clone().autodiff();
    device.seed(0);
    let mut model = net.init(&device);
    let mut optim = optimizer(&TrainConfig::default());
    let b = Batch::synthetic(batch, 0x1234_5678);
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
    let step_ms = median(&tot);
    let inf_ms = median(&inf);
    Ok(StepTimes {
        device: on.to_string(),
        batch,
        threads: rayon::current_num_threads(),
        forward_ms: median(&fw),
        backward_ms: median(&bw),
        optim_ms: median(&op),
        step_ms,
        images_per_s: batch as f64 / (step_ms / 1e3),
        infer_images_per_s: batch as f64 / (inf_ms / 1e3),
    })
}
