//! CLI tests: sim_cli — `curbfuse simulate` end to end.
use crate::util::{curbfuse, curbfuse_fails, curbfuse_ok, read, tempdir, write};

fn small_config(dir: &std::path::Path) -> std::path::PathBuf {
    let p = dir.join("small.toml");
    let text = "frames_per_session = 12\n[camera]\nwidth = 64\nheight = 64\n";
    write(&p, text);
    p
}

#[test]
fn simulate_writes_a_dataset() {
    let tmp = tempdir();
    let cfg = small_config(tmp.path());
    let out = tmp.path().join("ds");
    let cfg_s = cfg.to_string_lossy().into_owned();
    let out_s = out.to_string_lossy().into_owned();
    let stdout = curbfuse_ok(
        tmp.path(),
        &[
            "simulate", "--out", &out_s, "--frames", "30", "--seed", "4", "--config", &cfg_s,
        ],
    );
    assert!(stdout.contains("30 frames"), "{stdout}");
    let toml = read(&out.join("dataset.toml"));
    assert!(toml.contains("spec_version = 1"), "{toml}");
    assert!(toml.contains("channel_depression_deg"), "{toml}");
    let cam = read(&out.join("camera.csv"));
    let led = read(&out.join("leddar.csv"));
    let cam_header = cam.lines().next().unwrap_or_default();
    assert_eq!(
        cam_header,
        "path,label,session,timestamp_ms,split,scene,light,wet,surface,leaves,obstacle,blur"
    );
    let led_header: Vec<&str> = led.lines().next().unwrap_or_default().split(',').collect();
    assert_eq!(
        &led_header[..5],
        &["label", "session", "timestamp_ms", "split", "d01"]
    );
    assert!(led_header.contains(&"d16") && led_header.contains(&"a16"));
    assert_eq!(cam.lines().count(), 31);
    assert_eq!(led.lines().count(), 31);
    // 30 frames of 12 per walk = 3 sessions; both streams share sessions (paired).
    let sessions: std::collections::BTreeSet<&str> = cam
        .lines()
        .skip(1)
        .filter_map(|l| l.split(',').nth(2))
        .collect();
    assert_eq!(sessions.len(), 3, "{sessions:?}");
    let images = std::fs::read_dir(out.join("images")).unwrap().count();
    assert_eq!(images, 30);
    for l in cam.lines().skip(1) {
        let path = l.split(',').next().unwrap_or_default();
        let img = image::open(out.join(path)).expect(path);
        assert_eq!((img.width(), img.height()), (64, 64));
    }

    // The same seed again gives the same files; a non-empty dir needs --exist-ok.
    let err = curbfuse_fails(
        tmp.path(),
        &[
            "simulate", "--out", &out_s, "--frames", "30", "--seed", "4", "--config", &cfg_s,
        ],
        2,
    );
    assert!(err.contains("not empty"), "{err}");
    let out2 = tmp.path().join("ds2");
    let out2_s = out2.to_string_lossy().into_owned();
    curbfuse_ok(
        tmp.path(),
        &[
            "simulate",
            "--out",
            &out2_s,
            "--frames",
            "30",
            "--seed",
            "4",
            "--config",
            &cfg_s,
            "--threads",
            "1",
        ],
    );
    assert_eq!(read(&out2.join("leddar.csv")), led);
    assert_eq!(read(&out2.join("camera.csv")), cam);
}

#[test]
fn simulate_unpaired_uses_separate_sessions() {
    let tmp = tempdir();
    let cfg = small_config(tmp.path());
    let out = tmp.path().join("ds");
    let cfg_s = cfg.to_string_lossy().into_owned();
    let out_s = out.to_string_lossy().into_owned();
    curbfuse_ok(
        tmp.path(),
        &[
            "simulate",
            "--out",
            &out_s,
            "--frames",
            "20",
            "--config",
            &cfg_s,
            "--unpaired",
        ],
    );
    let cam = read(&out.join("camera.csv"));
    let led = read(&out.join("leddar.csv"));
    assert!(
        cam.lines()
            .skip(1)
            .all(|l| l.split(',').nth(2).is_some_and(|s| s.starts_with("cam")))
    );
    assert!(
        led.lines()
            .skip(1)
            .all(|l| l.split(',').nth(1).is_some_and(|s| s.starts_with("led")))
    );
}

#[test]
fn bad_config_exits_2_naming_the_key() {
    let tmp = tempdir();
    let out = tmp.path().join("ds");
    let out_s = out.to_string_lossy().into_owned();
    for (text, key) in [
        ("[camera]\nwidht = 64\n", "widht"),
        ("[camera]\nwidth = 2\n", "camera.width"),
        (
            "[leddar]\nchannel_depression_deg = [45.0, 50.0]\n",
            "leddar.channel_depression_deg",
        ),
        (
            "[scene]\ncurb_height_m = [0.3, 0.1]\n",
            "scene.curb_height_m",
        ),
        ("positive_fraction = \"half\"\n", "positive_fraction"),
    ] {
        let p = tmp.path().join("bad.toml");
        write(&p, text);
        let p_s = p.to_string_lossy().into_owned();
        let err = curbfuse_fails(
            tmp.path(),
            &[
                "simulate", "--out", &out_s, "--frames", "5", "--config", &p_s,
            ],
            2,
        );
        assert!(err.contains(key), "{text:?}: {err}");
        assert!(err.contains("bad.toml"), "{err}");
        assert!(!out.join("camera.csv").exists());
    }
    let err = curbfuse_fails(
        tmp.path(),
        &["simulate", "--out", &out_s, "--frames", "0"],
        2,
    );
    assert!(err.contains("--frames"), "{err}");
    let out = curbfuse(tmp.path(), &["simulate", "--out", &out_s]);
    assert_eq!(out.status.code(), Some(2), "clap: missing --frames");
}
