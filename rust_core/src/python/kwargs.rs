//! Keyword parameters: every key must be known, so a typo is an error rather than a silent default.

use super::convert::err;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::collections::HashSet;

pub(super) struct Kw<'a, 'py> {
    d: Option<&'a Bound<'py, PyDict>>,
    used: HashSet<String>,
}

impl<'a, 'py> Kw<'a, 'py> {
    pub(super) fn new(d: Option<&'a Bound<'py, PyDict>>) -> Self {
        Kw {
            d,
            used: HashSet::new(),
        }
    }
    pub(super) fn get(&mut self, key: &str) -> PyResult<Option<Bound<'py, PyAny>>> {
        self.used.insert(key.to_string());
        match self.d {
            Some(d) => Ok(d.get_item(key)?.filter(|v| !v.is_none())),
            None => Ok(None),
        }
    }
    /// The value under `key` as a `T`, or `default` when absent; a wrong type names the key.
    pub(super) fn value<T>(&mut self, key: &str, default: T, expected: &str) -> PyResult<T>
    where
        T: for<'b> FromPyObject<'b, 'py>,
    {
        match self.get(key)? {
            Some(v) => v
                .extract::<T>()
                .map_err(|_| err(format!("{key}: expected {expected}"))),
            None => Ok(default),
        }
    }
    /// An optional number: absent = `default`, None = None (unlike the other getters, where None
    /// stands for absent).
    pub(super) fn optional_f64(
        &mut self,
        key: &str,
        default: Option<f64>,
    ) -> PyResult<Option<f64>> {
        self.used.insert(key.to_string());
        let Some(d) = self.d else {
            return Ok(default);
        };
        match d.get_item(key)? {
            None => Ok(default),
            Some(v) if v.is_none() => Ok(None),
            Some(v) => v
                .extract::<f64>()
                .map(Some)
                .map_err(|_| err(format!("{key}: expected a number or None"))),
        }
    }
    pub(super) fn f64(&mut self, key: &str, default: f64) -> PyResult<f64> {
        self.value(key, default, "a number")
    }
    pub(super) fn usize(&mut self, key: &str, default: usize) -> PyResult<usize> {
        self.value(key, default, "an integer >= 0")
    }
    pub(super) fn u64(&mut self, key: &str, default: u64) -> PyResult<u64> {
        self.value(key, default, "an integer >= 0")
    }
    pub(super) fn bool(&mut self, key: &str, default: bool) -> PyResult<bool> {
        self.value(key, default, "true or false")
    }
    pub(super) fn string(&mut self, key: &str) -> PyResult<Option<String>> {
        match self.get(key)? {
            Some(v) => Ok(Some(
                v.extract::<String>()
                    .map_err(|_| err(format!("{key}: expected a string")))?,
            )),
            None => Ok(None),
        }
    }
    pub(super) fn finish(self) -> PyResult<()> {
        if let Some(d) = self.d {
            for k in d.keys() {
                let k: String = k.extract()?;
                if !self.used.contains(&k) {
                    return Err(err(format!("unknown parameter '{k}'")));
                }
            }
        }
        Ok(())
    }
}
