//! An exponential moving average of the trained weights, as ultralytics' `ModelEMA` keeps one:
//! after optimizer step `t` (1-based), every float tensor of the model — weights, biases and the
//! BatchNorm running statistics — becomes
//!
//! `ema ← d·ema + (1 − d)·θ`, with `d = decay · (1 − exp(−t / tau))`,
//!
//! so the average follows the weights closely for the first `tau` steps and then smooths over
//! about `1 / (1 − decay)` steps. Validation, `weights/best` and the export use the average; the
//! optimizer keeps training `θ`. `d` depends only on `t`, so a resumed run (which stores the
//! average and `θ`) continues the same sequence.
use burn::module::{Module, ModuleMapper, ModuleVisitor, Param};
use burn::prelude::*;

use crate::error::{Error, Result};
use crate::model::FusionNet;

/// The moving average of a [`FusionNet`]'s float tensors (on the plain, non-autodiff device).
#[derive(Debug, Clone)]
pub struct Ema {
    /// The averaged network (evaluation-mode module).
    pub model: FusionNet,
    decay: f64,
    tau: f64,
}

impl Ema {
    /// Start an average at `model` (the initial or the resumed average), `decay` in (0, 1),
    /// warm-up `tau` > 0 in optimizer steps.
    pub fn new(model: FusionNet, decay: f64, tau: f64) -> Self {
        Ema { model, decay, tau }
    }

    /// The blend factor `d` after optimizer step `step` (1-based).
    pub fn factor(&self, step: u64) -> f64 {
        self.decay * (1.0 - (-(step as f64) / self.tau).exp())
    }

    /// Blend the weights of `trained` (any device, autodiff or not) in after optimizer step
    /// `step` (1-based). Refuses a network whose tensors do not match the average's one by one.
    pub fn update(&mut self, trained: &FusionNet, step: u64) -> Result<()> {
        let mut collect = Collect(Vec::new());
        trained.visit(&mut collect);
        let n = collect.0.len();
        let d = self.factor(step) as f32;
        let mut blend = Blend {
            src: collect.0.into_iter(),
            d,
            used: 0,
            error: None,
        };
        self.model = self.model.clone().map(&mut blend);
        if let Some(e) = blend.error {
            return Err(Error::Internal(format!("weight average: {e}")));
        }
        if blend.used != n {
            return Err(Error::Internal(format!(
                "weight average: the network has {n} float tensors, the average {}",
                blend.used
            )));
        }
        Ok(())
    }
}

/// Every float tensor of a module, in visiting order, as host data.
struct Collect(Vec<TensorData>);

impl ModuleVisitor for Collect {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        self.0.push(param.val().into_data());
    }
}

/// Replaces each float tensor `e` of the average with `d·e + (1 − d)·θ`, `θ` taken in the same
/// visiting order from the trained network.
struct Blend {
    src: std::vec::IntoIter<TensorData>,
    d: f32,
    used: usize,
    error: Option<String>,
}

impl ModuleMapper for Blend {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let Some(theta) = self.src.next() else {
            self.used += 1;
            return param;
        };
        self.used += 1;
        let d = self.d;
        let mut error = None;
        let out = param.map(|e| {
            if *theta.shape() != e.shape() {
                error = Some(format!(
                    "tensor {} has shape {:?} in the network and {:?} in the average",
                    self.used,
                    theta.shape(),
                    e.shape()
                ));
                return e;
            }
            let theta = Tensor::<D>::from_data(theta, &e.device());
            e.mul_scalar(d) + theta.mul_scalar(1.0 - d)
        });
        if self.error.is_none() {
            self.error = error;
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::checkpoint::tests::tiny;

    fn floats(m: &FusionNet) -> Vec<f32> {
        let mut c = Collect(Vec::new());
        m.visit(&mut c);
        c.0.into_iter()
            .flat_map(|d| d.try_into_vec::<f32>().unwrap())
            .collect()
    }

    #[test]
    fn update_blends_every_tensor_with_the_warmed_up_factor() -> Result<()> {
        let device = crate::default_device();
        let a = tiny().with_batchnorm(true).init(&device);
        let b = tiny().with_batchnorm(true).init(&device);
        let (fa, fb) = (floats(&a), floats(&b));
        assert_eq!(fa.len(), fb.len());
        assert!(
            fa.iter().zip(&fb).any(|(x, y)| x != y),
            "two inits are equal"
        );
        let mut ema = Ema::new(a, 0.9, 2.0);
        let d = ema.factor(1);
        assert!((d - 0.9 * (1.0 - (-0.5f64).exp())).abs() < 1e-12);
        ema.update(&b, 1)?;
        let fe = floats(&ema.model);
        assert_eq!(fe.len(), fa.len());
        let d = d as f32;
        for ((e, x), y) in fe.iter().zip(&fa).zip(&fb) {
            let want = x * d + y * (1.0 - d);
            assert!(
                (e - want).abs() <= 1e-6 * (1.0 + want.abs()),
                "{e} vs {want}"
            );
        }
        // Late in training the factor approaches `decay`.
        assert!((ema.factor(1_000) - 0.9).abs() < 1e-12);
        Ok(())
    }

    #[test]
    fn a_network_of_another_shape_is_refused() {
        let device = crate::default_device();
        let a = tiny().init(&device);
        let other = tiny().with_head_widths(vec![5]).init(&device);
        let mut ema = Ema::new(a, 0.9, 2.0);
        assert!(ema.update(&other, 1).is_err());
    }
}
