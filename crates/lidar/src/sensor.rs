//! Spinning-LiDAR sensor models (laser tables and azimuth steps of HDL-64E, HDL-32E, VLP-16,
//! VLP-32C, Ouster OS 64/128), detection of the model from a scan's rings, and the mounting
//! (height above the road, roll and pitch) estimated from the scan's ground.
use crate::cloud::{LaserTable, NO_RING, Point};
use crate::polar::floor_i32;

/// A sensor model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SensorKind {
    /// Velodyne HDL-64E: 64 lasers, +2° … −24.33° (KITTI).
    Hdl64e,
    /// Velodyne HDL-32E: 32 lasers, +10.67° … −30.67° in 1.33° steps (nuScenes).
    Hdl32e,
    /// Velodyne VLP-16 (Puck): 16 lasers, ±15° in 2° steps.
    Vlp16,
    /// Velodyne VLP-32C (Ultra Puck): 32 lasers, +15° … −25°, dense near the horizon.
    Vlp32c,
    /// Ouster OS1-64: 64 lasers, ±16.6° evenly spaced (nominal; units differ by a few tenths).
    Os64,
    /// Ouster OS1-128: 128 lasers, ±22.5° evenly spaced (nominal).
    Os128,
}

/// VLP-32C elevations, degrees, lowest first (Velodyne's data sheet).
const VLP32C_DEG: [f64; 32] = [
    -25.0, -15.639, -11.31, -8.843, -7.254, -6.148, -5.333, -4.667, -4.0, -3.667, -3.333, -3.0,
    -2.667, -2.333, -2.0, -1.667, -1.333, -1.0, -0.667, -0.333, 0.0, 0.333, 0.667, 1.0, 1.333,
    1.667, 2.333, 3.333, 4.667, 7.0, 10.333, 15.0,
];

impl SensorKind {
    /// Every model, in the order `--sensor` lists them.
    pub const ALL: [SensorKind; 6] = [
        SensorKind::Hdl64e,
        SensorKind::Hdl32e,
        SensorKind::Vlp16,
        SensorKind::Vlp32c,
        SensorKind::Os64,
        SensorKind::Os128,
    ];

    /// Name as `--sensor` spells it.
    pub fn name(self) -> &'static str {
        match self {
            SensorKind::Hdl64e => "hdl-64e",
            SensorKind::Hdl32e => "hdl-32e",
            SensorKind::Vlp16 => "vlp-16",
            SensorKind::Vlp32c => "vlp-32c",
            SensorKind::Os64 => "os-64",
            SensorKind::Os128 => "os-128",
        }
    }

    /// Parse a name (case and dashes ignored: `hdl64e`, `HDL-64E`, `vlp16`, …).
    pub fn parse(s: &str) -> Option<Self> {
        let k: String = s
            .chars()
            .filter(|c| c.is_ascii_alphanumeric())
            .collect::<String>()
            .to_ascii_lowercase();
        Self::ALL
            .into_iter()
            .find(|m| m.name().replace('-', "") == k)
    }

    /// The laser elevation table (ring 0 = lowest beam).
    pub fn table(self) -> LaserTable {
        match self {
            SensorKind::Hdl64e => LaserTable::hdl64e(),
            SensorKind::Hdl32e => LaserTable::uniform(32, -30.67, 10.67),
            SensorKind::Vlp16 => LaserTable::uniform(16, -15.0, 15.0),
            SensorKind::Vlp32c => LaserTable {
                elevation_deg: VLP32C_DEG.to_vec(),
            },
            SensorKind::Os64 => LaserTable::uniform(64, -16.6, 16.6),
            SensorKind::Os128 => LaserTable::uniform(128, -22.5, 22.5),
        }
    }

    /// Horizontal angle between two returns of one laser at 10 Hz, degrees (Ouster: 1024
    /// columns a turn).
    pub fn azimuth_step_deg(self) -> f64 {
        match self {
            SensorKind::Hdl64e => 0.17,
            SensorKind::Hdl32e => 0.16,
            SensorKind::Vlp16 | SensorKind::Vlp32c => 0.2,
            SensorKind::Os64 | SensorKind::Os128 => 0.35,
        }
    }

    /// The model whose laser table best matches the rings of `points` (median elevation per
    /// ring, after removing a common offset that a tilted mount adds), or `None` when no table
    /// comes within 0.6° per ring or the scan has fewer than 8 rings. A scan may lack its
    /// highest lasers (nothing above the horizon returned); the table is matched from its
    /// lowest beam up.
    pub fn detect(points: &[Point]) -> Option<SensorKind> {
        let el = ring_elevations(points);
        let rings = el.last().map_or(0, |e| e.0 + 1);
        if el.len() < 8 {
            return None;
        }
        let mut best: Option<(f64, SensorKind)> = None;
        for kind in Self::ALL {
            let t = kind.table().elevation_deg;
            if t.len() < rings || t.len() > rings + rings / 8 {
                continue;
            }
            let d: Vec<f64> = el.iter().map(|&(r, e)| e - t[r]).collect();
            let mut s = d.clone();
            s.sort_by(f64::total_cmp);
            let off = s[s.len() / 2];
            let mut r: Vec<f64> = d.iter().map(|v| (v - off).abs()).collect();
            r.sort_by(f64::total_cmp);
            let cost = r[r.len() / 2] + 0.2 * r[r.len() * 9 / 10];
            if best.is_none_or(|b| cost < b.0) {
                best = Some((cost, kind));
            }
        }
        best.filter(|b| b.0 <= 0.6).map(|b| b.1)
    }
}

/// (ring, median elevation in degrees) of each ring that holds points, lowest ring first.
fn ring_elevations(points: &[Point]) -> Vec<(usize, f64)> {
    let n = points
        .iter()
        .filter(|p| p.ring != NO_RING)
        .map(|p| p.ring as usize + 1)
        .max()
        .unwrap_or(0);
    let mut by: Vec<Vec<f32>> = vec![Vec::new(); n];
    for p in points.iter().filter(|p| p.ring != NO_RING) {
        by[p.ring as usize].push(crate::cloud::rings::elevation_deg(p));
    }
    by.into_iter()
        .enumerate()
        .filter(|(_, v)| v.len() >= 5)
        .map(|(r, mut v)| {
            let k = v.len() / 2;
            (r, *v.select_nth_unstable_by(k, f32::total_cmp).1 as f64)
        })
        .collect()
}

/// The sensor's mounting over the road: height and tilt of the sensor frame.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Mount {
    /// Height of the sensor above the ground plane, metres.
    pub height_m: f64,
    /// Rotation about the forward axis, degrees (positive: left side down, so the ground on
    /// the left looks higher).
    pub roll_deg: f64,
    /// Rotation about the left axis, degrees (positive: nose up, so the ground ahead looks
    /// lower).
    pub pitch_deg: f64,
    /// Ground cells the fit used (0 when given, not estimated).
    pub ground_cells: usize,
    /// Slope of the ground at the vehicle left after levelling by roll and pitch (dz/dx,
    /// dz/dy): the estimate's own slope when its tilt is too small to level.
    pub slope: [f64; 2],
}

impl Mount {
    /// A level mount at `height_m`.
    pub fn level(height_m: f64) -> Self {
        Mount {
            height_m,
            roll_deg: 0.0,
            pitch_deg: 0.0,
            ground_cells: 0,
            slope: [0.0, 0.0],
        }
    }

    /// The ground slope of `est` that this mount's roll and pitch do not level out (all of it
    /// when this mount is level, none when it is `est` itself).
    pub fn with_residual_slope(mut self, est: Option<&Mount>) -> Self {
        if let Some(e) = est
            && self.tilt_deg() == 0.0
        {
            let b = e.roll_deg.to_radians().tan();
            let a = -e.pitch_deg.to_radians().tan() * (1.0 + b * b).sqrt();
            self.slope = [a, b];
        }
        self
    }

    /// Tilt (the larger of roll and pitch), degrees.
    pub fn tilt_deg(&self) -> f64 {
        self.roll_deg.abs().max(self.pitch_deg.abs())
    }

    /// Rotate `points` into the levelled frame (the ground plane horizontal), in place.
    pub fn level_points(&self, points: &mut [Point]) {
        if self.tilt_deg() == 0.0 {
            return;
        }
        // The ground normal in the sensor frame is R·ẑ with R = Rx(roll)·Ry(pitch); its
        // inverse Ry(−pitch)·Rx(−roll) levels the points.
        let (sr, cr) = self.roll_deg.to_radians().sin_cos();
        let (sp, cp) = self.pitch_deg.to_radians().sin_cos();
        for p in points {
            let (x, y, z) = (p.x as f64, p.y as f64, p.z as f64);
            // Rx(−roll)
            let (y1, z1) = (cr * y + sr * z, -sr * y + cr * z);
            // Ry(−pitch)
            let (x2, z2) = (cp * x - sp * z1, sp * x + cp * z1);
            p.x = x2 as f32;
            p.y = y1 as f32;
            p.z = z2 as f32;
        }
    }
}

/// Estimate the mounting from the ground near the vehicle (the road it stands on, not the
/// terrain farther out): the lowest return of each 1 m cell within 2–8 m,
/// the plane holding most of those cells with few below it (RANSAC, tilt at most 15°), refitted by least squares
/// over its cells. Returns more than 4 m + 10 % of the range below the sensor are spurious
/// and skipped; raised sidewalks hold fewer cells than the road and are left out. `None` with fewer than 20 ground cells.
pub fn estimate_mount(points: &[Point]) -> Option<Mount> {
    const HALF: i32 = 8;
    let side = (2 * HALF) as usize;
    let mut low = vec![f32::INFINITY; side * side];
    for p in points {
        let r2 = p.x * p.x + p.y * p.y;
        // Returns more than 4 m (plus 10 % of the range) below the sensor are spurious (no
        // vehicle mount is that high, no road that steep) and would hide the ground of their
        // cell.
        if !(4.0..64.0).contains(&r2) || p.z < -4.0 - 0.1 * r2.sqrt() {
            continue;
        }
        let (i, j) = (floor_i32(p.x) + HALF, floor_i32(p.y) + HALF);
        if (0..2 * HALF).contains(&i) && (0..2 * HALF).contains(&j) {
            let k = i as usize * side + j as usize;
            low[k] = low[k].min(p.z);
        }
    }
    let cells: Vec<(f64, f64, f64)> = low
        .iter()
        .enumerate()
        .filter(|(_, z)| z.is_finite())
        .map(|(k, &z)| {
            let (i, j) = ((k / side) as i32 - HALF, (k % side) as i32 - HALF);
            (i as f64 + 0.5, j as f64 + 0.5, z as f64)
        })
        .collect();
    if cells.len() < 20 {
        return None;
    }
    // The ground is the largest plane among the cells with few cells below it: planes through
    // three cells (a fixed pseudo-random sequence, so the estimate is reproducible), nearly
    // level ones only, scored by the cells within 5 cm less those more than 10 cm below;
    // then least squares over its cells at 8 and 5 cm.
    let mut state = 0x9E37_79B9_7F4A_7C15u64;
    let mut next = |n: usize| {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state % n as u64) as usize
    };
    // The ground is also the lowest surface: cells well below a plane count against it.
    let score = |(a, b, c): (f64, f64, f64), tol: f64| {
        let (mut on, mut below) = (0i64, 0i64);
        for (x, y, z) in &cells {
            let e = z - (a * x + b * y + c);
            if e.abs() <= tol {
                on += 1;
            } else if e < -2.0 * tol {
                below += 1;
            }
        }
        on - below
    };
    let max_slope = 15f64.to_radians().tan();
    let mut best: Option<((f64, f64, f64), i64)> = None;
    for _ in 0..300 {
        let t = [
            &cells[next(cells.len())],
            &cells[next(cells.len())],
            &cells[next(cells.len())],
        ];
        let Some(pl) = fit_plane(&t) else { continue };
        if pl.0.hypot(pl.1) > max_slope || pl.2 > -0.1 {
            continue;
        }
        let s = score(pl, 0.05);
        if best.is_none_or(|b| s > b.1) {
            best = Some((pl, s));
        }
    }
    let (mut plane, _) = best?;
    let mut used = 0;
    for tol in [0.08, 0.05] {
        let (a, b, c) = plane;
        let sel: Vec<&(f64, f64, f64)> = cells
            .iter()
            .filter(|(x, y, z)| (z - (a * x + b * y + c)).abs() <= tol)
            .collect();
        if sel.len() < 20 {
            return None;
        }
        used = sel.len();
        plane = fit_plane(&sel)?;
    }
    let (a, b, c) = plane;
    let norm = (a * a + b * b + 1.0).sqrt();
    // The normal (−a, −b, 1)/norm equals Rx(roll)·Ry(pitch)·ẑ = (sin p, −sin r cos p,
    // cos r cos p).
    let roll = b.atan().to_degrees();
    let pitch = (-a / (1.0 + b * b).sqrt()).atan().to_degrees();
    // Lowest returns sit below the surface by the range noise: raise the plane by the median
    // residual of all near returns within 10 cm of it.
    let mut res: Vec<f32> = points
        .iter()
        .filter(|p| {
            let r2 = p.x * p.x + p.y * p.y;
            (4.0..64.0).contains(&r2)
        })
        .map(|p| p.z - (a * p.x as f64 + b * p.y as f64 + c) as f32)
        .filter(|e| e.abs() <= 0.1)
        .collect();
    let lift = if res.len() >= 50 {
        let k = res.len() / 2;
        *res.select_nth_unstable_by(k, f32::total_cmp).1 as f64
    } else {
        0.0
    };
    let c = c + lift.clamp(0.0, 0.05);
    let m = Mount {
        height_m: -c / norm,
        roll_deg: roll,
        pitch_deg: pitch,
        ground_cells: used,
        slope: [0.0, 0.0],
    };
    (m.height_m > 0.1 && m.tilt_deg() <= 15.0).then_some(m)
}

/// Least-squares plane z = a x + b y + c.
fn fit_plane(pts: &[&(f64, f64, f64)]) -> Option<(f64, f64, f64)> {
    let mut m = [[0f64; 3]; 3];
    let mut v = [0f64; 3];
    for &&(x, y, z) in pts {
        let r = [x, y, 1.0];
        for i in 0..3 {
            for j in 0..3 {
                m[i][j] += r[i] * r[j];
            }
            v[i] += r[i] * z;
        }
    }
    // Cramer's rule on the 3×3 normal equations.
    let det = |m: &[[f64; 3]; 3]| {
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
            - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    };
    let d = det(&m);
    if d.abs() < 1e-9 {
        return None;
    }
    let mut sol = [0f64; 3];
    for (k, s) in sol.iter_mut().enumerate() {
        let mut mk = m;
        for i in 0..3 {
            mk[i][k] = v[i];
        }
        *s = det(&mk) / d;
    }
    Some((sol[0], sol[1], sol[2]))
}

/// A test scan: 50 returns of every laser of `table` from a wall 20 m around, over 5 rad of
/// azimuth, the elevations shifted by `tilt_deg`.
#[cfg(test)]
pub(crate) fn laser_wall(table: &LaserTable, tilt_deg: f64) -> Vec<Point> {
    table
        .elevation_deg
        .iter()
        .enumerate()
        .flat_map(|(ring, e)| {
            let el = (e + tilt_deg).to_radians();
            (0..50).map(move |k| {
                let az = k as f64 * 0.1;
                Point {
                    x: (20.0 * el.cos() * az.cos()) as f32,
                    y: (20.0 * el.cos() * az.sin()) as f32,
                    z: (20.0 * el.sin()) as f32,
                    intensity: 0.0,
                    ring: ring as u16,
                }
            })
        })
        .collect()
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    /// A ground plane seen by `kind` mounted `h` high and tilted, with a raised sidewalk and
    /// a few spurious returns 20 m below the ground.
    fn ground_scan(kind: SensorKind, h: f64, roll: f64, pitch: f64) -> Vec<Point> {
        let t = kind.table();
        let mut pts = Vec::new();
        for (ring, e) in t.elevation_deg.iter().enumerate() {
            let el = e.to_radians();
            if el >= -0.01 {
                continue;
            }
            for k in 0..900 {
                let az = std::f64::consts::TAU * k as f64 / 900.0;
                let r = h / (-el).tan();
                if r > 60.0 {
                    continue;
                }
                let (x, y) = (r * az.cos(), r * az.sin());
                let z = if y > 6.0 { -h + 0.15 } else { -h };
                pts.push(Point {
                    x: x as f32,
                    y: y as f32,
                    z: if k % 97 == 0 { -22.0 } else { z as f32 },
                    intensity: 0.0,
                    ring: ring as u16,
                });
            }
        }
        // Into the frame of the tilted sensor: P_s = Rx(roll)·Ry(pitch)·P_level.
        let (sr, cr) = roll.to_radians().sin_cos();
        let (sp, cp) = pitch.to_radians().sin_cos();
        for p in &mut pts {
            let (x, y, z) = (p.x as f64, p.y as f64, p.z as f64);
            let (x1, z1) = (cp * x + sp * z, -sp * x + cp * z);
            let (y2, z2) = (cr * y - sr * z1, sr * y + cr * z1);
            p.x = x1 as f32;
            p.y = y2 as f32;
            p.z = z2 as f32;
        }
        pts
    }

    #[test]
    fn mount_height_and_tilt_recovered_from_the_ground() {
        for (kind, h, roll, pitch) in [
            (SensorKind::Hdl64e, 1.73, 0.0, 0.0),
            (SensorKind::Vlp16, 0.9, 1.5, -3.0),
            (SensorKind::Hdl32e, 2.05, -2.0, 1.0),
        ] {
            let pts = ground_scan(kind, h, roll, pitch);
            let m = estimate_mount(&pts).unwrap();
            assert!((m.height_m - h).abs() < 0.05, "{kind:?}: {m:?}");
            assert!((m.roll_deg - roll).abs() < 0.3, "{kind:?}: {m:?}");
            assert!((m.pitch_deg - pitch).abs() < 0.3, "{kind:?}: {m:?}");
            let mut lv = pts.clone();
            m.level_points(&mut lv);
            let flat = lv.iter().filter(|p| (p.z as f64 + h).abs() < 0.05).count();
            assert!(flat * 2 > lv.len(), "{kind:?}: {flat} of {}", lv.len());
        }
    }

    #[test]
    fn sensor_detected_from_its_rings() {
        for kind in SensorKind::ALL {
            // Tilted by 1° (all elevations shifted).
            let pts = laser_wall(&kind.table(), 1.0);
            assert_eq!(SensorKind::detect(&pts), Some(kind), "{kind:?}");
            assert_eq!(SensorKind::parse(kind.name()), Some(kind));
        }
        assert_eq!(SensorKind::parse("HDL64E"), Some(SensorKind::Hdl64e));
        assert_eq!(SensorKind::parse("lux"), None);
    }
}
