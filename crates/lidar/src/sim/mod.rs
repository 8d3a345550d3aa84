//! Synthetic HDL-64E-like scans with ground truth. A seeded scene ([`generate`]; urban: curbs
//! 0.05–0.20 m over a crowned, tilted, hilly road, straight, curved or with an intersection,
//! parked cars, pedestrians, poles, trees, bushes, buildings; highway: wide road with 0.5–1.0 m
//! barriers and traffic; residential: an urban street whose curb is lowered at driveways and
//! kerb ramps, with a rough grass verge behind it, garden walls, hedges and more parked cars;
//! the model in [`scene`]) is ray-cast ([`raycast`]) for every laser
//! (elevation table) and azimuth step, with Gaussian range noise and random dropouts. Rings are
//! cast in parallel with per-ring seeds, so a frame is the same for any thread count;
//! [`dataset`] makes frames and writes them out. Every number computed from these scans is
//! synthetic.
pub mod dataset;
pub mod generate;
pub mod raycast;
pub mod scene;

pub use dataset::{
    Manifest, SceneMix, Truth, frame_seed, read_json, simulate_frame, write_dataset, write_json,
};
pub use generate::random_scene;
pub use raycast::{Frame, SensorModel, scan};
pub use scene::{
    HitKind, Lowered, Polyline, Scene, SceneKind, Shape, Strip, Verge, flat_one_curb, level,
};

#[cfg(test)]
mod tests;
