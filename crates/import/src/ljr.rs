//! The streams of a LeddarSDK `.ljr` record plus a folder of camera frames.
use std::path::Path;

use curb_data::ljr::read_ljr_recording;
use curb_data::{N_CHANNELS, Result};

use crate::build::{LeddarFrame, Streams};
use crate::camera::read_image_dir;

/// Read `ljr` (a 16-channel Leddar; distances beyond `max_range_m` are no echo) and the camera
/// frames of `images`. Returns the streams and the record for its counts.
pub fn ljr_streams(
    ljr: &Path,
    images: &Path,
    max_range_m: f64,
) -> Result<(Streams, curb_data::ljr::LjrRecording)> {
    let rec = read_ljr_recording(ljr, max_range_m)?;
    rec.require_16_channels(ljr)?;
    let leddar = rec
        .frames
        .iter()
        .map(|f| {
            let mut d = [None; N_CHANNELS];
            let mut a = [0.0f32; N_CHANNELS];
            d.copy_from_slice(&f.distances[..N_CHANNELS]);
            a.copy_from_slice(&f.amplitudes[..N_CHANNELS]);
            LeddarFrame {
                t_ms: f.timestamp_ms,
                distances: d,
                amplitudes: Some(a),
            }
        })
        .collect();
    let camera = read_image_dir(images)?;
    let stem = ljr
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "walk".into());
    Ok((
        Streams {
            camera,
            leddar,
            stem,
        },
        rec,
    ))
}
