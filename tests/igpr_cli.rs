//! CLI tests: `curbfuse features` on a Leddar-only dataset written by hand to the spec.
use std::path::Path;

use crate::util::{
    HAND_DATASET_TOML, curbfuse_fails, curbfuse_ok, leddar_header, read, tempdir, write,
};

/// Channel depression angles, degrees: `channel_depression_deg` of [`HAND_DATASET_TOML`].
const ANGLES: [f64; 16] = [
    30.0, 32.0, 34.0, 36.0, 38.0, 40.0, 42.0, 44.0, 46.0, 48.0, 50.0, 52.0, 54.0, 56.0, 58.0, 60.0,
];
/// Mount height, m: `mount_height_m` of [`HAND_DATASET_TOML`].
const H: f64 = 0.9;

/// One leddar.csv row: pavement up to `edge_m`, then `drop_m` lower; `empty` channels no echo.
fn row(label: &str, ts: i64, edge_m: f64, drop_m: f64, empty: &[usize]) -> String {
    row_of("walk1", &ANGLES, H, label, ts, edge_m, drop_m, empty)
}

/// [`row`] of session `session`, measured by a Leddar `height` m above the pavement with its
/// channels `angles` degrees down.
#[allow(clippy::too_many_arguments)]
fn row_of(
    session: &str,
    angles: &[f64; 16],
    height: f64,
    label: &str,
    ts: i64,
    edge_m: f64,
    drop_m: f64,
    empty: &[usize],
) -> String {
    let mut cells = vec![label.to_string(), session.into(), ts.to_string()];
    for (c, a) in angles.iter().enumerate() {
        let (s, t) = (a.to_radians().sin(), a.to_radians().tan());
        let h = if height / t > edge_m {
            height + drop_m
        } else {
            height
        };
        if empty.contains(&c) {
            cells.push(String::new());
        } else {
            cells.push(format!("{:.4}", h / s + 0.004 * (c as f64 * 2.399).sin()));
        }
    }
    cells.join(",")
}

/// `dir/dataset.toml` and `dir/leddar.csv`: five frames of one walk.
fn write_dataset(dir: &Path) {
    let mut csv = leddar_header();
    for r in [
        row("negative", 0, 10.0, 0.0, &[]),
        row("positive", 100, 1.0, 0.12, &[]),
        row("negative", 200, 10.0, 0.0, &[3, 7]),
        row("positive", 300, 0.9, 0.15, &[0]),
        row("negative", 400, 10.0, 0.0, &(0..16).collect::<Vec<_>>()),
    ] {
        csv.push_str(&r);
        csv.push('\n');
    }
    write(&dir.join("dataset.toml"), HAND_DATASET_TOML);
    write(&dir.join("leddar.csv"), csv);
}

#[test]
fn features_csv_has_one_row_per_frame_and_empty_cells_for_undefined() {
    let tmp = tempdir();
    write_dataset(&tmp.path().join("ds"));
    let out = tmp.path().join("f.csv");
    let stdout = curbfuse_ok(tmp.path(), &["features", "--data", "ds", "--out", "f.csv"]);
    assert!(stdout.contains("5 frames"), "{stdout}");
    let text = read(&out);
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(
        lines[0],
        "session,timestamp_ms,label,step_detected,step_height_m,step_distance_m,n_inliers,\
         n_below,n_above,residual_rms_m,slope,n_no_echo"
    );
    assert_eq!(lines.len(), 6);
    let cols = |i: usize| -> Vec<&str> { lines[i].split(',').collect() };
    // Flat frame: no step, the step cells are empty.
    let r = cols(1);
    assert_eq!(&r[..4], &["walk1", "0", "negative", "0"]);
    assert_eq!(r[4], "");
    assert_eq!(r[6], "16");
    // Step frame: a 12 cm drop near 1 m.
    let r = cols(2);
    assert_eq!(r[3], "1");
    let h: f64 = r[4].parse().unwrap();
    let d: f64 = r[5].parse().unwrap();
    assert!((h - 0.12).abs() < 0.015, "height {h}");
    assert!((d - 1.0).abs() < 0.1, "distance {d}");
    assert_eq!(cols(3)[11], "2");
    // All channels empty: every feature but n_no_echo undefined.
    let r = cols(5);
    assert!(r[3..11].iter().all(|c| c.is_empty()), "{r:?}");
    assert_eq!(r[11], "16");
    assert!(!text.contains("NaN"));
}

#[test]
fn features_plot_writes_a_png() {
    let tmp = tempdir();
    write_dataset(&tmp.path().join("ds"));
    curbfuse_ok(
        tmp.path(),
        &[
            "features",
            "--data",
            "ds",
            "--plot",
            "1",
            "--plot-out",
            "p.png",
        ],
    );
    let img = image::open(tmp.path().join("p.png")).unwrap().to_rgb8();
    assert_eq!(img.dimensions(), (900, 600));
    // Something other than the white background was drawn (points, profile, text).
    let non_white = img.pixels().filter(|p| p.0 != [255, 255, 255]).count();
    assert!(non_white > 5000, "{non_white} non-white pixels");
    // Out-of-range frame index and missing options are bad input (exit 2).
    let err = curbfuse_fails(tmp.path(), &["features", "--data", "ds", "--plot", "99"], 2);
    assert!(err.contains("5 Leddar frames"), "{err}");
    curbfuse_fails(tmp.path(), &["features", "--data", "ds"], 2);
}

#[test]
fn features_rejects_bad_params_file() {
    let tmp = tempdir();
    write_dataset(&tmp.path().join("ds"));
    write(
        &tmp.path().join("p.toml"),
        "# iGPR\nt_m = 0.01\nt_d = -1.0\n",
    );
    write(&tmp.path().join("q.toml"), "# iGPR\nno_such_key = 1\n");
    let err = curbfuse_fails(
        tmp.path(),
        &[
            "features", "--data", "ds", "--out", "f.csv", "--params", "p.toml",
        ],
        2,
    );
    assert!(err.contains("p.toml:3: key `t_d`: -1"), "{err}");
    let err = curbfuse_fails(
        tmp.path(),
        &[
            "features", "--data", "ds", "--out", "f.csv", "--params", "q.toml",
        ],
        2,
    );
    assert!(
        err.contains("q.toml:2: key `no_such_key`: unknown field"),
        "{err}"
    );
}

#[test]
fn features_use_each_sessions_own_leddar_mounting() {
    // walk2 was recorded with the unit 1.1 m high and fanned 20°…50°: `[[leddar_sessions]]`.
    let angles2: [f64; 16] = std::array::from_fn(|i| 20.0 + 2.0 * i as f64);
    let tmp = tempdir();
    let dir = tmp.path().join("ds");
    let mut csv = leddar_header();
    for r in [
        row("negative", 0, 10.0, 0.0, &[]),
        row_of("walk2", &angles2, 1.1, "negative", 100, 10.0, 0.0, &[]),
        row_of("walk2", &angles2, 1.1, "positive", 200, 1.5, 0.12, &[]),
    ] {
        csv.push_str(&r);
        csv.push('\n');
    }
    let list: Vec<String> = angles2.iter().map(|a| a.to_string()).collect();
    let toml = format!(
        "{HAND_DATASET_TOML}\n[[leddar_sessions]]\nsession = \"walk2\"\n\n[leddar_sessions.leddar]\nmount_height_m = 1.1\nchannel_depression_deg = [{}]\n",
        list.join(", ")
    );
    write(&dir.join("dataset.toml"), &toml);
    write(&dir.join("leddar.csv"), csv);
    curbfuse_ok(tmp.path(), &["features", "--data", "ds", "--out", "f.csv"]);
    let text = read(&tmp.path().join("f.csv"));
    let rows: Vec<Vec<&str>> = text
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    let num = |r: &[&str], i: usize| -> f64 { r[i].parse().unwrap() };
    // Flat pavement under either mounting: no step, a level ground (slope is column 10).
    for r in &rows[..2] {
        assert_eq!(r[3], "0", "{r:?}");
        assert!(num(r, 10).abs() < 0.02, "slope {r:?}");
    }
    // walk2's 12 cm drop 1.5 m ahead, measured where it is.
    let r = &rows[2];
    assert_eq!(r[3], "1", "{r:?}");
    assert!((num(r, 4) - 0.12).abs() < 0.015, "height {r:?}");
    assert!((num(r, 5) - 1.5).abs() < 0.1, "distance {r:?}");
    // A session's bad mounting is named as that session's entry.
    let bad = toml.replace("mount_height_m = 1.1", "mount_height_m = -1.0");
    let line = bad.lines().position(|l| l.contains("= -1.0")).unwrap() + 1;
    write(&dir.join("dataset.toml"), bad);
    let err = curbfuse_fails(
        tmp.path(),
        &["features", "--data", "ds", "--out", "g.csv"],
        2,
    );
    let want = format!("dataset.toml:{line}: field `leddar_sessions[0].leddar.mount_height_m`");
    assert!(err.contains(&want), "expected `{want}` in: {err}");
}
