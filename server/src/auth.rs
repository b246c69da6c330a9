//! Token authentication of `uavdc.v1.Env` (`--auth-token-file`): every call, unary or the
//! `Session` stream, carries `authorization: Bearer <token>` with one of the tokens in the file
//! (one a line; blank lines and `#` comments skipped), compared in constant time. A missing or
//! wrong token gets `UNAUTHENTICATED` saying which, never the token. `grpc.health.v1` and
//! reflection stay open, so probes work without one. The file is read again on
//! [`Tokens::reload`] (the binary calls it on SIGHUP); calls already open, streams included, keep
//! going.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use parking_lot::RwLock;
use subtle::ConstantTimeEq;
use tonic::{Request, Status};

/// The accepted tokens and the file they come from.
pub struct Tokens {
    path: PathBuf,
    tokens: RwLock<Vec<Vec<u8>>>,
}

impl std::fmt::Debug for Tokens {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        // Never the tokens themselves.
        f.debug_struct("Tokens")
            .field("path", &self.path)
            .field("count", &self.tokens.read().len())
            .finish()
    }
}

impl PartialEq for Tokens {
    fn eq(&self, other: &Self) -> bool {
        self.path == other.path
    }
}

pub use uavdc_proto::auth::{is_header_safe, token_lines};

fn read(path: &Path) -> Result<Vec<Vec<u8>>, String> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| format!("--auth-token-file {}: {e}", path.display()))?;
    let tokens: Vec<Vec<u8>> = token_lines(&text).map(|l| l.as_bytes().to_vec()).collect();
    if tokens.is_empty() {
        return Err(format!(
            "--auth-token-file {}: holds no token (one a line)",
            path.display()
        ));
    }
    if let Some(bad) = tokens.iter().position(|t| !is_header_safe(t)) {
        return Err(format!(
            "--auth-token-file {}: token {} has a character a header cannot carry (printable ASCII without spaces only)",
            path.display(),
            bad + 1
        ));
    }
    Ok(tokens)
}

impl Tokens {
    /// Reads the tokens of `path`.
    pub fn load(path: &Path) -> Result<Arc<Self>, String> {
        Ok(Arc::new(Self {
            path: path.to_path_buf(),
            tokens: RwLock::new(read(path)?),
        }))
    }

    /// Reads the file again; on an error the tokens in use stay. Returns how many there are now.
    pub fn reload(&self) -> Result<usize, String> {
        let fresh = read(&self.path)?;
        let n = fresh.len();
        *self.tokens.write() = fresh;
        Ok(n)
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Whether `token` is one of them (constant time in the token's bytes).
    fn accepts(&self, token: &[u8]) -> bool {
        let mut ok = subtle::Choice::from(0);
        for t in self.tokens.read().iter() {
            ok |= t.as_slice().ct_eq(token);
        }
        ok.into()
    }

    /// Checks a request's `authorization` metadata.
    pub fn check<T>(&self, req: &Request<T>) -> Result<(), Status> {
        self.verify(req).map_err(Refusal::status)
    }

    /// Checks a request's `authorization` metadata, saying why it is refused.
    pub fn verify<T>(&self, req: &Request<T>) -> Result<(), Refusal> {
        let Some(value) = req.metadata().get("authorization") else {
            return Err(Refusal::Missing);
        };
        let token = value
            .as_bytes()
            .strip_prefix(b"Bearer ")
            .ok_or(Refusal::Malformed)?;
        if self.accepts(token) {
            Ok(())
        } else {
            Err(Refusal::Wrong)
        }
    }
}

/// Why the token check refused a call.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Refusal {
    /// No `authorization` metadata.
    Missing,
    /// `authorization` is not `Bearer <token>`.
    Malformed,
    /// A token that is not in the file.
    Wrong,
}

impl Refusal {
    /// Every reason.
    pub const ALL: [Self; 3] = [Self::Missing, Self::Malformed, Self::Wrong];

    /// The `reason` label of `uavdc_auth_failures_total`: `missing`, `malformed`, `wrong`.
    pub fn reason(self) -> &'static str {
        match self {
            Self::Missing => "missing",
            Self::Malformed => "malformed",
            Self::Wrong => "wrong",
        }
    }

    /// The `UNAUTHENTICATED` status the client gets, saying which (never the token).
    pub fn status(self) -> Status {
        Status::unauthenticated(match self {
            Self::Missing => {
                "missing token: this server needs `authorization: Bearer <token>` on every uavdc.v1.Env call"
            }
            Self::Malformed => {
                "authorization: expected `Bearer <token>` (the scheme Bearer, a space, the token)"
            }
            Self::Wrong => "wrong token: not one this server accepts",
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn file(text: &str) -> PathBuf {
        let p = std::env::temp_dir().join(format!(
            "uavdc-tokens-{}-{}",
            std::process::id(),
            text.len()
        ));
        std::fs::write(&p, text).unwrap();
        p
    }

    fn with(v: Option<&str>) -> Request<()> {
        let mut r = Request::new(());
        if let Some(v) = v {
            r.metadata_mut().insert("authorization", v.parse().unwrap());
        }
        r
    }

    #[test]
    fn tokens_are_checked_and_errors_say_which_never_the_token() {
        let p = file("# comment\n\nalpha\n  beta-2  \n");
        let t = Tokens::load(&p).unwrap();
        assert!(t.check(&with(Some("Bearer alpha"))).is_ok());
        assert!(t.check(&with(Some("Bearer beta-2"))).is_ok());
        let missing = t.check(&with(None)).unwrap_err();
        assert_eq!(missing.code(), tonic::Code::Unauthenticated);
        assert!(missing.message().contains("missing token"));
        let wrong = t.check(&with(Some("Bearer alph"))).unwrap_err();
        assert!(wrong.message().contains("wrong token") && !wrong.message().contains("alph"));
        let scheme = t.check(&with(Some("Basic alpha"))).unwrap_err();
        assert!(scheme.message().contains("Bearer"));
        // The reasons the metrics count.
        assert_eq!(t.verify(&with(None)), Err(Refusal::Missing));
        assert_eq!(
            t.verify(&with(Some("Basic alpha"))),
            Err(Refusal::Malformed)
        );
        assert_eq!(t.verify(&with(Some("Bearer alph"))), Err(Refusal::Wrong));
        assert_eq!(t.verify(&with(Some("Bearer alpha"))), Ok(()));
        assert!(!format!("{t:?}").contains("alpha"));
        // Reload swaps them; a bad file keeps the old ones.
        std::fs::write(&p, "gamma\n").unwrap();
        assert_eq!(t.reload().unwrap(), 1);
        assert!(t.check(&with(Some("Bearer alpha"))).is_err());
        assert!(t.check(&with(Some("Bearer gamma"))).is_ok());
        std::fs::write(&p, "# nothing\n").unwrap();
        assert!(t.reload().unwrap_err().contains("holds no token"));
        assert!(t.check(&with(Some("Bearer gamma"))).is_ok());
        std::fs::remove_file(&p).unwrap();
        assert!(Tokens::load(&p).unwrap_err().contains("--auth-token-file"));
    }
}
