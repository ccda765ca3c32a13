//! Where a policy runs: `--device cpu|cuda[:N]` of `pact train`, `pact eval`, `pact policy`
//! and the session's `[policy]` section. The CPU computes through the hand-written f32
//! kernels, every other device through candle's ops ([`crate::policy::kernels`]).

use std::fmt;
use std::str::FromStr;

use candle_core::{DType, Device};

use super::kernels::Kernels;
use super::PolicyError;

/// A device to run a policy on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PolicyDevice {
    /// The CPU, with the fast kernels.
    #[default]
    Cpu,
    /// The CPU through candle's ops instead of the hand-written kernels: the path the other
    /// devices take, where it can be compared with the fast one (tests). Not a `--device`.
    CpuCandle,
    /// CUDA GPU `N` (needs a build with `--features cuda`).
    Cuda(usize),
}

impl PolicyDevice {
    /// The candle device and the kernels for f32 models on it; an error that names the fix
    /// when this build or this machine cannot run it.
    pub(crate) fn open(self) -> Result<(Device, Kernels), PolicyError> {
        let device = self.device()?;
        let kernels = match self {
            PolicyDevice::CpuCandle => Kernels::Candle,
            _ => Kernels::select(&device, DType::F32),
        };
        Ok((device, kernels))
    }

    /// The candle device.
    pub fn device(self) -> Result<Device, PolicyError> {
        match self {
            PolicyDevice::Cpu | PolicyDevice::CpuCandle => Ok(Device::Cpu),
            PolicyDevice::Cuda(n) => {
                if !candle_core::utils::cuda_is_available() {
                    return Err(PolicyError::Device(format!(
                        "--device {self}: this pact was built without CUDA; rebuild with \
                         `cargo build --release --features cuda` (needs the CUDA toolkit) or \
                         use --device cpu"
                    )));
                }
                Device::new_cuda(n).map_err(|e| {
                    PolicyError::Device(format!(
                        "--device {self}: no usable CUDA GPU {n} ({e}); use --device cpu"
                    ))
                })
            }
        }
    }
}

impl fmt::Display for PolicyDevice {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            PolicyDevice::Cpu => write!(f, "cpu"),
            PolicyDevice::CpuCandle => write!(f, "cpu-candle"),
            PolicyDevice::Cuda(0) => write!(f, "cuda"),
            PolicyDevice::Cuda(n) => write!(f, "cuda:{n}"),
        }
    }
}

impl FromStr for PolicyDevice {
    type Err = String;

    /// `cpu`, `cuda` (GPU 0) or `cuda:N`.
    fn from_str(s: &str) -> Result<PolicyDevice, String> {
        let bad = || format!("unknown device '{s}': expected cpu, cuda or cuda:N");
        match s.trim() {
            "cpu" => Ok(PolicyDevice::Cpu),
            "cuda" => Ok(PolicyDevice::Cuda(0)),
            t => match t.strip_prefix("cuda:") {
                Some(n) => n.parse().map(PolicyDevice::Cuda).map_err(|_| bad()),
                None => Err(bad()),
            },
        }
    }
}

/// As its `--device` text (`[policy] device = "cuda:1"`).
impl serde::Serialize for PolicyDevice {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&self.to_string())
    }
}

impl<'de> serde::Deserialize<'de> for PolicyDevice {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<PolicyDevice, D::Error> {
        let text = String::deserialize(d)?;
        text.parse().map_err(serde::de::Error::custom)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn devices_parse_print_and_round_trip() {
        for (text, dev) in [
            ("cpu", PolicyDevice::Cpu),
            ("cuda", PolicyDevice::Cuda(0)),
            ("cuda:1", PolicyDevice::Cuda(1)),
        ] {
            assert_eq!(text.parse::<PolicyDevice>(), Ok(dev));
            assert_eq!(dev.to_string().parse::<PolicyDevice>(), Ok(dev));
        }
        for bad in ["gpu", "cuda:", "cuda:x", "cuda:-1", "CPU cuda", ""] {
            let err = bad.parse::<PolicyDevice>().unwrap_err();
            assert!(err.contains("expected cpu, cuda or cuda:N"), "{bad}: {err}");
        }
    }

    #[test]
    fn the_cpu_takes_the_fast_kernels_and_cuda_without_the_feature_fails_in_one_line() {
        assert_eq!(PolicyDevice::Cpu.open().unwrap().1, Kernels::Cpu);
        assert_eq!(PolicyDevice::CpuCandle.open().unwrap().1, Kernels::Candle);
        if !candle_core::utils::cuda_is_available() {
            let err = PolicyDevice::Cuda(0).open().unwrap_err().to_string();
            assert!(
                err.starts_with("--device cuda: this pact was built without CUDA"),
                "{err}"
            );
            assert!(
                err.contains("--features cuda") && !err.contains('\n'),
                "{err}"
            );
        }
    }
}
