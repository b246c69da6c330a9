//! Typed errors of the simulation core. Every variant names the offending field or lane, so the
//! service can turn it into a precise gRPC status in one place.

use std::fmt;

/// One invalid configuration field.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FieldError {
    /// Dotted path of the field, e.g. `propulsion.tip_speed` or `map.nodes[3]`.
    pub field: String,
    /// What is wrong with it, including the value received.
    pub message: String,
}

impl fmt::Display for FieldError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.field, self.message)
    }
}

/// A scenario that cannot be parsed or built.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum ConfigError {
    /// The text is not a valid scenario file.
    #[error("cannot parse scenario: {0}")]
    Parse(String),
    /// One or more fields hold invalid values.
    #[error("invalid scenario: {}", join(.0))]
    Invalid(Vec<FieldError>),
}

fn join(errs: &[FieldError]) -> String {
    errs.iter()
        .map(ToString::to_string)
        .collect::<Vec<_>>()
        .join("; ")
}

impl ConfigError {
    /// A single-field error.
    pub fn field(field: impl Into<String>, message: impl Into<String>) -> Self {
        Self::Invalid(vec![FieldError {
            field: field.into(),
            message: message.into(),
        }])
    }
}

/// A request to an environment that cannot be carried out. Nothing was changed.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum SimError {
    /// A malformed argument; `field` names it.
    #[error("{field}: {message}")]
    InvalidArgument {
        /// The argument's name, e.g. `actions[7]`.
        field: String,
        /// What is wrong with it.
        message: String,
    },
    /// The environment is not in a state that allows the call.
    #[error("{0}")]
    FailedPrecondition(String),
}

impl SimError {
    pub(crate) fn invalid(field: impl Into<String>, message: impl Into<String>) -> Self {
        Self::InvalidArgument {
            field: field.into(),
            message: message.into(),
        }
    }
}
