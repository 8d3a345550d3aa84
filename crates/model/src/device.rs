//! Where burn runs: `cpu` (burn-flex, always built), `wgpu` or `cuda[:N]` (Cargo features of
//! the same names). [`DeviceChoice`] is what `--device` and `train.device` say; [`open`] turns
//! it into a burn [`Device`], or an error naming what is missing.
//!
//! curb-model's fused conv + ReLU and training-mode BatchNorm run on burn-flex only; on a GPU
//! device burn's own operations run (the same maths, other kernels and reduction order, so the
//! numbers agree within float tolerance, not bit for bit).
use std::fmt;
use std::str::FromStr;

use burn::prelude::Device;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// A device choice: `cpu`, `wgpu`, `cuda` or `cuda:N`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub enum DeviceChoice {
    /// burn-flex on the CPU (the default, in every build).
    #[default]
    Cpu,
    /// burn's wgpu backend on the adapter wgpu prefers (Vulkan, Metal or DX12; a high-power GPU
    /// first; `CUBECL_WGPU_DEFAULT_DEVICE`, e.g. `DiscreteGpu(1)` or `Cpu`, picks another).
    Wgpu,
    /// burn's CUDA backend on the GPU of this index.
    Cuda(usize),
}

impl DeviceChoice {
    /// Whether this build contains the backend.
    pub fn is_compiled_in(self) -> bool {
        match self {
            DeviceChoice::Cpu => true,
            DeviceChoice::Wgpu => cfg!(feature = "wgpu"),
            DeviceChoice::Cuda(_) => cfg!(feature = "cuda"),
        }
    }

    /// `Err` with what to do when this build lacks the backend.
    pub fn check_compiled_in(self) -> std::result::Result<(), String> {
        if self.is_compiled_in() {
            return Ok(());
        }
        let feature = match self {
            DeviceChoice::Cuda(_) => "cuda",
            _ => "wgpu",
        };
        Err(format!(
            "`{self}` is not in this build of curbfuse (it has {}): build it with \
             `cargo build --release --features {feature}`",
            DeviceChoice::compiled_in().join(", ")
        ))
    }

    /// The devices this build can open, as `--device` spells them.
    pub fn compiled_in() -> Vec<&'static str> {
        let mut v = vec!["cpu"];
        if cfg!(feature = "wgpu") {
            v.push("wgpu");
        }
        if cfg!(feature = "cuda") {
            v.push("cuda[:N]");
        }
        v
    }
}

impl fmt::Display for DeviceChoice {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DeviceChoice::Cpu => f.write_str("cpu"),
            DeviceChoice::Wgpu => f.write_str("wgpu"),
            DeviceChoice::Cuda(0) => f.write_str("cuda"),
            DeviceChoice::Cuda(n) => write!(f, "cuda:{n}"),
        }
    }
}

impl FromStr for DeviceChoice {
    type Err = String;

    fn from_str(s: &str) -> std::result::Result<Self, String> {
        let t = s.trim().to_ascii_lowercase();
        let bad = || format!("unknown device `{s}`: expected `cpu`, `wgpu`, `cuda` or `cuda:N`");
        match t.split_once(':') {
            None => match t.as_str() {
                "cpu" => Ok(DeviceChoice::Cpu),
                "wgpu" => Ok(DeviceChoice::Wgpu),
                "cuda" => Ok(DeviceChoice::Cuda(0)),
                _ => Err(bad()),
            },
            Some(("cuda", n)) => n.parse().map(DeviceChoice::Cuda).map_err(|_| {
                format!("device `{s}`: the CUDA index must be a number, e.g. `cuda:1`")
            }),
            Some(_) => Err(bad()),
        }
    }
}

impl TryFrom<String> for DeviceChoice {
    type Error = String;

    fn try_from(s: String) -> std::result::Result<Self, String> {
        s.parse()
    }
}

impl From<DeviceChoice> for String {
    fn from(d: DeviceChoice) -> String {
        d.to_string()
    }
}

/// Open `choice` as a burn device (without autodiff), checking that it is compiled in and
/// present. Each choice is opened once per process and then reused.
///
/// # Errors
/// [`Error::Device`] when the backend is not in this build, when no adapter or driver is found,
/// or when a first operation on the device fails.
pub fn open(choice: DeviceChoice) -> Result<Device> {
    use std::sync::{Mutex, OnceLock};
    type Opened = Vec<(DeviceChoice, std::result::Result<Device, String>)>;
    static OPENED: OnceLock<Mutex<Opened>> = OnceLock::new();

    if choice == DeviceChoice::Cpu {
        return Ok(Device::flex());
    }
    choice.check_compiled_in().map_err(Error::Device)?;
    let cell = OPENED.get_or_init(|| Mutex::new(Vec::new()));
    let mut opened = cell
        .lock()
        .map_err(|_| Error::Internal("the device table is poisoned".into()))?;
    if let Some((_, r)) = opened.iter().find(|(c, _)| *c == choice) {
        return r.clone().map_err(Error::Device);
    }
    let r = open_new(choice).and_then(|d| probe(choice, d));
    opened.push((choice, r.clone()));
    r.map_err(Error::Device)
}

/// Whether `device` is burn-flex (with or without autodiff), where curb-model's own fused
/// operations run.
pub fn is_flex(device: &Device) -> bool {
    matches!(
        device.as_dispatch().clone().inner(),
        burn::backend::DispatchDevice::Flex(_)
    )
}

#[cfg_attr(not(any(feature = "wgpu", feature = "cuda")), allow(unused_variables))]
fn open_new(choice: DeviceChoice) -> std::result::Result<Device, String> {
    match choice {
        #[cfg(feature = "wgpu")]
        DeviceChoice::Wgpu => Device::wgpu_options().init().map_err(|e| {
            format!(
                "no wgpu adapter (Vulkan, Metal or DX12) could be opened: {e}. On Linux without \
                 a GPU, Mesa's software Vulkan driver (Debian: mesa-vulkan-drivers) provides one"
            )
        }),
        #[cfg(feature = "cuda")]
        DeviceChoice::Cuda(n) => Ok(Device::cuda(n)),
        _ => Err(format!("`{choice}` is not in this build")),
    }
}

/// Run one small operation on `device`: backends that load their driver lazily (CUDA) panic on
/// first use when it is missing, and that panic becomes an error here.
fn probe(choice: DeviceChoice, device: Device) -> std::result::Result<Device, String> {
    use burn::tensor::Tensor;
    let hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(|_| {}));
    let d = device.clone();
    let r = std::panic::catch_unwind(move || {
        let t = Tensor::<1>::from_floats([1.0f32, 2.0, 3.0], &d);
        t.sum().into_scalar::<f32>()
    });
    std::panic::set_hook(hook);
    match r {
        Ok(s) if (s - 6.0).abs() < 1e-6 => Ok(device),
        Ok(s) => Err(format!("`{choice}`: a test sum gave {s}, not 6")),
        Err(p) => {
            let msg = p
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_else(|| "a panic without a message".into());
            let hint = match choice {
                DeviceChoice::Cuda(_) => {
                    " (is the NVIDIA driver installed, with NVRTC from the CUDA toolkit, and does \
                     the GPU index exist?)"
                }
                _ => "",
            };
            Err(format!("`{choice}` failed on first use: {msg}{hint}"))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_and_prints_every_spelling() {
        for (s, d) in [
            ("cpu", DeviceChoice::Cpu),
            ("wgpu", DeviceChoice::Wgpu),
            ("cuda", DeviceChoice::Cuda(0)),
            ("CUDA:2", DeviceChoice::Cuda(2)),
        ] {
            assert_eq!(s.parse::<DeviceChoice>(), Ok(d));
            assert_eq!(d.to_string().parse::<DeviceChoice>(), Ok(d));
        }
        for bad in ["gpu", "cuda:x", "wgpu:1", ""] {
            let e = bad.parse::<DeviceChoice>().unwrap_err();
            assert!(e.contains(&format!("`{bad}`")), "{e}");
        }
    }

    #[test]
    fn cpu_opens_and_missing_backends_name_their_feature() {
        assert!(open(DeviceChoice::Cpu).is_ok());
        for c in [DeviceChoice::Wgpu, DeviceChoice::Cuda(0)] {
            if !c.is_compiled_in() {
                let e = open(c).unwrap_err().to_string();
                assert!(e.contains("--features"), "{e}");
                assert!(e.contains(&c.to_string()), "{e}");
            }
        }
    }
}
