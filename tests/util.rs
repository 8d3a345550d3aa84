//! Shared helpers: the binary under test, a fresh temp dir per test, file helpers, and the
//! fixtures several test modules use (the tiny training config, a small simulated dataset, the
//! hand-written dataset.toml).
#![allow(dead_code)]
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// A few-second training config: tiny widths, 3 epochs, 2 threads, a fixed seed, no simulated
/// frames mixed in.
pub const TINY: &str = r#"
[data]
sim_mix = 0

[model]
conv_channels = [4, 4, 4, 4, 4]
batchnorm = false
ann_widths = [8, 8]
head_widths = [16]

[train]
epochs = 3
min_steps = 0
batch_size = 8
lr = 0.003
schedule = "constant"
min_lr = 0.0
grad_clip = 0.0
ema_decay = 0.0
threads = 2
seed = 7
"#;

/// The dataset.toml of the datasets written by hand to data_specs/walker-dataset-v1.md: the
/// Leddar 0.9 m above the ground, channels looking 30°, 32°, …, 60° down (line 6).
pub const HAND_DATASET_TOML: &str = "spec_version = 1\nname = \"hand\"\n\n[leddar]\nmount_height_m = 0.9\nchannel_depression_deg = [30, 32, 34, 36, 38, 40, 42, 44, 46, 48, 50, 52, 54, 56, 58, 60]\n";

/// The header line of a leddar.csv with the 16 distance columns `d01`…`d16`.
pub fn leddar_header() -> String {
    let d: Vec<String> = (1..=16).map(|i| format!("d{i:02}")).collect();
    format!("label,session,timestamp_ms,{}\n", d.join(","))
}

/// A fresh temporary directory, removed when dropped.
pub fn tempdir() -> tempfile::TempDir {
    tempfile::tempdir().expect("cannot create a temp dir")
}

/// Write `bytes` to `path`, creating its parent directories.
pub fn write(path: &Path, bytes: impl AsRef<[u8]>) {
    if let Some(d) = path.parent() {
        std::fs::create_dir_all(d).unwrap_or_else(|e| panic!("mkdir {}: {e}", d.display()));
    }
    std::fs::write(path, bytes).unwrap_or_else(|e| panic!("write {}: {e}", path.display()));
}

/// The text of `path`.
pub fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("read {}: {e}", path.display()))
}

/// The JSON document in `path`.
pub fn read_json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&read(path))
        .unwrap_or_else(|e| panic!("{}: not JSON: {e}", path.display()))
}

/// `dir/data`: `frames` frames simulated with `seed` by `curbfuse simulate`.
pub fn simulated(dir: &Path, frames: u32, seed: u64) -> PathBuf {
    let data = dir.join("data");
    curbfuse_ok(
        dir,
        &[
            "simulate",
            "--out",
            &data.display().to_string(),
            "--frames",
            &frames.to_string(),
            "--seed",
            &seed.to_string(),
        ],
    );
    data
}

/// `dir/tiny.toml`, holding [`TINY`].
pub fn tiny_config(dir: &Path) -> PathBuf {
    let cfg = dir.join("tiny.toml");
    write(&cfg, TINY);
    cfg
}

/// Run `curbfuse` with `args` in `cwd`; returns the whole output.
pub fn curbfuse(cwd: &Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_curbfuse"))
        .args(args)
        .current_dir(cwd)
        .output()
        .expect("cannot run curbfuse")
}

/// Run `curbfuse`, assert exit code `code` (both streams are shown if not), return the output.
pub fn curbfuse_exits(cwd: &Path, args: &[&str], code: i32) -> Output {
    let out = curbfuse(cwd, args);
    assert_eq!(
        out.status.code(),
        Some(code),
        "curbfuse {args:?}: expected exit {code}\nstdout:\n{}\nstderr:\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// Run `curbfuse`, assert exit 0, return stdout as text.
pub fn curbfuse_ok(cwd: &Path, args: &[&str]) -> String {
    let out = curbfuse_exits(cwd, args, 0);
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// Run `curbfuse val --model MODEL --data DATA EXTRA… --json FILE` in `cwd` (it must succeed);
/// returns the JSON report and the terminal output.
pub fn val_json(
    cwd: &Path,
    model: &str,
    data: &str,
    extra: &[&str],
) -> (serde_json::Value, String) {
    let file = cwd.join("val-report.json");
    let f = file.display().to_string();
    let mut args = vec!["val", "--model", model, "--data", data];
    args.extend_from_slice(extra);
    args.extend_from_slice(&["--json", &f]);
    let out = curbfuse_ok(cwd, &args);
    (read_json(&file), out)
}

/// Run `curbfuse`, assert exit code `code`, return stderr as text.
pub fn curbfuse_fails(cwd: &Path, args: &[&str], code: i32) -> String {
    let out = curbfuse_exits(cwd, args, code);
    String::from_utf8_lossy(&out.stderr).into_owned()
}
