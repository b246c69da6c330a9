//! Puts libtorch's library folder on the binaries' rpath so `trainer` runs without
//! LD_LIBRARY_PATH (torch-sys reports the folder as `DEP_TCH_LIBTORCH_LIB`), and records the
//! commit the trainer is built from (`UAVDC_COMMIT`: the hash, `-dirty` when tracked files
//! differed from it, `unknown` outside a git checkout) so that every run can say what trained it.

use std::process::Command;

fn git(args: &[&str]) -> Option<String> {
    let out = Command::new("git").args(args).output().ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).trim().to_owned())
}

fn main() {
    println!("cargo:rerun-if-env-changed=DEP_TCH_LIBTORCH_LIB");
    if let Ok(dir) = std::env::var("DEP_TCH_LIBTORCH_LIB") {
        println!("cargo:rustc-link-arg=-Wl,-rpath,{dir}");
    }
    let commit = match git(&["rev-parse", "HEAD"]) {
        Some(hash) => {
            let dirty = git(&["status", "--porcelain", "--untracked-files=no"])
                .is_some_and(|s| !s.is_empty());
            if dirty { format!("{hash}-dirty") } else { hash }
        }
        None => "unknown".to_owned(),
    };
    println!("cargo:rustc-env=UAVDC_COMMIT={commit}");
    if let Some(top) = git(&["rev-parse", "--show-toplevel"]) {
        for p in [".git/HEAD", ".git/index", "trainer/src", "server", "proto"] {
            println!("cargo:rerun-if-changed={top}/{p}");
        }
    }
}
