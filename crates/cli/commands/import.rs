//! `curbfuse import`: build a walker-dataset v1 directory from a real recording: a LeddarSDK
//! `.ljr` plus a folder of timestamped camera frames, or a ROS 2 bag (MCAP). Logic in
//! curb-import; data_specs/import.md describes the inputs.
use std::path::PathBuf;

use anyhow::Context;
use curb_data::{Label, LeddarGeometry};
use curb_import::bag::{BagOptions, bag_streams, list_bag};
use curb_import::ljr::ljr_streams;
use curb_import::{ClockAlign, ImportOptions, Labelling, TimeLabels, import};

use crate::bad_input;
use crate::progress::Progress;

/// Arguments of `curbfuse import`.
#[derive(Debug, clap::Args)]
pub(crate) struct Args {
    /// LeddarSDK record (.ljr) of the walk; needs --images.
    #[arg(long, conflicts_with = "bag")]
    pub(crate) ljr: Option<PathBuf>,
    /// Folder of camera frames named `<ms>.png`/`<ms>.jpg`, or holding a frames.csv
    /// (path,timestamp_ms).
    #[arg(long, requires = "ljr")]
    pub(crate) images: Option<PathBuf>,
    /// ROS 2 bag in MCAP; needs --camera-topic and --leddar-topic (or --list).
    #[arg(long)]
    pub(crate) bag: Option<PathBuf>,
    /// List the bag's topics, message types and counts, and stop.
    #[arg(long, requires = "bag")]
    pub(crate) list: bool,
    /// Camera topic of the bag (sensor_msgs/msg/Image or CompressedImage).
    #[arg(long, requires = "bag")]
    pub(crate) camera_topic: Option<String>,
    /// Leddar topic of the bag (sensor_msgs/msg/PointCloud2 of the LeddarSDK ROS driver, or a
    /// 16-range sensor_msgs/msg/LaserScan).
    #[arg(long, requires = "bag")]
    pub(crate) leddar_topic: Option<String>,
    /// LaserScan range meaning no echo besides 0, inf, NaN and values outside
    /// [range_min, range_max], metres.
    #[arg(long)]
    pub(crate) no_echo_range: Option<f32>,
    /// Labels by time (CSV session,start_ms,end_ms,label[,tags]; camera clock).
    #[arg(long, conflicts_with = "label")]
    pub(crate) labels: Option<PathBuf>,
    /// One label for every frame of the input.
    #[arg(long, value_parser = ["positive", "negative"])]
    pub(crate) label: Option<String>,
    /// Session of the frames (default: the labels' sessions, else the input's file stem).
    #[arg(long)]
    pub(crate) session: Option<String>,
    /// Milliseconds added to Leddar times to put them on the camera clock (default: an LJR's
    /// first frame is aligned with the first camera frame; a bag's clocks are the same).
    #[arg(long, allow_hyphen_values = true)]
    pub(crate) leddar_offset_ms: Option<i64>,
    /// Synchronized-pairing tolerance of the report, milliseconds.
    #[arg(long, default_value_t = curb_data::pairing::DEFAULT_TOLERANCE_MS)]
    pub(crate) tolerance_ms: i64,
    /// Farther Leddar distances are no echo, metres (written to dataset.toml).
    #[arg(long, default_value_t = 50.0)]
    pub(crate) max_range_m: f64,
    /// Leddar height above the pavement, metres (a new dataset's dataset.toml).
    #[arg(long)]
    pub(crate) mount_height_m: Option<f64>,
    /// The 16 channel depression angles, degrees below horizontal, comma-separated.
    #[arg(long, value_delimiter = ',', num_args = 16)]
    pub(crate) channel_depression_deg: Option<Vec<f64>>,
    /// Name of a new dataset (default: the output folder's name).
    #[arg(long)]
    pub(crate) name: Option<String>,
    /// Output dataset directory.
    #[arg(long, required_unless_present = "list")]
    pub(crate) out: Option<PathBuf>,
    /// Add to the dataset in an existing output directory (new sessions only).
    #[arg(long)]
    pub(crate) exist_ok: bool,
}

/// Run the command.
pub(crate) fn run(args: Args) -> anyhow::Result<()> {
    if let (Some(bag), true) = (&args.bag, args.list) {
        let topics = list_bag(bag)?;
        outln!("{:<40} {:<36} {:>8}", "topic", "type", "messages")?;
        for t in topics {
            outln!("{:<40} {:<36} {:>8}", t.topic, t.schema, t.messages)?;
        }
        return Ok(());
    }
    let Some(out) = &args.out else {
        return Err(bad_input(anyhow::anyhow!("--out DIR is required")));
    };
    let labelling = match (&args.labels, args.label.as_deref()) {
        (Some(p), _) => Labelling::Ranges(TimeLabels::read(p)?),
        (None, Some(l)) => Labelling::Whole(
            Label::parse(l).ok_or_else(|| bad_input(anyhow::anyhow!("--label {l}")))?,
        ),
        (None, None) => {
            return Err(bad_input(anyhow::anyhow!(
                "give --labels FILE (time ranges) or --label positive|negative"
            )));
        }
    };
    if args.max_range_m.is_nan() || args.max_range_m <= 0.0 {
        return Err(bad_input(anyhow::anyhow!(
            "--max-range-m must be > 0, got {}",
            args.max_range_m
        )));
    }
    let mut geometry = LeddarGeometry {
        max_range_m: args.max_range_m,
        ..LeddarGeometry::default()
    };
    if let Some(h) = args.mount_height_m {
        geometry.mount_height_m = h;
    }
    if let Some(d) = &args.channel_depression_deg {
        geometry.channel_depression_deg = d.clone();
    }
    let (streams, align, source) = match (&args.ljr, &args.bag) {
        (Some(ljr), _) => {
            let Some(images) = &args.images else {
                return Err(bad_input(anyhow::anyhow!(
                    "--ljr needs --images DIR (the camera frames of the walk)"
                )));
            };
            let (s, rec) = ljr_streams(ljr, images, args.max_range_m)?;
            let source = format!(
                "{}: {} Leddar frames ({}, {} states-only frames, {} configuration changes), \
                 {}: {} camera frames",
                ljr.display(),
                rec.frames.len(),
                curb_data::ljr::describe_device(rec.header.devicetype),
                rec.states_only_frames,
                rec.property_changes,
                images.display(),
                s.camera.len()
            );
            let align = args
                .leddar_offset_ms
                .map_or(ClockAlign::FirstFrames, ClockAlign::Offset);
            (s, align, source)
        }
        (None, Some(bag)) => {
            let (Some(ct), Some(lt)) = (&args.camera_topic, &args.leddar_topic) else {
                return Err(bad_input(anyhow::anyhow!(
                    "--bag needs --camera-topic and --leddar-topic (see --list)"
                )));
            };
            let opts = BagOptions {
                camera_topic: ct.clone(),
                leddar_topic: lt.clone(),
                max_range_m: args.max_range_m,
                no_echo_range: args.no_echo_range,
            };
            let s = bag_streams(bag, &opts)?;
            let source = format!(
                "{}: {} camera frames on {ct}, {} Leddar frames on {lt}",
                bag.display(),
                s.camera.len(),
                s.leddar.len()
            );
            (
                s,
                ClockAlign::Offset(args.leddar_offset_ms.unwrap_or(0)),
                source,
            )
        }
        (None, None) => {
            return Err(bad_input(anyhow::anyhow!(
                "give a recording: --ljr FILE --images DIR, or --bag FILE"
            )));
        }
    };
    outln!("read {source}")?;
    let opts = ImportOptions {
        labelling,
        session: args.session.clone(),
        align,
        tolerance_ms: args.tolerance_ms,
        geometry,
        name: args.name.clone(),
        exist_ok: args.exist_ok,
    };
    let mut bar = Progress::new("import", streams.camera.len() as u64);
    let report = import(&streams, out, &opts, &mut |done, _| bar.set(done, ""))
        .with_context(|| format!("import into {}", out.display()))?;
    let secs = bar.finish();
    out!("{report}")?;
    outln!(
        "import: {} {} in {secs:.1} s; next: curbfuse check --data {}",
        if report.merged { "added to" } else { "wrote" },
        out.display(),
        out.display()
    )?;
    Ok(())
}
