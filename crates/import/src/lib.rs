//! Importing real walker recordings into walker-dataset v1: a LeddarSDK `.ljr` record plus a
//! folder of timestamped camera frames, or a ROS 2 bag (MCAP); frames labelled by time ranges
//! (or one label for the whole input), clocks aligned, the spec's pairing reported.
//! data_specs/import.md describes the inputs.

pub mod bag;
pub mod build;
pub mod camera;
pub mod labels;
pub mod ljr;

pub use build::{ClockAlign, ImportOptions, ImportReport, LeddarFrame, Streams, import};
pub use camera::{CameraFrame, ImageData, read_image_dir};
pub use labels::{LabelRange, Labelling, TimeLabels};
