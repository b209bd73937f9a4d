//! Refusals and replies of the parameter store.

use super::ParamType;

/// Reply for one parameter of a set request (rcl_interfaces/SetParametersResult).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SetResult {
    pub successful: bool,
    pub reason: String,
}

impl SetResult {
    pub fn ok() -> Self {
        SetResult { successful: true, reason: String::new() }
    }
    pub fn refused(reason: impl Into<String>) -> Self {
        SetResult { successful: false, reason: reason.into() }
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ParamError {
    #[error("parameter '{0}' cannot be set because it was not declared")]
    Undeclared(String),
    #[error(
        "Wrong parameter type, parameter {{{name}}} is of type {{{expected}}}, setting it to \
         {{{got}}} is not allowed."
    )]
    WrongType { name: String, expected: ParamType, got: ParamType },
    #[error("parameter '{name}' is {value}, outside its range {range}")]
    OutOfRange { name: String, value: String, range: String },
    #[error("parameter '{name}' refused: {detail}")]
    Invalid { name: String, detail: String },
    #[error("parameter '{name}' must be one of {choices:?}, got '{value}'")]
    NotAChoice { name: String, value: String, choices: Vec<String> },
    #[error("parameter '{0}' cannot be set because it is read-only")]
    ReadOnly(String),
    #[error("parameter '{0}' cannot be undeclared (set to not set): its type is static")]
    Undeclare(String),
    #[error("invalid {what}: {detail}")]
    Syntax { what: String, detail: String },
    #[error("cannot read parameter file {path}: {detail}")]
    File { path: String, detail: String },
}

/// Where a change comes from: start-up overrides may set read-only parameters and give an
/// integer for a double; run-time changes may not.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Origin {
    Startup,
    Runtime,
}
