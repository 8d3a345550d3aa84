//! CLI tests: lidar_cli — `curbfuse lidar simulate | detect | eval` on tiny synthetic scans.
use crate::util::{curbfuse, curbfuse_fails, curbfuse_ok, read, read_json, tempdir, write};

const SMALL: [&str; 4] = ["--lasers", "24", "--azimuth-step-deg", "0.5"];

#[test]
fn simulate_detect_eval_round_trip() {
    let d = tempdir();
    let out = d.path().join("sim");
    let o = out.to_string_lossy().into_owned();
    let mut args = vec![
        "lidar", "simulate", "--out", &o, "--frames", "2", "--seed", "3",
    ];
    args.extend(SMALL);
    let s = curbfuse_ok(d.path(), &args);
    assert!(s.contains("2 synthetic frames (1 urban, 1 highway)"), "{s}");
    let bin = out.join("velodyne/000000.bin");
    let size = std::fs::metadata(&bin).unwrap().len();
    assert!(size > 0 && size.is_multiple_of(16), "{size}");
    // Same seed → same bytes.
    let again = d.path().join("sim2");
    let a2 = again.to_string_lossy().into_owned();
    let mut args2 = vec![
        "lidar", "simulate", "--out", &a2, "--frames", "1", "--seed", "3",
    ];
    args2.extend(SMALL);
    curbfuse_ok(d.path(), &args2);
    assert_eq!(
        std::fs::read(&bin).unwrap(),
        std::fs::read(again.join("velodyne/000000.bin")).unwrap()
    );

    let csv = d.path().join("c.csv");
    let c = csv.to_string_lossy().into_owned();
    let b = bin.to_string_lossy().into_owned();
    curbfuse_ok(
        d.path(),
        &[
            "lidar", "detect", "--in", &b, "--out", &c, "--plot", "bev.png",
        ],
    );
    let text = read(&csv);
    assert!(
        text.starts_with("x,y,z,ring,height_above_road_m\n"),
        "{text}"
    );
    assert!(text.lines().count() > 5, "too few curb points:\n{text}");
    assert!(d.path().join("bev.png").is_file());

    let dir_out = d.path().join("curbs");
    let dout = dir_out.to_string_lossy().into_owned();
    let s = curbfuse_ok(
        d.path(),
        &[
            "lidar", "detect", "--in", &o, "--out", &dout, "--method", "ransac",
        ],
    );
    assert!(s.contains("2 scans"), "{s}");
    assert!(dir_out.join("000001.csv").is_file());

    let s = curbfuse_ok(
        d.path(),
        &[
            "lidar", "eval", "--data", &o, "--json", "e.json", "--plot", "e.png",
        ],
    );
    assert!(s.contains("SYNTHETIC"), "{s}");
    let j = read_json(&d.path().join("e.json"));
    assert_eq!(j["frames"], 2);
    assert_eq!(j["synthetic"], true);
    for m in ["igpr", "ransac"] {
        let f = j[m]["f"].as_f64().unwrap_or(-1.0);
        assert!((0.0..=1.0).contains(&f), "{m}: {f}");
    }
    assert!(j["by_scene"]["urban"]["igpr"]["precision"].is_number());
    assert!(j["by_scene"]["highway"]["ransac"]["recall"].is_number());
    assert!(j["points_per_s"].as_f64().unwrap_or(0.0) > 0.0);
    assert!(d.path().join("e.png").is_file());
}

#[test]
fn residential_streets_are_simulated_and_scored_as_their_own_family() {
    let d = tempdir();
    let mut args = vec![
        "lidar",
        "simulate",
        "--out",
        "res",
        "--frames",
        "2",
        "--seed",
        "5",
        "--scene",
        "residential",
    ];
    args.extend(SMALL);
    let s = curbfuse_ok(d.path(), &args);
    assert!(
        s.contains("2 synthetic frames (0 urban, 0 highway, 2 residential)"),
        "{s}"
    );
    let truth = read_json(&d.path().join("res/truth/000000.json"));
    assert_eq!(truth["scene"], "residential");
    curbfuse_ok(
        d.path(),
        &["lidar", "eval", "--data", "res", "--json", "e.json"],
    );
    let j = read_json(&d.path().join("e.json"));
    assert_eq!(j["frames"], 2);
    let f = j["by_scene"]["residential"]["igpr"]["f"]
        .as_f64()
        .unwrap_or(-1.0);
    assert!((0.0..=1.0).contains(&f), "{j}");
    assert!(j["by_scene"]["urban"].is_null(), "{j}");
}

#[test]
fn bad_scans_exit_2_with_the_reason() {
    let d = tempdir();
    write(&d.path().join("t.bin"), [0u8; 16 * 2 + 3]);
    let e = curbfuse_fails(d.path(), &["lidar", "detect", "--in", "t.bin"], 2);
    assert!(
        e.contains("t.bin") && e.contains("truncated record 2"),
        "{e}"
    );
    write(&d.path().join("f.csv"), "x,y,z\n1,2,-1.7\n1,2\n");
    let e = curbfuse_fails(d.path(), &["lidar", "detect", "--in", "f.csv"], 2);
    assert!(
        e.contains("f.csv:3") && e.contains("wrong field count"),
        "{e}"
    );
    let e = curbfuse_fails(d.path(), &["lidar", "eval", "--data", "missing"], 2);
    assert!(e.contains("missing"), "{e}");
    let out = curbfuse(
        d.path(),
        &["lidar", "simulate", "--out", "x", "--frames", "0"],
    );
    assert_eq!(out.status.code(), Some(2));
}

#[test]
fn simulate_writes_the_sensor_it_is_given() {
    // A VLP-16 at 0.9 m: its 16-laser table and 0.2° step, which detect then recognises.
    let d = tempdir();
    let s = curbfuse_ok(
        d.path(),
        &[
            "lidar",
            "simulate",
            "--out",
            "v",
            "--frames",
            "1",
            "--scene",
            "urban",
            "--sensor",
            "vlp-16",
            "--mount-height-m",
            "0.9",
        ],
    );
    assert!(s.contains("1 synthetic frames"), "{s}");
    let so = curbfuse_ok(
        d.path(),
        &[
            "lidar",
            "detect",
            "--in",
            "v/velodyne/000000.bin",
            "--out",
            "o.csv",
        ],
    );
    assert!(
        so.contains("16 rings from scan order") && so.contains("sensor vlp-16 (detected)"),
        "{so}"
    );
    let manifest = read_json(&d.path().join("v/scenes.json"));
    assert_eq!(manifest["mount_height_m"].as_f64(), Some(0.9), "{manifest}");
    assert_eq!(
        manifest["azimuth_step_deg"].as_f64(),
        Some(0.2),
        "{manifest}"
    );
    assert_eq!(manifest["elevation_deg"].as_array().map(Vec::len), Some(16));
    // What simulate cannot honour is refused, not ignored.
    for (args, says) in [
        (vec!["--sensor", "vlp-16", "--lasers", "16"], "--lasers"),
        (vec!["--params", "p.toml"], "--params"),
        (vec!["--roll-deg", "2"], "--roll-deg"),
        (vec!["--mount-height-m", "0"], "--mount-height-m"),
    ] {
        let mut a = vec!["lidar", "simulate", "--out", "w", "--frames", "1"];
        a.extend(args);
        let e = curbfuse_fails(d.path(), &a, 2);
        assert!(e.contains(says), "{a:?}: {e}");
    }
}

#[test]
fn a_directory_leaves_its_reference_csvs_out() {
    // A scan CSV and a reference CSV (`--reference`'s `index` column) side by side.
    let d = tempdir();
    let dir = d.path().join("scans");
    std::fs::create_dir_all(&dir).unwrap();
    let mut s = String::from("x,y,z\n");
    for i in 0..200 {
        let a = i as f64 * 0.0314;
        s.push_str(&format!("{},{},-1.73\n", 8.0 * a.cos(), 8.0 * a.sin()));
    }
    write(&dir.join("a.csv"), s);
    write(
        &dir.join("a_ref.csv"),
        "index,x,y,z,kind\n3,1,2,-1.7,road_side\n",
    );
    let so = curbfuse_ok(
        d.path(),
        &["lidar", "detect", "--data", "scans", "--out", "curbs"],
    );
    assert!(
        so.contains("1 scans") && so.contains("a_ref.csv left out"),
        "{so}"
    );
    assert!(d.path().join("curbs/a.csv").is_file());
    assert!(!d.path().join("curbs/a_ref.csv").exists());
    let so = curbfuse_ok(
        d.path(),
        &["bench", "lidar", "--data", "scans", "--reps", "1"],
    );
    assert!(
        so.contains("on 1 scans") && so.contains("a_ref.csv left out"),
        "{so}"
    );
}

#[test]
fn csv_with_nan_is_read_and_counted() {
    let d = tempdir();
    let mut s = String::from("x,y,z,intensity\n");
    for i in 0..200 {
        let a = i as f64 * 0.0314;
        s.push_str(&format!("{},{},-1.73,1\n", 8.0 * a.cos(), 8.0 * a.sin()));
    }
    s.push_str("nan,1,2,0\n");
    write(&d.path().join("n.csv"), s);
    let so = curbfuse_ok(
        d.path(),
        &["lidar", "detect", "--in", "n.csv", "--out", "o.csv"],
    );
    assert!(so.contains("200 points as CSV (1 NaN skipped"), "{so}");
}

#[test]
fn params_file_and_format_errors_exit_2_naming_the_file() {
    let d = tempdir();
    let defaults = curbfuse_ok(d.path(), &["lidar", "params"]);
    assert!(
        defaults.contains("[candidates]") && defaults.contains("max_height_m"),
        "{defaults}"
    );
    write(
        &d.path().join("p.toml"),
        defaults.replace("\nmax_height_m", "\nmax_heigth_m"),
    );
    // A nuScenes-like scan: 5 floats a point, a size that is a multiple of 16 too.
    let mut b = Vec::new();
    for i in 0..400 {
        let a = i as f32 * 0.0157;
        for v in [8.0 * a.cos(), 8.0 * a.sin(), -1.8, 100.0, (i % 32) as f32] {
            b.extend_from_slice(&v.to_le_bytes());
        }
    }
    write(&d.path().join("s.pcd.bin"), &b);
    let e = curbfuse_fails(
        d.path(),
        &[
            "lidar",
            "detect",
            "--data",
            "s.pcd.bin",
            "--params",
            "p.toml",
        ],
        2,
    );
    let line = defaults
        .lines()
        .position(|l| l.starts_with("max_height_m"))
        .unwrap()
        + 1;
    let want = format!("p.toml:{line}: key `candidates.max_heigth_m`: unknown parameter");
    assert!(e.contains(&want), "expected `{want}` in: {e}");
    let e = curbfuse_fails(
        d.path(),
        &[
            "lidar",
            "detect",
            "--data",
            "s.pcd.bin",
            "--format",
            "kitti",
        ],
        2,
    );
    assert!(e.contains("read as KITTI"), "{e}");
    let so = curbfuse_ok(
        d.path(),
        &["lidar", "detect", "--data", "s.pcd.bin", "--out", "o.csv"],
    );
    assert!(
        so.contains("400 points as nuScenes") && so.contains("intensity 0–255"),
        "{so}"
    );
}
