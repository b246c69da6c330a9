//! The interceptor in front of `uavdc.v1.Env`: the token check of [`crate::auth`], with its
//! refusals counted in [`crate::metrics`].

use std::sync::Arc;

use tonic::{Request, Status};

use crate::auth::Tokens;
use crate::metrics::Metrics;

/// The interceptor in front of `uavdc.v1.Env`: lets every call through without tokens, checks
/// them with, and counts refusals by reason.
#[derive(Clone, Debug)]
pub struct Auth {
    /// The tokens (None: no authentication).
    pub tokens: Option<Arc<Tokens>>,
    /// Where refusals are counted.
    pub metrics: Arc<Metrics>,
}

impl tonic::service::Interceptor for Auth {
    fn call(&mut self, req: Request<()>) -> Result<Request<()>, Status> {
        match &self.tokens {
            None => Ok(req),
            Some(t) => match t.verify(&req) {
                Ok(()) => Ok(req),
                Err(r) => {
                    self.metrics.auth_failure(r.reason());
                    let s = r.status();
                    tracing::warn!(reason = s.message(), "call refused: authentication");
                    Err(s)
                }
            },
        }
    }
}
