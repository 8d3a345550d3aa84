//! CLI tests of `curbfuse check`: a dataset written by hand to the spec is accepted, the
//! examples in data_specs/ are accepted, and a corpus of bad inputs exits 2 naming file and
//! line/field.
use std::path::Path;

use crate::util::{HAND_DATASET_TOML, curbfuse_fails, curbfuse_ok, leddar_header, read, tempdir};

const CAMERA: &str = "path,label,session,timestamp_ms,weather\n\
img/a0.png,negative,a,0,dry\n\
img/a1.png,positive,a,100,dry\n\
img/b0.png,negative,b,0,wet\n\
img/b1.png,positive,b,100,wet\n";
const D: &str = "1.8,1.7,1.6,1.5,1.4,1.3,1.2,1.1,1.0,1.0,1.0,1.0,1.0,1.0,1.0,1.0";

fn leddar_csv() -> String {
    format!(
        "{}negative,a,3,{D}\npositive,a,98,{D}\nnegative,b,1,,,{}\npositive,b,104,{D}\n",
        leddar_header(),
        &D[8..]
    )
}

fn write(root: &Path, rel: &str, bytes: &[u8]) {
    crate::util::write(&root.join(rel), bytes);
}

fn png(root: &Path, rel: &str, w: u32, h: u32) {
    let img = image::RgbImage::from_fn(w, h, |x, y| {
        image::Rgb([(x * 20) as u8, (y * 20) as u8, 99])
    });
    let p = root.join(rel);
    if let Some(d) = p.parent() {
        std::fs::create_dir_all(d).unwrap();
    }
    img.save(&p).unwrap();
}

/// A valid dataset written by hand to data_specs/walker-dataset-v1.md.
fn good_dataset(root: &Path) {
    write(root, "dataset.toml", HAND_DATASET_TOML.as_bytes());
    write(root, "camera.csv", CAMERA.as_bytes());
    write(root, "leddar.csv", leddar_csv().as_bytes());
    for n in ["a0", "a1", "b0", "b1"] {
        png(root, &format!("img/{n}.png"), 12, 9);
    }
}

#[test]
fn check_accepts_a_hand_written_dataset() {
    let dir = tempdir();
    good_dataset(dir.path());
    let out = curbfuse_ok(dir.path(), &["check", "--data", "."]);
    assert!(
        out.contains("camera: 4 frames (negative 2, positive 2)"),
        "{out}"
    );
    assert!(out.contains("leddar: 4 frames"), "{out}");
    assert!(out.contains("tag weather:"), "{out}");
    assert!(
        out.contains("pairing: synchronized (tolerance 50 ms)"),
        "{out}"
    );
    assert!(out.contains("4 samples"), "{out}");
    assert!(out.contains("split: stratified by session"), "{out}");
    // Channels 1 and 2 of one frame are empty cells: counted as no echo.
    assert!(
        out.contains("no-echo frames per channel 1..16: 1 1 0"),
        "{out}"
    );
}

#[test]
fn check_accepts_the_spec_examples() {
    let ex = Path::new(env!("CARGO_MANIFEST_DIR")).join("data_specs/examples");
    let dir = tempdir();
    let out = curbfuse_ok(
        dir.path(),
        &[
            "check",
            "--data",
            &ex.join("walker-small").to_string_lossy(),
        ],
    );
    assert!(out.contains("8 samples"), "{out}");
    let out = curbfuse_ok(
        dir.path(),
        &["check", "--data", &ex.join("walker-ljr").to_string_lossy()],
    );
    assert!(out.contains("pairing: by-label"), "{out}");
    assert!(
        out.contains("leddar: 5 frames (negative 3, positive 2)"),
        "{out}"
    );
}

type Mutate = fn(&Path);
type Case = (&'static str, Mutate, &'static [&'static str]);

fn case(name: &'static str, f: Mutate, want: &'static [&'static str]) -> Case {
    (name, f, want)
}

fn replace(root: &Path, rel: &str, from: &str, to: &str) {
    let s = read(&root.join(rel));
    assert!(s.contains(from), "{rel} lacks {from:?}");
    write(root, rel, s.replacen(from, to, 1).as_bytes());
}

#[test]
fn check_rejects_bad_inputs_naming_file_and_line() {
    let cases: Vec<Case> = vec![
        case(
            "missing dataset.toml",
            |r| {
                std::fs::remove_file(r.join("dataset.toml")).unwrap();
            },
            &["dataset.toml"],
        ),
        case(
            "wrong spec_version",
            |r| replace(r, "dataset.toml", "spec_version = 1", "spec_version = 2"),
            &["dataset.toml:1", "spec_version"],
        ),
        case(
            "unknown key in dataset.toml",
            |r| replace(r, "dataset.toml", "name = ", "colour = 1\nname = "),
            &["dataset.toml:2", "colour"],
        ),
        case(
            "15 depression angles",
            |r| replace(r, "dataset.toml", "30, 32, ", "30, "),
            &["dataset.toml:6", "channel_depression_deg", "16"],
        ),
        case(
            "mount height 0",
            |r| replace(r, "dataset.toml", "= 0.9", "= 0.0"),
            &["dataset.toml:5", "mount_height_m"],
        ),
        case(
            "missing camera column",
            |r| replace(r, "camera.csv", "path,label,", "path,"),
            &["camera.csv:1", "`label`", "missing"],
        ),
        case(
            "duplicated camera column",
            |r| replace(r, "camera.csv", ",weather\n", ",session\n"),
            &["camera.csv:1", "`session`", "more than once"],
        ),
        case(
            "extra cell in a camera row",
            |r| replace(r, "camera.csv", "a,100,dry", "a,100,dry,oops"),
            &["camera.csv:3", "extra column"],
        ),
        case(
            "missing Leddar column",
            |r| replace(r, "leddar.csv", ",d16\n", "\n"),
            &["leddar.csv:1", "`d16`"],
        ),
        case(
            "non-numeric distance",
            |r| replace(r, "leddar.csv", "a,98,1.8,1.7,1.6", "a,98,1.8,1.7,abc"),
            &["leddar.csv:3", "`d03`", "not a number"],
        ),
        case(
            "negative distance",
            |r| {
                replace(
                    r,
                    "leddar.csv",
                    "a,3,1.8,1.7,1.6,1.5,1.4",
                    "a,3,1.8,1.7,1.6,1.5,-1.4",
                )
            },
            &["leddar.csv:2", "`d05`", "negative"],
        ),
        case(
            "infinite distance",
            |r| replace(r, "leddar.csv", "b,104,1.8", "b,104,inf"),
            &["leddar.csv:5", "`d01`", "finite"],
        ),
        case(
            "NaN text distance",
            |r| replace(r, "leddar.csv", "b,104,1.8,1.7", "b,104,1.8,NaN"),
            &["leddar.csv:5", "`d02`", "finite"],
        ),
        case(
            "unknown label",
            |r| replace(r, "camera.csv", "img/b0.png,negative", "img/b0.png,curb"),
            &["camera.csv:4", "`label`", "curb"],
        ),
        case(
            "duplicate session+timestamp",
            |r| replace(r, "leddar.csv", "positive,a,98", "positive,a,3"),
            &["leddar.csv:3", "`timestamp_ms`", "duplicate", "line 2"],
        ),
        case(
            "image does not exist",
            |r| replace(r, "camera.csv", "img/a1.png", "img/nope.png"),
            &["camera.csv:3", "`path`", "does not exist"],
        ),
        case(
            "image path escapes the root",
            |r| replace(r, "camera.csv", "img/a1.png", "../img/a1.png"),
            &["camera.csv:3", "`path`", "escapes"],
        ),
        case(
            "absolute image path",
            |r| replace(r, "camera.csv", "img/a1.png", "/etc/passwd"),
            &["camera.csv:3", "`path`", "absolute"],
        ),
        case(
            "corrupt image",
            |r| write(r, "img/b0.png", b"this is not a png"),
            &["b0.png", "bad image", "line 4"],
        ),
        case(
            "truncated image",
            |r| {
                let p = r.join("img/b1.png");
                let b = std::fs::read(&p).unwrap();
                write(r, "img/b1.png", &b[..b.len() / 2]);
            },
            &["b1.png", "bad image"],
        ),
        case(
            "0x0 image",
            |r| {
                // A PNG whose IHDR says 0×0.
                let mut b = b"\x89PNG\r\n\x1a\n\0\0\0\x0dIHDR".to_vec();
                b.extend_from_slice(&[0, 0, 0, 0, 0, 0, 0, 0, 8, 0, 0, 0, 0, 0, 0, 0, 0]);
                write(r, "img/a0.png", &b);
            },
            &["a0.png", "bad image"],
        ),
        case(
            "no frames",
            |r| {
                write(r, "camera.csv", b"path,label\n");
                std::fs::remove_file(r.join("leddar.csv")).unwrap();
            },
            &["camera.csv", "no frames"],
        ),
        case(
            "one class only",
            |r| {
                write(
                    r,
                    "camera.csv",
                    b"path,label\nimg/a0.png,negative\nimg/b0.png,negative\n",
                );
                std::fs::remove_file(r.join("leddar.csv")).unwrap();
            },
            &["camera.csv", "one class"],
        ),
        case(
            "LJR bad line",
            |r| {
                std::fs::remove_file(r.join("leddar.csv")).unwrap();
                let t = read(&r.join("dataset.toml"));
                write(
                    r,
                    "dataset.toml",
                    format!("{t}\n[[ljr]]\npath = \"rec/x.ljr\"\nlabel = \"negative\"\n")
                        .as_bytes(),
                );
                write(
                    r,
                    "rec/x.ljr",
                    b"{\"header\":{\"prot_version\":1,\"devicetype\":9,\"protocol\":4}}\n{\"prop\":[]}\n{\"frame\":{\"ts\":1,\"echoes\":[[3,1.2,9]]}}\n",
                );
            },
            &["x.ljr:3", "frame.echoes[0]"],
        ),
    ];
    for (name, mutate, want) in cases {
        let dir = tempdir();
        good_dataset(dir.path());
        mutate(dir.path());
        let err = curbfuse_fails(dir.path(), &["check", "--data", "."], 2);
        for w in want {
            assert!(err.contains(w), "case `{name}`: stderr lacks {w:?}:\n{err}");
        }
        assert!(!err.contains("panicked"), "case `{name}` panicked:\n{err}");
    }
}
