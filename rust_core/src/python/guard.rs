//! Every binding runs inside the panic guard: a panic is a RuntimeError naming the call.

use pyo3::exceptions::PyRuntimeError;
use pyo3::PyResult;

/// Runs a binding's body under `crate::panic_guard::catch`.
pub(super) fn guarded<T>(name: &str, body: impl FnOnce() -> PyResult<T>) -> PyResult<T> {
    crate::panic_guard::catch(name, body).unwrap_or_else(|msg| Err(PyRuntimeError::new_err(msg)))
}
