//! Errors as values: every failure names the file and, where there is one, the field.

use std::fmt;

#[derive(Debug, Clone, PartialEq)]
pub enum ErrorKind {
    /// The file is not there.
    Missing,
    /// The file exists but could not be read or written.
    Io,
    /// The file was read but its content is wrong (truncated, malformed, wrong shape).
    Format,
    /// Arguments given by the caller are not usable (empty, NaN, wrong lengths).
    Input,
}

#[derive(Debug, Clone, PartialEq)]
pub struct CoreError {
    pub kind: ErrorKind,
    pub file: Option<String>,
    pub field: Option<String>,
    pub msg: String,
}

impl CoreError {
    pub fn missing(file: impl Into<String>) -> Self {
        CoreError {
            kind: ErrorKind::Missing,
            file: Some(file.into()),
            field: None,
            msg: "file not found".into(),
        }
    }
    pub fn io(file: impl Into<String>, msg: impl fmt::Display) -> Self {
        CoreError {
            kind: ErrorKind::Io,
            file: Some(file.into()),
            field: None,
            msg: msg.to_string(),
        }
    }
    pub fn format(
        file: impl Into<String>,
        field: impl Into<String>,
        msg: impl fmt::Display,
    ) -> Self {
        let field = field.into();
        CoreError {
            kind: ErrorKind::Format,
            file: Some(file.into()),
            field: if field.is_empty() { None } else { Some(field) },
            msg: msg.to_string(),
        }
    }
    pub fn input(field: impl Into<String>, msg: impl fmt::Display) -> Self {
        CoreError {
            kind: ErrorKind::Input,
            file: None,
            field: Some(field.into()),
            msg: msg.to_string(),
        }
    }
}

impl fmt::Display for CoreError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if let Some(file) = &self.file {
            write!(f, "{file}: ")?;
        }
        if let Some(field) = &self.field {
            write!(f, "field '{field}': ")?;
        }
        write!(f, "{}", self.msg)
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
