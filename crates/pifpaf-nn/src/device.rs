//! Where a network runs: the device names of `--device` and `--devices` (openpifpaf picks CUDA
//! when PyTorch sees it and the CPU otherwise; here the backends compiled in decide), and
//! which of burn's backends can take part in data-parallel training.
//!
//! A device the build lacks, or an adapter the machine lacks, is an [`Error::Device`] naming
//! the device: never a silent fall-back to another device, never a panic at the first tensor.

use std::fmt;
use std::str::FromStr;

use burn::tensor::Device;

use crate::{Error, Result};

/// A device by name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum DeviceName {
    /// `auto`: the first GPU the build can reach — CUDA, then Vulkan, then wgpu's own choice
    /// of graphics API — else the CPU. A software Vulkan driver (lavapipe) is no GPU here:
    /// the CPU's own path is faster.
    Auto,
    /// `cpu`: burn's pure-Rust `flex` backend, with pifpaf's CPU inference path.
    Cpu,
    /// `cuda` or `cuda:N`: the N-th CUDA device through CubeCL (feature `cuda`).
    Cuda(usize),
    /// `vulkan` or `vulkan:N` (feature `vulkan`): through CubeCL's wgpu runtime pinned to
    /// Vulkan (SPIR-V kernels). Without an index the best adapter (a GPU before a software
    /// driver), else the N-th adapter Vulkan lists (`pifpaf devices` prints them).
    Vulkan(Option<usize>),
    /// `wgpu` or `wgpu:N` (feature `wgpu`): CubeCL's wgpu runtime on the graphics API it
    /// settles on (Vulkan, Metal, DX12, OpenGL; WGSL kernels), the best adapter or the N-th.
    Wgpu(Option<usize>),
    /// `tch` or `tch-cuda:N`: libtorch on the CPU or the N-th CUDA device (feature `tch`).
    Tch(Option<usize>),
}

impl FromStr for DeviceName {
    type Err = Error;

    fn from_str(s: &str) -> Result<Self> {
        let index = |rest: &str| {
            rest.parse::<usize>().map_err(|_| Error::Device(format!("{s:?}: {rest:?} is not a device index")))
        };
        Ok(match s {
            "auto" => Self::Auto,
            "cpu" => Self::Cpu,
            "cuda" => Self::Cuda(0),
            "vulkan" => Self::Vulkan(None),
            "wgpu" => Self::Wgpu(None),
            "tch" => Self::Tch(None),
            "tch-cuda" => Self::Tch(Some(0)),
            _ => match s.split_once(':') {
                Some(("cuda", n)) => Self::Cuda(index(n)?),
                Some(("vulkan", n)) => Self::Vulkan(Some(index(n)?)),
                Some(("wgpu", n)) => Self::Wgpu(Some(index(n)?)),
                Some(("tch-cuda", n)) => Self::Tch(Some(index(n)?)),
                _ => {
                    return Err(Error::Device(format!(
                        "unknown device {s:?}: auto, cpu, cuda, cuda:N, vulkan, vulkan:N, wgpu, wgpu:N, tch or \
                         tch-cuda:N"
                    )));
                }
            },
        })
    }
}

impl fmt::Display for DeviceName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Auto => write!(f, "auto"),
            Self::Cpu => write!(f, "cpu"),
            Self::Cuda(n) => write!(f, "cuda:{n}"),
            Self::Vulkan(None) => write!(f, "vulkan"),
            Self::Vulkan(Some(n)) => write!(f, "vulkan:{n}"),
            Self::Wgpu(None) => write!(f, "wgpu"),
            Self::Wgpu(Some(n)) => write!(f, "wgpu:{n}"),
            Self::Tch(None) => write!(f, "tch"),
            Self::Tch(Some(n)) => write!(f, "tch-cuda:{n}"),
        }
    }
}

/// A device this build can run on, as [`DeviceName::available`] lists it.
#[derive(Debug, Clone)]
pub struct Available {
    /// Its name for `--device`.
    pub name: DeviceName,
    /// What it is, as its driver names it (`NVIDIA H100 80GB HBM3`, `llvmpipe (LLVM 15.0.6, 256
    /// bits)`).
    pub description: String,
    /// Whether it is a GPU (a card on a bus), not the CPU or a software driver.
    pub gpu: bool,
}

impl DeviceName {
    /// A comma-separated list (`--devices cuda:0,cuda:1`), each device once.
    pub fn parse_list(list: &str) -> Result<Vec<Self>> {
        let names = list.split(',').map(|s| s.trim().parse()).collect::<Result<Vec<Self>>>()?;
        for (i, name) in names.iter().enumerate() {
            if names[..i].contains(name) {
                return Err(Error::Device(format!("{list:?} names {name} twice")));
            }
        }
        Ok(names)
    }

    /// The burn device, or why this build or this machine has none of that name.
    pub fn device(self) -> Result<Device> {
        match self {
            Self::Auto => Self::auto().device(),
            Self::Cpu => Ok(Device::flex()),
            #[cfg(feature = "cuda")]
            Self::Cuda(n) => self.nth(Device::enumerate(burn::tensor::DeviceType::Cuda).into_vec(), n, "CUDA device"),
            #[cfg(not(feature = "cuda"))]
            Self::Cuda(_) => Err(self.missing("cuda")),
            #[cfg(feature = "vulkan")]
            Self::Vulkan(n) => self.adapter(burn::tensor::DeviceType::Vulkan, n, "Vulkan adapter", Device::vulkan),
            #[cfg(not(feature = "vulkan"))]
            Self::Vulkan(_) => Err(self.missing("vulkan")),
            #[cfg(feature = "wgpu")]
            Self::Wgpu(n) => self.adapter(burn::tensor::DeviceType::Wgpu, n, "wgpu adapter", Device::wgpu),
            #[cfg(not(feature = "wgpu"))]
            Self::Wgpu(_) => Err(self.missing("wgpu")),
            #[cfg(feature = "tch")]
            #[allow(deprecated)] // burn 0.22 deprecates libtorch but still ships it
            Self::Tch(n) => Ok(n.map_or_else(Device::libtorch, Device::libtorch_cuda)),
            #[cfg(not(feature = "tch"))]
            Self::Tch(_) => Err(self.missing("tch")),
        }
    }

    /// What `auto` stands for on this machine: the first GPU of [`DeviceName::available`], else
    /// the CPU.
    pub fn auto() -> Self {
        Self::auto_of(&Self::available())
    }

    /// What `auto` stands for among `devices`: the first GPU, else the CPU.
    pub fn auto_of(devices: &[Available]) -> Self {
        devices.iter().find(|d| d.gpu).map_or(Self::Cpu, |d| d.name)
    }

    /// Every device this build can run on, on this machine: the CPU, then each CUDA device,
    /// each Vulkan adapter and each wgpu adapter the build has a backend for. Opens each
    /// device once to ask its name.
    pub fn available() -> Vec<Available> {
        #[allow(unused_mut)] // without GPU features only the CPU is listed
        let mut devices =
            vec![Available { name: Self::Cpu, description: "burn flex (pifpaf's CPU path)".into(), gpu: false }];
        #[cfg(feature = "cuda")]
        devices.extend(listed(burn::tensor::DeviceType::Cuda, Self::Cuda));
        #[cfg(feature = "vulkan")]
        devices.extend(listed(burn::tensor::DeviceType::Vulkan, |n| Self::Vulkan(Some(n))));
        #[cfg(feature = "wgpu")]
        devices.extend(listed(burn::tensor::DeviceType::Wgpu, |n| Self::Wgpu(Some(n))));
        devices
    }

    /// The error for a device the build lacks.
    #[allow(dead_code)] // unused when every backend is compiled in
    fn missing(self, feature: &str) -> Error {
        Error::Device(format!("device {self}: this pifpaf is built without the `{feature}` feature"))
    }

    /// The `n`-th of `devices`, or an error saying which there are.
    #[allow(dead_code)] // used by the GPU backends only
    fn nth(self, devices: Vec<Device>, n: usize, what: &str) -> Result<Device> {
        let count = devices.len();
        devices.into_iter().nth(n).ok_or_else(|| {
            Error::Device(match count {
                0 => format!("device {self}: this machine has no {what} (is its driver installed?)"),
                _ => format!("device {self}: no {what} number {n}: this machine has {count}, numbered from 0"),
            })
        })
    }

    /// The `n`-th adapter of `kind`, or without `n` the best one (`best` of the default kind: a
    /// GPU before a software driver), once the machine is known to have one.
    #[cfg(feature = "wgpu")]
    fn adapter(
        self,
        kind: burn::tensor::DeviceType,
        n: Option<usize>,
        what: &str,
        best: fn(burn::tensor::DeviceKind) -> Device,
    ) -> Result<Device> {
        let devices = Device::enumerate(kind).into_vec();
        match n {
            Some(n) => self.nth(devices, n, what),
            None => self.nth(devices, 0, what).map(|_| best(burn::tensor::DeviceKind::DefaultDevice)),
        }
    }

    /// Whether burn can all-reduce gradients across several such devices. In burn 0.22 only
    /// its CubeCL CUDA runtime implements collective operations; `flex`, wgpu (Vulkan) and
    /// libtorch do not (`burn-flex`'s `DistributedOps` has only the unimplemented defaults).
    pub fn has_collectives(self) -> bool {
        match self {
            Self::Cuda(_) => true,
            Self::Auto => matches!(Self::auto(), Self::Cuda(_)),
            Self::Cpu | Self::Vulkan(_) | Self::Wgpu(_) | Self::Tch(_) => false,
        }
    }
}

/// The devices of `kind`, named by their index in its list.
#[cfg(any(feature = "cuda", feature = "vulkan", feature = "wgpu"))]
fn listed(kind: burn::tensor::DeviceType, name: impl Fn(usize) -> DeviceName) -> Vec<Available> {
    Device::enumerate(kind)
        .into_vec()
        .into_iter()
        .enumerate()
        .map(|(n, device)| {
            let identity = device.identity();
            Available {
                name: name(n),
                gpu: identity.as_ref().is_some_and(|id| id.physical.is_some()),
                description: identity.map_or_else(|| format!("{device:?}"), |id| id.name),
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_parse_and_print_back() {
        for name in ["auto", "cpu", "cuda:0", "cuda:3", "vulkan", "vulkan:1", "wgpu", "wgpu:0", "tch", "tch-cuda:1"] {
            assert_eq!(name.parse::<DeviceName>().unwrap().to_string(), name);
        }
        assert_eq!("cuda".parse::<DeviceName>().unwrap(), DeviceName::Cuda(0));
        for bad in ["gpu", "cuda:", "cuda:x", "cuda:-1", "cpu:0", "vulkan:", "vulkan:a", "wgpu:-2", ""] {
            assert!(bad.parse::<DeviceName>().is_err(), "{bad}");
        }
    }

    #[test]
    fn lists_name_each_device_once() {
        assert_eq!(DeviceName::parse_list("cuda:0, cuda:1").unwrap(), [DeviceName::Cuda(0), DeviceName::Cuda(1)]);
        let twice = DeviceName::parse_list("cuda:1,cuda:1").unwrap_err().to_string();
        assert!(twice.contains("twice"), "{twice}");
    }

    #[test]
    fn the_cpu_is_always_there_and_has_no_collectives() {
        assert_eq!(DeviceName::Cpu.device().unwrap(), Device::flex());
        assert!(!DeviceName::Cpu.has_collectives());
        assert!(!DeviceName::Vulkan(None).has_collectives());
        assert!(DeviceName::Cuda(1).has_collectives());
        assert!(matches!(DeviceName::available()[0].name, DeviceName::Cpu));
        #[cfg(not(feature = "cuda"))]
        assert!(DeviceName::Cuda(0).device().unwrap_err().to_string().contains("`cuda` feature"));
        #[cfg(not(feature = "vulkan"))]
        assert_eq!(
            DeviceName::Vulkan(Some(2)).device().unwrap_err().to_string(),
            "device vulkan:2: this pifpaf is built without the `vulkan` feature"
        );
        #[cfg(not(feature = "wgpu"))]
        assert!(DeviceName::Wgpu(None).device().unwrap_err().to_string().contains("`wgpu` feature"));
    }

    /// `auto` is a GPU where the build and the machine have one, else the CPU; a build without
    /// GPU backends is always on the CPU.
    #[test]
    fn auto_is_a_gpu_or_the_cpu() {
        let available = DeviceName::available();
        let gpus: Vec<_> = available.iter().filter(|d| d.gpu).map(|d| d.name).collect();
        assert_eq!(DeviceName::auto_of(&available), gpus.first().copied().unwrap_or(DeviceName::Cpu));
        #[cfg(not(any(feature = "cuda", feature = "vulkan", feature = "wgpu")))]
        assert_eq!(DeviceName::Auto.device().unwrap(), Device::flex());
    }

    /// An adapter number past the machine's list is an error that says how many there are.
    #[cfg(feature = "vulkan")]
    #[test]
    fn a_missing_vulkan_adapter_is_an_error_naming_it() {
        let error = DeviceName::Vulkan(Some(99)).device().unwrap_err().to_string();
        assert!(error.starts_with("device vulkan:99: no Vulkan adapter number 99: this machine has"), "{error}");
    }
}
