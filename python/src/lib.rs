//! The native module `probrl._native` of the `probrl` Python package: thin bindings
//! over the Rust crates; the Python modules in `python/probrl` give them their
//! NumPy, PyTorch and Gymnasium faces.

use pyo3::prelude::*;

mod envs;
mod estimators;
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
    Ok(())
}
