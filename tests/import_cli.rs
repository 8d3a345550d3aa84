//! `curbfuse import`: a LeddarSDK record plus camera frames into a dataset that `check`
//! accepts and `train`/`val` run on; bad input exits 2 and leaves nothing behind; the README's
//! "Bring your own recordings" commands run as written.
use std::path::{Path, PathBuf};

use crate::util::*;

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn walk() -> PathBuf {
    repo().join("data_specs/examples/walk")
}

fn s(p: &Path) -> String {
    p.display().to_string()
}

/// Per LJR frame with echoes, its sensor time and the nearest valid echo per channel, computed
/// here from the JSON directly.
fn nearest_echoes(ljr: &Path) -> Vec<(i64, [Option<f32>; 16])> {
    let mut out = Vec::new();
    for line in read(ljr).lines() {
        let v: serde_json::Value = serde_json::from_str(line).unwrap();
        let Some(f) = v.get("frame") else { continue };
        let Some(echoes) = f.get("echoes").and_then(|e| e.as_array()) else {
            continue;
        };
        let t = f["echoes_prop"][0]["val"].as_i64().unwrap();
        let mut d: [Option<f32>; 16] = [None; 16];
        for e in echoes {
            let (ch, dist, flags) = (
                e[0].as_u64().unwrap() as usize,
                e[1].as_f64().unwrap() as f32,
                e[3].as_u64().unwrap(),
            );
            if flags & 1 == 1 && dist >= 0.0 && d[ch].is_none_or(|c| dist < c) {
                d[ch] = Some(dist);
            }
        }
        out.push((t, d));
    }
    out
}

#[test]
fn an_ljr_walk_imports_checks_trains_and_validates() {
    let tmp = tempdir();
    let out = tmp.path().join("mywalk");
    let w = walk();
    let report = curbfuse_ok(
        tmp.path(),
        &[
            "import",
            "--ljr",
            &s(&w.join("walk.ljr")),
            "--images",
            &s(&w.join("images")),
            "--labels",
            &s(&w.join("labels.csv")),
            "--out",
            &s(&out),
        ],
    );
    assert!(report.contains("aligned the first frames"), "{report}");
    assert!(
        report.contains("Leddar time + 1699999187655 ms"),
        "{report}"
    );
    assert!(
        report.contains("camera: 24 frames written, 1 left out"),
        "{report}"
    );
    assert!(
        report.contains("leddar: 60 frames written, 3 left out"),
        "{report}"
    );
    assert!(report.contains("sessions: walk-a, walk-b"), "{report}");
    assert!(report.contains("24 camera frames paired"), "{report}");
    // Every written distance is the nearest valid echo of its LJR frame, exactly.
    let want = nearest_echoes(&w.join("walk.ljr"));
    let csv = read(&out.join("leddar.csv"));
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |n: &str| header.iter().position(|h| *h == n).unwrap();
    let mut rows = 0;
    for (row, (t, d)) in lines.zip(&want) {
        let cells: Vec<&str> = row.split(',').collect();
        assert_eq!(
            cells[col("timestamp_ms")].parse::<i64>().unwrap(),
            t + 1_699_999_187_655
        );
        for (i, di) in d.iter().enumerate() {
            let cell = cells[col(&format!("d{:02}", i + 1))];
            let got = (!cell.is_empty()).then(|| cell.parse::<f32>().unwrap());
            assert_eq!(got, *di, "frame at {t} ms, channel {i}");
        }
        rows += 1;
    }
    assert_eq!(rows, 60);
    assert!(csv.contains("light"), "tags from the labels file");
    let check = curbfuse_ok(tmp.path(), &["check", "--data", &s(&out)]);
    assert!(check.contains("ok:"), "{check}");
    assert!(check.contains("synchronized"), "{check}");
    let cfg = tiny_config(tmp.path());
    curbfuse_ok(
        tmp.path(),
        &[
            "train",
            "--config",
            &s(&cfg),
            "--data",
            &s(&out),
            "--epochs",
            "1",
            "--name",
            "walk",
            "--no-export",
        ],
    );
    let val = curbfuse_ok(
        tmp.path(),
        &[
            "val",
            "--model",
            "runs/train/walk/weights/best",
            "--data",
            &s(&out),
            "--split",
            "all",
        ],
    );
    assert!(val.contains("24"), "{val}");
}

#[test]
fn walks_of_one_class_each_add_up_to_a_dataset() {
    let tmp = tempdir();
    let out = tmp.path().join("ds");
    let w = walk();
    let base = [
        "import".to_string(),
        "--ljr".into(),
        s(&w.join("walk.ljr")),
        "--images".into(),
        s(&w.join("images")),
        "--out".into(),
        s(&out),
    ];
    let run = |extra: &[&str], code: i32| {
        let mut a: Vec<&str> = base.iter().map(String::as_str).collect();
        a.extend_from_slice(extra);
        curbfuse_exits(tmp.path(), &a, code)
    };
    let first = run(&["--label", "negative", "--session", "flat"], 0);
    let text = String::from_utf8_lossy(&first.stdout);
    assert!(text.contains("does not yet hold both classes"), "{text}");
    assert!(
        text.contains("camera: 25 frames written, 0 left out"),
        "{text}"
    );
    let again = run(&["--label", "positive", "--session", "curb"], 2);
    assert!(String::from_utf8_lossy(&again.stderr).contains("--exist-ok"));
    run(
        &["--label", "positive", "--session", "curb", "--exist-ok"],
        0,
    );
    let dup = run(
        &["--label", "positive", "--session", "curb", "--exist-ok"],
        2,
    );
    assert!(
        String::from_utf8_lossy(&dup.stderr).contains("session `curb` is already in this dataset")
    );
    let check = curbfuse_ok(tmp.path(), &["check", "--data", &s(&out)]);
    assert!(check.contains("ok:"), "{check}");
    assert_eq!(read(&out.join("camera.csv")).lines().count(), 51);
}

#[test]
fn bad_input_exits_2_names_the_place_and_leaves_nothing() {
    let w = walk();
    let tmp = tempdir();
    let t = tmp.path();
    write(
        &t.join("overlap.csv"),
        "session,start_ms,end_ms,label\nw,1700000000000,1700000001000,negative\nw,1700000000900,1700000002000,positive\n",
    );
    write(&t.join("odd/abc.png"), b"not an image");
    write(&t.join("bad/1700000000000.png"), b"not an image");
    write(
        &t.join("vu8.ljr"),
        read(&repo().join("data_specs/examples/ljr/vu8-defines-shape.ljr")),
    );
    let ljr = s(&w.join("walk.ljr"));
    let images = s(&w.join("images"));
    let cases: Vec<(Vec<String>, &str)> = vec![
        (
            vec![
                "--ljr".into(),
                ljr.clone(),
                "--images".into(),
                images.clone(),
                "--labels".into(),
                s(&t.join("overlap.csv")),
            ],
            "overlap.csv:3: field `start_ms`: overlaps",
        ),
        (
            vec![
                "--ljr".into(),
                s(&t.join("vu8.ljr")),
                "--images".into(),
                images.clone(),
                "--label".into(),
                "positive".into(),
            ],
            "vu8.ljr:1: field `header.devicetype`: devicetype 13 (LeddarVu8)",
        ),
        (
            vec![
                "--ljr".into(),
                ljr.clone(),
                "--images".into(),
                s(&t.join("odd")),
                "--label".into(),
                "positive".into(),
            ],
            "abc.png:0: field `file name`",
        ),
        (
            vec![
                "--ljr".into(),
                ljr.clone(),
                "--images".into(),
                s(&t.join("bad")),
                "--label".into(),
                "positive".into(),
            ],
            "1700000000000.png: bad image",
        ),
        (
            vec![
                "--ljr".into(),
                ljr.clone(),
                "--images".into(),
                images.clone(),
            ],
            "--labels FILE",
        ),
    ];
    for (args, want) in cases {
        let out = t.join("out");
        let mut a = vec!["import".to_string()];
        a.extend(args);
        a.extend(["--out".to_string(), s(&out)]);
        let a: Vec<&str> = a.iter().map(String::as_str).collect();
        let err = curbfuse_fails(t, &a, 2);
        assert!(err.contains(want), "{a:?}: {err}");
        assert!(!out.exists(), "{a:?} left {}", out.display());
        let leftovers: Vec<_> = std::fs::read_dir(t)
            .unwrap()
            .filter_map(|e| e.ok())
            .filter(|e| e.file_name().to_string_lossy().contains(".import-"))
            .collect();
        assert!(leftovers.is_empty(), "{a:?} left a temp folder");
    }
}

/// The README's "Bring your own recordings" commands, run as written (from a folder holding
/// the checkout's data_specs/ and configs/).
#[test]
fn readme_bring_your_own_recordings_commands_run_as_written() {
    let readme = read(&repo().join("README.md"));
    let section = readme
        .split("## Bring your own recordings")
        .nth(1)
        .expect("README has the section")
        .split("\n## ")
        .next()
        .unwrap();
    let block = section
        .split("```sh\n")
        .nth(1)
        .unwrap()
        .split("```")
        .next()
        .unwrap();
    let commands: Vec<&str> = block
        .lines()
        .filter(|l| l.starts_with("curbfuse "))
        .collect();
    assert_eq!(commands.len(), 4, "{block}");
    assert!(commands[0].starts_with("curbfuse import"));
    let tmp = tempdir();
    for d in ["data_specs", "configs"] {
        std::os::unix::fs::symlink(repo().join(d), tmp.path().join(d)).unwrap();
    }
    for c in commands {
        let args: Vec<&str> = c.split_whitespace().skip(1).collect();
        let out = curbfuse_ok(tmp.path(), &args);
        if args[0] == "check" {
            assert!(out.contains("ok:"), "{out}");
        }
    }
    assert!(tmp.path().join("runs/train/mywalk/best.onnx").is_file());
}
