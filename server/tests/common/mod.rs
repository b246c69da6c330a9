//! Starting the real `env-server` binary in the tests of this crate.

#![allow(clippy::unwrap_used, dead_code)]

use std::ffi::OsStr;
use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};

/// The binary under test.
pub const BIN: &str = env!("CARGO_BIN_EXE_env-server");

/// Starts `env-server` with `args` (and `stderr` as given) and returns it with the address it
/// printed on its one stdout line.
pub fn spawn<I, S>(args: I, stderr: Stdio) -> (Child, String)
where
    I: IntoIterator<Item = S>,
    S: AsRef<OsStr>,
{
    spawn_with_env(args, std::iter::empty::<(&str, &str)>(), stderr)
}

/// [`spawn`] with environment variables set for the server.
pub fn spawn_with_env<I, S, E, K, V>(args: I, env: E, stderr: Stdio) -> (Child, String)
where
    I: IntoIterator<Item = S>,
    S: AsRef<OsStr>,
    E: IntoIterator<Item = (K, V)>,
    K: AsRef<OsStr>,
    V: AsRef<OsStr>,
{
    let mut child = Command::new(BIN)
        .args(args)
        .envs(env)
        .stdout(Stdio::piped())
        .stderr(stderr)
        .spawn()
        .unwrap();
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let addr = line
        .trim()
        .strip_prefix("env-server listening on ")
        .expect(&line)
        .to_owned();
    (child, addr)
}
