//! The package's exceptions, and the one way Rust errors become them.

use pyo3::PyErr;
use pyo3::create_exception;
use pyo3::exceptions::PyException;

create_exception!(
    kspace,
    KspaceError,
    PyException,
    "An error from kspace: its message is the Rust library's."
);
create_exception!(
    kspace,
    NoPathError,
    KspaceError,
    "The planner proved there is no collision-free path; `reason` says why."
);
create_exception!(
    kspace,
    RobotError,
    KspaceError,
    "The robot or camera failed, or broke the protocol; the robot was stopped."
);

/// Any Rust error as a [`KspaceError`] with its full message (sources
/// included, as the CLI prints them).
pub fn err(e: impl std::fmt::Display) -> PyErr {
    KspaceError::new_err(e.to_string())
}

/// A Python `ValueError` with `message`.
pub fn value_error(message: impl Into<String>) -> PyErr {
    pyo3::exceptions::PyValueError::new_err(message.into())
}
