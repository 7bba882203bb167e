//! Errors as values: every failure names the argument or parameter at fault.

use std::fmt;

/// An argument given by the caller is not usable (empty, NaN, wrong lengths); `field` names it.
#[derive(Debug, Clone, PartialEq)]
pub struct CoreError {
    pub field: String,
    pub msg: String,
}

impl CoreError {
    pub fn input(field: impl Into<String>, msg: impl fmt::Display) -> Self {
        CoreError {
            field: field.into(),
            msg: msg.to_string(),
        }
    }
}

impl fmt::Display for CoreError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "field '{}': {}", self.field, self.msg)
    }
}

impl std::error::Error for CoreError {}

pub type Result<T> = std::result::Result<T, CoreError>;

/// A parameter that must be a finite number > 0.
pub fn positive(value: f64, field: &str) -> Result<()> {
    if value > 0.0 && value.is_finite() {
        Ok(())
    } else {
        Err(CoreError::input(field, "must be a finite number > 0"))
    }
}
