//! `kspace` for Python: the extension module `kspace._native`, which the
//! pure-Python package `kspace` (in `python/kspace`) re-exports.
//!
//! What it covers: datasets (load, info, export, collect from a robot and
//! camera written in Python), keypoint detectors for cameras that give
//! pictures, the learned distance (train, load), roadmaps
//! (build, load, save), planning (typed results, states as NumPy arrays),
//! servoing a Python robot behind the Rust safety layer, and the simulated
//! Panda. Errors arrive as Python exceptions carrying the Rust message;
//! long calls release the GIL, report progress and stop on Ctrl-C.

// PyO3's macros expand to `unsafe` blocks (the CPython C API); this
// crate's own code has none.
#![allow(unsafe_code)]

use pyo3::prelude::*;

mod array;
mod data;
mod errors;
mod plan;
mod rig;
mod run;
mod sim;
mod vision;

/// The extension module.
#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("KspaceError", py.get_type::<errors::KspaceError>())?;
    m.add("NoPathError", py.get_type::<errors::NoPathError>())?;
    m.add("RobotError", py.get_type::<errors::RobotError>())?;
    m.add_class::<data::Dataset>()?;
    m.add_class::<data::Model>()?;
    m.add_class::<plan::Scene>()?;
    m.add_class::<plan::Roadmap>()?;
    m.add_class::<plan::Plan>()?;
    m.add_class::<run::RunResult>()?;
    m.add_class::<sim::Panda>()?;
    m.add_class::<sim::SoftArm>()?;
    m.add_class::<vision::Detector>()?;
    m.add_function(wrap_pyfunction!(data::collect, m)?)?;
    m.add_function(wrap_pyfunction!(data::train, m)?)?;
    m.add_function(wrap_pyfunction!(run::run, m)?)?;
    Ok(())
}
