//! FusionNet: a CNN branch for the gray camera frame, an ANN branch for the 16 Leddar channels,
//! their features concatenated and classified by a small fully connected head (2 logits).
//!
//! Defaults: 5 × (conv 3×3, stride 2, pad 1 → ReLU [→ BatchNorm]) with 24/36/48/64/64 channels
//! (225 → 113 → 57 → 29 → 15 → 8, flatten 64·8·8 = 4096); Leddar 4 × (Linear → ReLU)
//! 64/64/32/32; head concat → FC 100 → FC 50 → FC 2. `camera` and `leddar` ablations keep the
//! same head on one branch.
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::{BatchNorm, BatchNormConfig, Linear, LinearConfig, PaddingConfig2d};
use burn::prelude::*;
use burn::tensor::activation::relu;

use crate::error::Error;

/// Side of the model's square input image, pixels (the curb-data preprocessing output).
pub const IMAGE_SIZE: usize = curb_data::IMAGE_SIZE;
/// Number of Leddar inputs.
pub const N_CHANNELS: usize = curb_data::N_CHANNELS;
/// Number of output classes (negative = 0, positive = 1).
pub const N_CLASSES: usize = 2;

/// Which sensor branches feed the head (curb-infer's definition, shared with the device runtime
/// and the model contract).
pub use curb_data::Branches;

/// FusionNet architecture. | Name | Default | Purpose |
/// |---|---|---|
/// | `branches` | fusion | which branches feed the head |
/// | `conv_channels` | 24,36,48,64,64 | output channels of each stride-2 3×3 conv (1–8 layers) |
/// | `batchnorm` | false | BatchNorm after each conv's ReLU |
/// | `ann_widths` | 64,64,32,32 | Leddar branch layer widths (≥ 1 layer) |
/// | `head_widths` | 100,50 | hidden FC widths of the head (the last FC → 2 logits is added) |
#[derive(Config, Debug, PartialEq)]
pub struct FusionNetConfig {
    /// Which branches feed the head.
    #[config(default = "Branches::Fusion")]
    pub branches: Branches,
    /// Output channels of each conv layer (3×3, stride 2, pad 1).
    #[config(default = "vec![24, 36, 48, 64, 64]")]
    pub conv_channels: Vec<usize>,
    /// BatchNorm after each conv's ReLU.
    #[config(default = false)]
    pub batchnorm: bool,
    /// Widths of the Leddar branch's Linear → ReLU layers.
    #[config(default = "vec![64, 64, 32, 32]")]
    pub ann_widths: Vec<usize>,
    /// Hidden widths of the head; a final FC → 2 logits follows.
    #[config(default = "vec![100, 50]")]
    pub head_widths: Vec<usize>,
}

/// Output side of a 3×3, stride 2, pad 1 convolution on a side of `n` pixels.
fn conv_out(n: usize) -> usize {
    (n + 2 - 3) / 2 + 1
}

impl FusionNetConfig {
    /// Check the widths (every width ≥ 1, 1–8 conv layers, ≥ 1 ANN layer); the message names the
    /// field.
    pub fn check(&self) -> crate::error::Result<()> {
        let bad = |field: &str, msg: String| -> Error {
            curb_config::ConfigError::new(format!("model.{field}"), msg).into()
        };
        if self.branches.uses_camera() {
            if self.conv_channels.is_empty() || self.conv_channels.len() > 8 {
                return Err(bad(
                    "conv_channels",
                    format!("needs 1 to 8 layers, got {}", self.conv_channels.len()),
                ));
            }
            if self.conv_channels.contains(&0) {
                return Err(bad("conv_channels", "every width must be ≥ 1".into()));
            }
        }
        if self.branches.uses_leddar() {
            if self.ann_widths.is_empty() {
                return Err(bad("ann_widths", "needs at least one layer".into()));
            }
            if self.ann_widths.contains(&0) {
                return Err(bad("ann_widths", "every width must be ≥ 1".into()));
            }
        }
        if self.head_widths.contains(&0) {
            return Err(bad("head_widths", "every width must be ≥ 1".into()));
        }
        Ok(())
    }

    /// Side of the last conv feature map, pixels (8 for 5 layers on 225).
    pub fn feature_side(&self) -> usize {
        self.conv_channels
            .iter()
            .fold(IMAGE_SIZE, |side, _| conv_out(side))
    }

    /// Length of the flattened camera features (4096 by default); 0 without the camera branch.
    pub fn camera_features(&self) -> usize {
        if !self.branches.uses_camera() {
            return 0;
        }
        let side = self.feature_side();
        self.conv_channels.last().copied().unwrap_or(0) * side * side
    }

    /// Length of the Leddar features (32 by default); 0 without the Leddar branch.
    pub fn leddar_features(&self) -> usize {
        if !self.branches.uses_leddar() {
            return 0;
        }
        self.ann_widths.last().copied().unwrap_or(0)
    }

    /// Build the network with freshly initialized weights on `device` (seed the device first for
    /// reproducible weights). Call [`FusionNetConfig::check`] before.
    pub fn init(&self, device: &Device) -> FusionNet {
        let camera = self.branches.uses_camera().then(|| {
            let mut convs = Vec::new();
            let mut norms = Vec::new();
            let mut c_in = 1;
            for &c in &self.conv_channels {
                convs.push(
                    Conv2dConfig::new([c_in, c], [3, 3])
                        .with_stride([2, 2])
                        .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
                        .init(device),
                );
                if self.batchnorm {
                    norms.push(BatchNormConfig::new(c).init(device));
                }
                c_in = c;
            }
            CameraBranch { convs, norms }
        });
        let leddar = self.branches.uses_leddar().then(|| {
            let mut layers = Vec::new();
            let mut d_in = N_CHANNELS;
            for &w in &self.ann_widths {
                layers.push(LinearConfig::new(d_in, w).init(device));
                d_in = w;
            }
            LeddarBranch { layers }
        });
        let mut head = Vec::new();
        let mut d_in = self.camera_features() + self.leddar_features();
        for &w in self.head_widths.iter().chain(std::iter::once(&N_CLASSES)) {
            head.push(LinearConfig::new(d_in, w).init(device));
            d_in = w;
        }
        FusionNet {
            camera,
            leddar,
            head,
        }
    }

    /// A one-line architecture summary (`fusion conv=24,36,48,64,64 bn=false ann=… head=…`).
    pub fn summary(&self) -> String {
        let j = |v: &[usize]| {
            v.iter()
                .map(|x| x.to_string())
                .collect::<Vec<_>>()
                .join(",")
        };
        format!(
            "{} conv={} bn={} ann={} head={}",
            self.branches,
            j(&self.conv_channels),
            self.batchnorm,
            j(&self.ann_widths),
            j(&self.head_widths)
        )
    }
}

/// The camera branch: stride-2 convolutions with ReLU (and optional BatchNorm).
#[derive(Module, Debug)]
pub struct CameraBranch {
    /// Conv layers, input first.
    pub convs: Vec<Conv2d>,
    /// One BatchNorm per conv, or empty when BatchNorm is off.
    pub norms: Vec<BatchNorm>,
}

impl CameraBranch {
    /// Flattened features of gray images.
    ///
    /// # Shapes
    /// - `image`: `[N, 1, 225, 225]`
    /// - output: `[N, C·S·S]` (`[N, 4096]` by default)
    pub fn forward(&self, image: Tensor<4>) -> Tensor<2> {
        let mut x = image;
        for (i, conv) in self.convs.iter().enumerate() {
            x = crate::conv::conv_relu(conv, x);
            if let Some(bn) = self.norms.get(i) {
                x = crate::norm::batch_norm(bn, x);
            }
        }
        x.flatten(1, 3)
    }
}

/// The Leddar branch: Linear → ReLU layers.
#[derive(Module, Debug)]
pub struct LeddarBranch {
    /// Linear layers, input first.
    pub layers: Vec<Linear>,
}

impl LeddarBranch {
    /// Leddar features.
    ///
    /// # Shapes
    /// - `leddar`: `[N, 16]`
    /// - output: `[N, last ANN width]` (`[N, 32]` by default)
    pub fn forward(&self, leddar: Tensor<2>) -> Tensor<2> {
        let mut x = leddar;
        for layer in &self.layers {
            x = relu(layer.forward(x));
        }
        x
    }
}

/// FusionNet (or one of its single-branch ablations). Build it with [`FusionNetConfig::init`].
#[derive(Module, Debug)]
pub struct FusionNet {
    /// The CNN branch, when the camera is used.
    pub camera: Option<CameraBranch>,
    /// The ANN branch, when the Leddar is used.
    pub leddar: Option<LeddarBranch>,
    /// Head FC layers; ReLU between them, none after the last (logits).
    pub head: Vec<Linear>,
}

impl FusionNet {
    /// Logits [negative, positive] of a batch. An input whose branch the model lacks is ignored.
    ///
    /// # Shapes
    /// - `image`: `[N, 1, 225, 225]` gray frames normalized by curb-data's preprocessing
    /// - `leddar`: `[N, 16]` preprocessed Leddar channels
    /// - output: `[N, 2]` logits
    ///
    /// # Panics
    /// When an input that the model's branches need is `None` (check with
    /// [`FusionNet::check_inputs`]).
    pub fn forward(&self, image: Option<Tensor<4>>, leddar: Option<Tensor<2>>) -> Tensor<2> {
        self.forward_masked(image, leddar, None)
    }

    /// [`FusionNet::forward`] with each branch's features multiplied by a per-frame factor
    /// before the head (training's branch dropout: 0 drops the branch for that frame, 1 keeps
    /// it). `keep` is ignored unless the network has both branches.
    ///
    /// # Shapes
    /// - `keep`: `([N, 1] camera, [N, 1] Leddar)`; the rest as in [`FusionNet::forward`]
    ///
    /// # Panics
    /// As [`FusionNet::forward`].
    pub fn forward_masked(
        &self,
        image: Option<Tensor<4>>,
        leddar: Option<Tensor<2>>,
        keep: Option<(Tensor<2>, Tensor<2>)>,
    ) -> Tensor<2> {
        let mut feats = Vec::with_capacity(2);
        if let Some(cam) = &self.camera {
            let Some(image) = image else {
                panic!("FusionNet has a camera branch but got no image input")
            };
            feats.push(cam.forward(image));
        }
        if let Some(led) = &self.leddar {
            let Some(leddar) = leddar else {
                panic!("FusionNet has a Leddar branch but got no leddar input")
            };
            feats.push(led.forward(leddar));
        }
        if let (Some((cam_keep, led_keep)), 2) = (keep, feats.len()) {
            let led = feats.remove(1);
            let cam = feats.remove(0);
            let (cam_shape, led_shape) = (cam.shape(), led.shape());
            feats.push(cam * cam_keep.expand(cam_shape));
            feats.push(led * led_keep.expand(led_shape));
        }
        let mut x = if feats.len() == 1 {
            feats.remove(0)
        } else {
            Tensor::cat(feats, 1)
        };
        let last = self.head.len().saturating_sub(1);
        for (i, fc) in self.head.iter().enumerate() {
            x = fc.forward(x);
            if i < last {
                x = relu(x);
            }
        }
        x
    }

    /// The branches this network was built with.
    pub fn branches(&self) -> Branches {
        match (self.camera.is_some(), self.leddar.is_some()) {
            (true, false) => Branches::Camera,
            (false, true) => Branches::Leddar,
            _ => Branches::Fusion,
        }
    }

    /// Check that the inputs present cover the branches (an error names the missing stream).
    pub fn check_inputs(&self, has_image: bool, has_leddar: bool) -> crate::error::Result<()> {
        if self.camera.is_some() && !has_image {
            return Err(Error::Data(
                "the model has a camera branch but the data has no camera frames".into(),
            ));
        }
        if self.leddar.is_some() && !has_leddar {
            return Err(Error::Data(
                "the model has a Leddar branch but the data has no Leddar frames".into(),
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tiny(branches: Branches) -> FusionNetConfig {
        FusionNetConfig::new()
            .with_branches(branches)
            .with_conv_channels(vec![2, 2, 2, 2, 2])
            .with_ann_widths(vec![4, 4])
            .with_head_widths(vec![8])
    }

    #[test]
    fn default_widths_match_the_module_doc() {
        let c = FusionNetConfig::new();
        assert_eq!(c.feature_side(), 8);
        assert_eq!(c.camera_features(), 4096);
        assert_eq!(c.leddar_features(), 32);
        assert!(c.check().is_ok());
    }

    #[test]
    fn forward_gives_two_logits_per_frame_for_every_branch_set() {
        let device = Device::flex();
        for b in Branches::ALL {
            for bn in [false, true] {
                let net = tiny(b).with_batchnorm(bn).init(&device);
                assert_eq!(net.branches(), b);
                let img = Tensor::<4>::zeros([3, 1, IMAGE_SIZE, IMAGE_SIZE], &device);
                let led = Tensor::<2>::zeros([3, N_CHANNELS], &device);
                let out = net.forward(Some(img), Some(led));
                assert_eq!(out.dims(), [3, 2]);
            }
        }
    }

    #[test]
    fn a_dropped_branch_no_longer_reaches_the_logits() {
        let device = Device::flex();
        device.seed(3);
        // Wide enough that no branch is all dead ReLUs whatever weights the shared seed draws.
        let wide = |b: Branches| {
            tiny(b)
                .with_conv_channels(vec![8, 8, 8, 8, 8])
                .with_ann_widths(vec![32, 32])
                .with_head_widths(vec![32])
        };
        let net = wide(Branches::Fusion).init(&device);
        let n = 4;
        // Textured inputs (a ramp times `v`), so that ReLUs see both signs.
        let ramp = |len: usize, v: f32| -> Vec<f32> {
            (0..len)
                .map(|i| v * ((i % 37) as f32 / 18.0 - 1.0))
                .collect()
        };
        let px = n * IMAGE_SIZE * IMAGE_SIZE;
        let img = |v: f32| {
            Tensor::<4>::from_data(
                TensorData::new(ramp(px, v), [n, 1, IMAGE_SIZE, IMAGE_SIZE]),
                &device,
            )
        };
        let led = |v: f32| {
            Tensor::<2>::from_data(
                TensorData::new(ramp(n * N_CHANNELS, v), [n, N_CHANNELS]),
                &device,
            )
        };
        let keep = |c: [f32; 4], l: [f32; 4]| {
            Some((
                Tensor::<2>::from_data(TensorData::new(c.to_vec(), [n, 1]), &device),
                Tensor::<2>::from_data(TensorData::new(l.to_vec(), [n, 1]), &device),
            ))
        };
        let vals = |t: Tensor<2>| t.into_data().try_into_vec::<f32>().unwrap_or_default();
        let close = |a: &[f32], b: &[f32]| a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-6);
        // Keeping both branches of every frame is the plain forward.
        let plain = vals(net.forward(Some(img(0.3)), Some(led(0.5))));
        let kept =
            vals(net.forward_masked(Some(img(0.3)), Some(led(0.5)), keep([1.0; 4], [1.0; 4])));
        assert_eq!(plain.len(), 2 * n);
        assert!(close(&plain, &kept));
        // Frame 0 without its camera, frame 1 without its Leddar, frames 2 and 3 whole.
        let mask = || keep([0.0, 1.0, 1.0, 1.0], [1.0, 0.0, 1.0, 1.0]);
        let a = vals(net.forward_masked(Some(img(0.3)), Some(led(0.5)), mask()));
        let other_image = vals(net.forward_masked(Some(img(-0.8)), Some(led(0.5)), mask()));
        let other_leddar = vals(net.forward_masked(Some(img(0.3)), Some(led(2.5)), mask()));
        assert!(
            close(&a[..2], &other_image[..2]),
            "frame 0 ignores its image"
        );
        assert!(
            !close(&a[2..4], &other_image[2..4]),
            "frame 1 sees its image"
        );
        assert!(
            close(&a[2..4], &other_leddar[2..4]),
            "frame 1 ignores its Leddar"
        );
        assert!(
            !close(&a[..2], &other_leddar[..2]),
            "frame 0 sees its Leddar"
        );
        assert!(!close(&a[4..], &other_image[4..]) && !close(&a[4..], &other_leddar[4..]));
        // A single-branch network ignores the factors.
        let cam = wide(Branches::Camera).init(&device);
        let x = vals(cam.forward(Some(img(0.3)), None));
        let y = vals(cam.forward_masked(Some(img(0.3)), None, keep([0.0; 4], [0.0; 4])));
        assert!(close(&x, &y));
    }

    #[test]
    fn check_names_the_field() {
        let c = FusionNetConfig::new().with_conv_channels(vec![]);
        match c.check() {
            Err(Error::Config(e)) => assert_eq!(e.key(), "model.conv_channels"),
            other => panic!("expected a config error, got {other:?}"),
        }
        let c = FusionNetConfig::new()
            .with_branches(Branches::Leddar)
            .with_conv_channels(vec![]);
        assert!(
            c.check().is_ok(),
            "the camera widths do not matter without a camera"
        );
        let c = FusionNetConfig::new().with_ann_widths(vec![3, 0]);
        assert!(c.check().is_err());
    }

    #[test]
    fn missing_input_is_reported() {
        let device = Device::flex();
        let net = tiny(Branches::Fusion).init(&device);
        assert!(net.check_inputs(true, false).is_err());
        assert!(net.check_inputs(false, true).is_err());
        assert!(net.check_inputs(true, true).is_ok());
        let net = tiny(Branches::Leddar).init(&device);
        assert!(net.check_inputs(false, true).is_ok());
    }
}
