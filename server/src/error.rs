//! The service's error type and its one conversion into a gRPC [`Status`].

use tonic::{Code, Status};
use uavdc_sim::{ConfigError, SimError};

/// Why a request was refused. Every variant names the offending field or resource.
#[derive(Debug, thiserror::Error)]
pub enum ServiceError {
    /// A malformed request: `INVALID_ARGUMENT`.
    #[error("{0}")]
    Invalid(String),
    /// An unknown or closed group: `NOT_FOUND`.
    #[error("group {0} does not exist (never created, closed, or reclaimed after being idle)")]
    NotFound(u64),
    /// The group's state does not allow the call: `FAILED_PRECONDITION`.
    #[error("{0}")]
    FailedPrecondition(String),
    /// A server limit would be exceeded: `RESOURCE_EXHAUSTED`.
    #[error("{0}")]
    Exhausted(String),
    /// The server is shutting down: `UNAVAILABLE`.
    #[error("the server is shutting down")]
    ShuttingDown,
    /// A bug: `INTERNAL`.
    #[error("internal error: {0}")]
    Internal(String),
}

impl ServiceError {
    /// An `INVALID_ARGUMENT` naming `field`.
    pub fn invalid(field: &str, message: impl std::fmt::Display) -> Self {
        Self::Invalid(format!("{field}: {message}"))
    }

    /// A `RESOURCE_EXHAUSTED` naming `field` and the flag that sets the limit.
    pub fn exhausted(field: &str, message: impl std::fmt::Display, flag: &str) -> Self {
        Self::Exhausted(format!("{field}: {message} (server limit {flag})"))
    }

    /// The gRPC status code of this error.
    pub fn code(&self) -> Code {
        match self {
            Self::Invalid(_) => Code::InvalidArgument,
            Self::NotFound(_) => Code::NotFound,
            Self::FailedPrecondition(_) => Code::FailedPrecondition,
            Self::Exhausted(_) => Code::ResourceExhausted,
            Self::ShuttingDown => Code::Unavailable,
            Self::Internal(_) => Code::Internal,
        }
    }
}

impl From<ServiceError> for Status {
    fn from(e: ServiceError) -> Self {
        Status::new(e.code(), e.to_string())
    }
}

impl From<SimError> for ServiceError {
    fn from(e: SimError) -> Self {
        match e {
            SimError::InvalidArgument { field, message } => Self::invalid(&field, message),
            SimError::FailedPrecondition(m) => Self::FailedPrecondition(m),
        }
    }
}

/// Scenario errors: field paths are prefixed with `scenario.` to match the request.
impl From<ConfigError> for ServiceError {
    fn from(e: ConfigError) -> Self {
        match e {
            ConfigError::Parse(m) => Self::invalid("scenario", m),
            ConfigError::Invalid(errs) => Self::Invalid(
                errs.iter()
                    .map(|f| format!("scenario.{}: {}", f.field, f.message))
                    .collect::<Vec<_>>()
                    .join("; "),
            ),
        }
    }
}
