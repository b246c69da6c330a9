//! An `env-server` binary started as a child process on a free port, as the Python client's
//! `uavdc.LocalServer` starts one: for benchmarks, tests and scripts that want a server of their
//! own in another process (the `embedded` feature runs one inside this process instead).

use std::io::{self, BufRead, BufReader};
use std::path::Path;
use std::process::{Child, ChildStdout, Command, Stdio};

/// What `env-server` prints as its first line, before the address it listens on.
pub const LISTENING: &str = "env-server listening on ";

/// A running `env-server` child process, killed (and reaped) when dropped.
#[derive(Debug)]
pub struct ServerProcess {
    child: Child,
    stdout: BufReader<ChildStdout>,
    addr: String,
}

impl ServerProcess {
    /// Starts `binary --addr 127.0.0.1:0 ARGS` (its logs on this process's stderr) and waits for
    /// the address it listens on.
    pub fn local(binary: &Path, args: &[&str]) -> io::Result<Self> {
        let mut cmd = Command::new(binary);
        cmd.args(["--addr", "127.0.0.1:0"]).args(args);
        Self::start(cmd)
    }

    /// Starts `cmd` (an `env-server` with its arguments, environment and stderr as the caller set
    /// them; its stdout is taken here) and reads its first line, the address it listens on. An
    /// error names the binary: it could not start, it exited before listening, or its first line
    /// was something else.
    pub fn start(mut cmd: Command) -> io::Result<Self> {
        let program = cmd.get_program().to_string_lossy().into_owned();
        let mut child = cmd
            .stdout(Stdio::piped())
            .spawn()
            .map_err(|e| io::Error::new(e.kind(), format!("cannot start {program}: {e}")))?;
        let Some(stdout) = child.stdout.take() else {
            unreachable!("stdout was set to a pipe")
        };
        let mut server = Self {
            child,
            stdout: BufReader::new(stdout),
            addr: String::new(),
        };
        let line = server.read_line()?;
        let Some(addr) = line.strip_prefix(LISTENING) else {
            let what = if line.is_empty() {
                let status = server.child.wait()?;
                format!("exited ({status}) before listening")
            } else {
                format!("printed {line:?} where it prints {LISTENING:?}ADDR")
            };
            return Err(io::Error::new(
                io::ErrorKind::InvalidData,
                format!("{program} {what}"),
            ));
        };
        server.addr = addr.to_owned();
        Ok(server)
    }

    /// The address it listens on, `host:port`.
    pub fn addr(&self) -> &str {
        &self.addr
    }

    /// Its port.
    pub fn port(&self) -> u16 {
        self.addr
            .rsplit_once(':')
            .and_then(|(_, p)| p.parse().ok())
            .unwrap_or(0)
    }

    /// Its gRPC URL over plain HTTP/2, `http://host:port` (a server started with TLS is
    /// `https://` at the same address).
    pub fn url(&self) -> String {
        format!("http://{}", self.addr)
    }

    /// The next line it prints on stdout, without its line end (empty once stdout is closed), such
    /// as the metrics line of a server started with `--metrics-addr`.
    pub fn read_line(&mut self) -> io::Result<String> {
        let mut line = String::new();
        self.stdout.read_line(&mut line)?;
        Ok(line.trim_end().to_owned())
    }

    /// The child process (to kill it, or to wait for it).
    pub fn child_mut(&mut self) -> &mut Child {
        &mut self.child
    }
}

impl Drop for ServerProcess {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_binary_that_does_not_listen_is_named_with_what_it_did() {
        let e = ServerProcess::local(Path::new("/nonexistent/env-server"), &[]).unwrap_err();
        assert!(
            e.to_string()
                .contains("cannot start /nonexistent/env-server"),
            "{e}"
        );
        let mut quiet = Command::new("sh");
        quiet.args(["-c", "exit 3"]);
        let e = ServerProcess::start(quiet).unwrap_err();
        assert!(
            e.to_string()
                .contains("sh exited (exit status: 3) before listening"),
            "{e}"
        );
        let mut other = Command::new("sh");
        other.args(["-c", "echo hello; sleep 5"]);
        let e = ServerProcess::start(other).unwrap_err();
        assert!(e.to_string().contains("sh printed \"hello\""), "{e}");
    }

    #[test]
    fn the_address_line_gives_the_url_and_later_lines_stay_readable() {
        let mut fake = Command::new("sh");
        fake.args([
            "-c",
            "echo 'env-server listening on 127.0.0.1:4567'; echo 'env-server metrics on http://127.0.0.1:9/metrics'; sleep 5",
        ]);
        let mut s = ServerProcess::start(fake).unwrap();
        assert_eq!((s.addr(), s.port()), ("127.0.0.1:4567", 4567));
        assert_eq!(s.url(), "http://127.0.0.1:4567");
        assert_eq!(
            s.read_line().unwrap(),
            "env-server metrics on http://127.0.0.1:9/metrics"
        );
        let pid = s.child_mut().id();
        drop(s);
        // Dropped, the child is gone (killed and reaped).
        assert!(!Path::new(&format!("/proc/{pid}")).exists());
    }
}
