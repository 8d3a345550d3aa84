//! Shared helpers: the binary under test and a fresh temp dir per test.
#![allow(dead_code)]
use std::path::Path;
use std::process::{Command, Output};

/// A fresh temporary directory, removed when dropped.
pub fn tempdir() -> tempfile::TempDir {
    match tempfile::tempdir() {
        Ok(d) => d,
        Err(e) => panic!("cannot create a temp dir: {e}"),
    }
}

/// Run `curbfuse` with `args` in `cwd`; returns the whole output.
pub fn curbfuse(cwd: &Path, args: &[&str]) -> Output {
    match Command::new(env!("CARGO_BIN_EXE_curbfuse"))
        .args(args)
        .current_dir(cwd)
        .output()
    {
        Ok(o) => o,
        Err(e) => panic!("cannot run curbfuse: {e}"),
    }
}

/// Run `curbfuse`, assert exit 0, return stdout as text.
pub fn curbfuse_ok(cwd: &Path, args: &[&str]) -> String {
    let out = curbfuse(cwd, args);
    assert!(
        out.status.success(),
        "curbfuse {args:?} failed ({:?}):\nstdout:\n{}\nstderr:\n{}",
        out.status.code(),
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// Run `curbfuse`, assert exit code `code`, return stderr as text.
pub fn curbfuse_fails(cwd: &Path, args: &[&str], code: i32) -> String {
    let out = curbfuse(cwd, args);
    assert_eq!(
        out.status.code(),
        Some(code),
        "curbfuse {args:?}: expected exit {code}\nstdout:\n{}\nstderr:\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stderr).into_owned()
}
