//! Where a network runs: the device names of `--device` and `--devices` (openpifpaf picks CUDA
//! when PyTorch sees it and the CPU otherwise; here the backends compiled in decide), and
//! which of burn's backends can take part in data-parallel training.

use std::fmt;
use std::str::FromStr;

use burn::tensor::Device;

use crate::{Error, Result};

/// A device by name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum DeviceName {
    /// `auto`: burn's default, CUDA when the `cuda` feature is compiled in, else the CPU
    /// (`BURN_DEVICE` overrides it, as burn documents).
    Auto,
    /// `cpu`: burn's pure-Rust `flex` backend.
    Cpu,
    /// `cuda` or `cuda:N`: the N-th CUDA device through CubeCL (feature `cuda`).
    Cuda(usize),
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
            "tch" => Self::Tch(None),
            "tch-cuda" => Self::Tch(Some(0)),
            _ => match s.split_once(':') {
                Some(("cuda", n)) => Self::Cuda(index(n)?),
                Some(("tch-cuda", n)) => Self::Tch(Some(index(n)?)),
                _ => {
                    return Err(Error::Device(format!(
                        "unknown device {s:?}: auto, cpu, cuda, cuda:N, tch or tch-cuda:N"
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
            Self::Tch(None) => write!(f, "tch"),
            Self::Tch(Some(n)) => write!(f, "tch-cuda:{n}"),
        }
    }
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

    /// The burn device, or why this build has none of that name.
    pub fn device(self) -> Result<Device> {
        let missing = |feature: &str| {
            Error::Device(format!("device {self}: this pifpaf is built without the `{feature}` feature"))
        };
        match self {
            Self::Auto => Ok(Device::default()),
            Self::Cpu => Ok(Device::flex()),
            #[cfg(feature = "cuda")]
            Self::Cuda(n) => Ok(Device::cuda(n)),
            #[cfg(not(feature = "cuda"))]
            Self::Cuda(_) => Err(missing("cuda")),
            #[cfg(feature = "tch")]
            #[allow(deprecated)] // burn 0.22 deprecates libtorch but still ships it
            Self::Tch(n) => Ok(n.map_or_else(Device::libtorch, Device::libtorch_cuda)),
            #[cfg(not(feature = "tch"))]
            Self::Tch(_) => Err(missing("tch")),
        }
    }

    /// Whether burn can all-reduce gradients across several such devices. In burn 0.22 only
    /// its CubeCL CUDA runtime implements collective operations; `flex` and libtorch do not
    /// (`burn-flex`'s `DistributedOps` has only the unimplemented defaults).
    pub fn has_collectives(self) -> bool {
        match self {
            Self::Cuda(_) => true,
            Self::Auto => cfg!(feature = "cuda"),
            Self::Cpu | Self::Tch(_) => false,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_parse_and_print_back() {
        for name in ["auto", "cpu", "cuda:0", "cuda:3", "tch", "tch-cuda:1"] {
            assert_eq!(name.parse::<DeviceName>().unwrap().to_string(), name);
        }
        assert_eq!("cuda".parse::<DeviceName>().unwrap(), DeviceName::Cuda(0));
        for bad in ["gpu", "cuda:", "cuda:x", "cuda:-1", "cpu:0", ""] {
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
        assert!(DeviceName::Cuda(1).has_collectives());
        #[cfg(not(feature = "cuda"))]
        assert!(DeviceName::Cuda(0).device().unwrap_err().to_string().contains("`cuda` feature"));
    }
}
