//! Choosing where tensors live.
//!
//! `cpu` (Burn's pure-Rust flex backend) is always available; `cuda` and `wgpu` need
//! the cargo features of the same names. Every device returned here records autodiff.

use burn::tensor::Device;

use crate::error::NnError;

/// The default device: the flex CPU backend with autodiff.
pub fn default_device() -> Device {
    Device::flex().autodiff()
}

/// A device by name: `cpu`, `cuda` (index 0) or `wgpu`.
pub fn device_from_name(name: &str) -> Result<Device, NnError> {
    match name {
        "cpu" | "flex" => Ok(default_device()),
        #[cfg(feature = "cuda")]
        "cuda" => Ok(Device::cuda(0).autodiff()),
        #[cfg(feature = "wgpu")]
        "wgpu" => Ok(Device::wgpu(Default::default()).autodiff()),
        "cuda" | "wgpu" => Err(NnError::Device(
            name.to_string(),
            format!("rebuild with `--features {name}`"),
        )),
        other => Err(NnError::Device(
            other.to_string(),
            "known devices: cpu, cuda, wgpu".into(),
        )),
    }
}
