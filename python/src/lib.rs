//! The native module `probrl._native` of the `probrl` Python package: thin bindings
//! over the Rust crates; the Python modules in `python/probrl` give them their
//! NumPy, PyTorch and Gymnasium faces.

use pyo3::prelude::*;

mod envs;
mod estimators;
#[cfg(feature = "mujoco")]
mod mujoco_library;
mod policy;
mod run;

/// The native module.
#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    estimators::register(m)?;
    envs::register(m)?;
    run::register(m)?;
    policy::register(m)?;
    #[cfg(feature = "mujoco")]
    {
        probrl_envs::mujoco::set_library_loader(mujoco_library::load);
        m.add_function(wrap_pyfunction!(set_mujoco_package, m)?)?;
    }
    Ok(())
}

/// Tells the native module which `mujoco` package is installed (its version and
/// directory, `None` where there is none); MuJoCo itself loads on the first MuJoCo task.
#[cfg(feature = "mujoco")]
#[pyfunction]
#[pyo3(signature = (version, directory))]
fn set_mujoco_package(version: Option<String>, directory: Option<std::path::PathBuf>) {
    mujoco_library::set_candidate(version, directory);
}
