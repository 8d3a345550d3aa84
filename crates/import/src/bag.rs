//! ROS 2 bags in MCAP: camera frames from `sensor_msgs/msg/Image` (mono8, rgb8, bgr8) or
//! `sensor_msgs/msg/CompressedImage` (JPEG, PNG), Leddar frames from the LeddarSDK ROS driver's
//! `sensor_msgs/msg/PointCloud2` (fields `indices`, `distances`, `amplitudes`, `flags`) or a
//! 16-range `sensor_msgs/msg/LaserScan`. Messages are CDR-encoded (decoded here, see [`Cdr`]);
//! a frame's time is its header stamp. Errors name the topic and the message's 0-based index
//! on it.
use std::collections::BTreeMap;
use std::path::Path;

use curb_data::{Error, N_CHANNELS, Result};
use curb_fs::AtPath;

use crate::build::{LeddarFrame, Streams};
use crate::camera::{CameraFrame, ImageData};

/// One topic of a bag, as `--list` prints it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TopicInfo {
    /// Topic name.
    pub topic: String,
    /// Schema (message type) name, e.g. `sensor_msgs/msg/Image`.
    pub schema: String,
    /// Message encoding (`cdr` for ROS 2).
    pub encoding: String,
    /// Messages on the topic.
    pub messages: usize,
}

/// Options of [`bag_streams`].
#[derive(Debug, Clone)]
pub struct BagOptions {
    /// The camera topic.
    pub camera_topic: String,
    /// The Leddar topic.
    pub leddar_topic: String,
    /// Farther distances are no echo, metres.
    pub max_range_m: f64,
    /// A LaserScan range that means no echo (besides 0, inf, NaN and out of
    /// [range_min, range_max]), metres.
    pub no_echo_range: Option<f32>,
}

/// The messages of the bag at `path` in file order, streamed (the file is never held whole).
fn messages(path: &Path) -> Result<mcap::io::MessageReader<std::io::BufReader<std::fs::File>>> {
    let f = std::fs::File::open(path).at(path)?;
    Ok(mcap::io::MessageReader::new(std::io::BufReader::new(f)))
}

fn mcap_err(path: &Path, e: mcap::McapError) -> Error {
    Error::Dataset {
        path: path.to_path_buf(),
        message: format!("not a readable MCAP file: {e}"),
    }
}

/// The topics of the bag at `path` with their types and message counts.
pub fn list_bag(path: &Path) -> Result<Vec<TopicInfo>> {
    let mut topics: BTreeMap<String, TopicInfo> = BTreeMap::new();
    for m in messages(path)? {
        let m = m.map_err(|e| mcap_err(path, e))?;
        let t = topics
            .entry(m.channel.topic.clone())
            .or_insert_with(|| TopicInfo {
                topic: m.channel.topic.clone(),
                schema: m
                    .channel
                    .schema
                    .as_ref()
                    .map(|s| s.name.clone())
                    .unwrap_or_default(),
                encoding: m.channel.message_encoding.clone(),
                messages: 0,
            });
        t.messages += 1;
    }
    Ok(topics.into_values().collect())
}

/// Camera message types accepted.
const IMAGE: &str = "sensor_msgs/msg/Image";
const COMPRESSED: &str = "sensor_msgs/msg/CompressedImage";
/// Leddar message types accepted.
const CLOUD: &str = "sensor_msgs/msg/PointCloud2";
const SCAN: &str = "sensor_msgs/msg/LaserScan";

/// Read the camera and Leddar streams of the bag at `path`.
pub fn bag_streams(path: &Path, opts: &BagOptions) -> Result<Streams> {
    let mut camera = Vec::new();
    let mut leddar = Vec::new();
    let mut cam_i = 0usize;
    let mut led_i = 0usize;
    let mut seen: BTreeMap<String, String> = BTreeMap::new();
    for m in messages(path)? {
        let m = m.map_err(|e| mcap_err(path, e))?;
        let topic = &m.channel.topic;
        let schema = m
            .channel
            .schema
            .as_ref()
            .map(|s| s.name.clone())
            .unwrap_or_default();
        seen.entry(topic.clone()).or_insert_with(|| schema.clone());
        let is_cam = *topic == opts.camera_topic;
        let is_led = *topic == opts.leddar_topic;
        if !is_cam && !is_led {
            continue;
        }
        let index = if is_cam { cam_i } else { led_i };
        let err = |field: &str, message: String| Error::Message {
            path: path.to_path_buf(),
            topic: topic.clone(),
            index,
            field: field.to_string(),
            message,
        };
        if m.channel.message_encoding != "cdr" {
            return Err(err(
                "encoding",
                format!(
                    "message encoding `{}`; ROS 2 bags use `cdr`",
                    m.channel.message_encoding
                ),
            ));
        }
        let cdr = |field: &'static str| {
            let topic = topic.clone();
            move |e: CdrError| Error::Message {
                path: path.to_path_buf(),
                topic,
                index,
                field: field.to_string(),
                message: e.0,
            }
        };
        if is_cam {
            let frame = match schema.as_str() {
                IMAGE => decode_image(&m.data).map_err(cdr("data"))?,
                COMPRESSED => decode_compressed(&m.data).map_err(cdr("data"))?,
                other => {
                    return Err(err(
                        "type",
                        format!("the camera topic carries `{other}`, not {IMAGE} or {COMPRESSED}"),
                    ));
                }
            };
            let (t_ms, image) = frame;
            camera.push(CameraFrame {
                t_ms,
                image,
                origin: format!("{} {topic} message {index}", path.display()),
            });
            cam_i += 1;
        } else {
            let f = match schema.as_str() {
                CLOUD => decode_cloud(&m.data, opts.max_range_m).map_err(cdr("data"))?,
                SCAN => decode_scan(&m.data, opts).map_err(cdr("ranges"))?,
                other => {
                    return Err(err(
                        "type",
                        format!("the Leddar topic carries `{other}`, not {CLOUD} or {SCAN}"),
                    ));
                }
            };
            if let Some(prev) = leddar.last().map(|p: &LeddarFrame| p.t_ms)
                && f.t_ms <= prev
            {
                return Err(err(
                    "header.stamp",
                    format!(
                        "Leddar frame times must increase: {} ms after {prev} ms",
                        f.t_ms
                    ),
                ));
            }
            leddar.push(f);
            led_i += 1;
        }
    }
    for (t, what) in [
        (&opts.camera_topic, "camera"),
        (&opts.leddar_topic, "Leddar"),
    ] {
        if !seen.contains_key(t) {
            let have: Vec<String> = seen.iter().map(|(k, v)| format!("{k} ({v})")).collect();
            return Err(Error::Message {
                path: path.to_path_buf(),
                topic: t.clone(),
                index: 0,
                field: "topic".into(),
                message: format!(
                    "the {what} topic is not in the bag; it has: {}",
                    if have.is_empty() {
                        "no messages".into()
                    } else {
                        have.join(", ")
                    }
                ),
            });
        }
    }
    camera.sort_by_key(|c| c.t_ms);
    for w in camera.windows(2) {
        if w[0].t_ms == w[1].t_ms {
            return Err(Error::Message {
                path: path.to_path_buf(),
                topic: opts.camera_topic.clone(),
                index: 0,
                field: "header.stamp".into(),
                message: format!(
                    "two camera frames at {} ms: {} and {}",
                    w[0].t_ms, w[0].origin, w[1].origin
                ),
            });
        }
    }
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "bag".into());
    Ok(Streams {
        camera,
        leddar,
        stem,
    })
}

/// A CDR decoding failure (what and where).
#[derive(Debug, Clone, PartialEq)]
pub struct CdrError(
    /// What is wrong, and where in the message.
    pub String,
);

type CdrResult<T> = std::result::Result<T, CdrError>;

/// A reader of classic CDR (the ROS 2 wire format): a 4-byte encapsulation header (`00 01` =
/// little endian, `00 00` = big endian), then the fields, each aligned to its size counted
/// from the end of that header.
pub struct Cdr<'a> {
    buf: &'a [u8],
    pos: usize,
    little: bool,
}

impl<'a> Cdr<'a> {
    /// Start reading a serialized message.
    pub fn new(data: &'a [u8]) -> CdrResult<Self> {
        if data.len() < 4 {
            return Err(CdrError("shorter than the 4-byte CDR header".into()));
        }
        let little = match (data[0], data[1]) {
            (0, 1) => true,
            (0, 0) => false,
            (a, b) => {
                return Err(CdrError(format!(
                    "CDR encapsulation {a:#04x} {b:#04x} is not plain CDR (00 00 / 00 01)"
                )));
            }
        };
        Ok(Cdr {
            buf: &data[4..],
            pos: 0,
            little,
        })
    }

    fn take(&mut self, n: usize, what: &str) -> CdrResult<&'a [u8]> {
        let end = self
            .pos
            .checked_add(n)
            .filter(|&e| e <= self.buf.len())
            .ok_or_else(|| {
                CdrError(format!(
                    "truncated message: {what} needs {n} bytes at offset {}, {} left",
                    self.pos,
                    self.buf.len().saturating_sub(self.pos)
                ))
            })?;
        let s = &self.buf[self.pos..end];
        self.pos = end;
        Ok(s)
    }

    fn align(&mut self, n: usize) {
        let r = self.pos % n;
        if r != 0 {
            self.pos = (self.pos + n - r).min(self.buf.len());
        }
    }

    fn fixed<const N: usize>(&mut self, what: &str) -> CdrResult<[u8; N]> {
        self.align(N);
        let mut b = [0u8; N];
        b.copy_from_slice(self.take(N, what)?);
        if !self.little {
            b.reverse();
        }
        Ok(b)
    }

    /// `uint8` / `bool`.
    pub fn u8(&mut self, what: &str) -> CdrResult<u8> {
        Ok(self.take(1, what)?[0])
    }
    /// `uint32`.
    pub fn u32(&mut self, what: &str) -> CdrResult<u32> {
        Ok(u32::from_le_bytes(self.fixed::<4>(what)?))
    }
    /// `int32`.
    pub fn i32(&mut self, what: &str) -> CdrResult<i32> {
        Ok(i32::from_le_bytes(self.fixed::<4>(what)?))
    }
    /// `float32`.
    pub fn f32(&mut self, what: &str) -> CdrResult<f32> {
        Ok(f32::from_le_bytes(self.fixed::<4>(what)?))
    }
    /// `string` (length with its NUL, bytes, NUL).
    pub fn string(&mut self, what: &str) -> CdrResult<String> {
        let n = self.u32(what)? as usize;
        let b = self.take(n, what)?;
        let b = b.strip_suffix(&[0]).unwrap_or(b);
        String::from_utf8(b.to_vec()).map_err(|_| CdrError(format!("{what} is not UTF-8")))
    }
    /// `uint8[]`.
    pub fn bytes(&mut self, what: &str) -> CdrResult<&'a [u8]> {
        let n = self.u32(what)? as usize;
        self.take(n, what)
    }
    /// `float32[]`.
    pub fn f32s(&mut self, what: &str) -> CdrResult<Vec<f32>> {
        let n = self.u32(what)? as usize;
        if n > self.buf.len() / 4 + 1 {
            return Err(CdrError(format!(
                "{what}: {n} elements cannot fit the message"
            )));
        }
        (0..n).map(|_| self.f32(what)).collect()
    }
    /// `std_msgs/Header`: the stamp in milliseconds (floor) and the frame id.
    pub fn header(&mut self) -> CdrResult<i64> {
        let sec = self.i32("header.stamp.sec")?;
        let nsec = self.u32("header.stamp.nanosec")?;
        if nsec >= 1_000_000_000 {
            return Err(CdrError(format!(
                "header.stamp.nanosec {nsec} is not below 10^9"
            )));
        }
        self.string("header.frame_id")?;
        Ok(i64::from(sec) * 1000 + i64::from(nsec / 1_000_000))
    }
}

/// `sensor_msgs/msg/Image` (mono8, rgb8, bgr8) → its stamp and a PNG.
pub fn decode_image(data: &[u8]) -> CdrResult<(i64, ImageData)> {
    let mut c = Cdr::new(data)?;
    let t = c.header()?;
    let height = c.u32("height")?;
    let width = c.u32("width")?;
    let encoding = c.string("encoding")?;
    let _big = c.u8("is_bigendian")?;
    let step = c.u32("step")? as usize;
    let px = c.bytes("data")?;
    let channels = match encoding.as_str() {
        "mono8" | "8UC1" => 1usize,
        "rgb8" | "bgr8" => 3,
        other => {
            return Err(CdrError(format!(
                "image encoding `{other}` is not supported (mono8, rgb8, bgr8; or publish a \
                 CompressedImage)"
            )));
        }
    };
    let (w, h) = (width as usize, height as usize);
    if w == 0 || h == 0 {
        return Err(CdrError(format!("a {width}×{height} image")));
    }
    let row = w * channels;
    if step < row || px.len() < step * (h - 1) + row {
        return Err(CdrError(format!(
            "{} data bytes do not hold {height} rows of step {step} ({width} px × {channels})",
            px.len()
        )));
    }
    let mut out = Vec::with_capacity(row * h);
    for y in 0..h {
        let r = &px[y * step..y * step + row];
        if encoding == "bgr8" {
            for p in r.chunks_exact(3) {
                out.extend_from_slice(&[p[2], p[1], p[0]]);
            }
        } else {
            out.extend_from_slice(r);
        }
    }
    let color = if channels == 1 {
        image::ExtendedColorType::L8
    } else {
        image::ExtendedColorType::Rgb8
    };
    let mut png = Vec::new();
    image::ImageEncoder::write_image(
        image::codecs::png::PngEncoder::new(&mut png),
        &out,
        width,
        height,
        color,
    )
    .map_err(|e| CdrError(format!("cannot encode PNG: {e}")))?;
    Ok((
        t,
        ImageData::Encoded {
            bytes: png,
            ext: "png",
        },
    ))
}

/// `sensor_msgs/msg/CompressedImage` (JPEG or PNG) → its stamp and the bytes as they are
/// (checked to decode).
pub fn decode_compressed(data: &[u8]) -> CdrResult<(i64, ImageData)> {
    let mut c = Cdr::new(data)?;
    let t = c.header()?;
    let format = c.string("format")?;
    let bytes = c.bytes("data")?;
    let fmt = image::guess_format(bytes).map_err(|_| {
        CdrError(format!(
            "compressed image (format `{format}`) is neither JPEG nor PNG"
        ))
    })?;
    let ext = match fmt {
        image::ImageFormat::Jpeg => "jpg",
        image::ImageFormat::Png => "png",
        other => {
            return Err(CdrError(format!(
                "compressed image format {other:?} is not supported (JPEG, PNG)"
            )));
        }
    };
    image::load_from_memory_with_format(bytes, fmt)
        .map_err(|e| CdrError(format!("compressed image does not decode: {e}")))?;
    Ok((
        t,
        ImageData::Encoded {
            bytes: bytes.to_vec(),
            ext,
        },
    ))
}

/// A PointCloud2 field: its offset and datatype.
#[derive(Debug, Clone, Copy)]
struct Field {
    offset: usize,
    datatype: u8,
}

fn field_value(point: &[u8], f: Field, big: bool, name: &str) -> CdrResult<f64> {
    let size = match f.datatype {
        1 | 2 => 1,
        3 | 4 => 2,
        5..=7 => 4,
        8 => 8,
        d => return Err(CdrError(format!("field `{name}` has unknown datatype {d}"))),
    };
    let b = point
        .get(f.offset..f.offset + size)
        .ok_or_else(|| CdrError(format!("field `{name}` lies outside the point")))?;
    let mut a = [0u8; 8];
    a[..size].copy_from_slice(b);
    if big {
        a[..size].reverse();
    }
    Ok(match f.datatype {
        1 => i8::from_le_bytes([a[0]]) as f64,
        2 => a[0] as f64,
        3 => i16::from_le_bytes([a[0], a[1]]) as f64,
        4 => u16::from_le_bytes([a[0], a[1]]) as f64,
        5 => i32::from_le_bytes([a[0], a[1], a[2], a[3]]) as f64,
        6 => u32::from_le_bytes([a[0], a[1], a[2], a[3]]) as f64,
        7 => f32::from_le_bytes([a[0], a[1], a[2], a[3]]) as f64,
        _ => f64::from_le_bytes(a),
    })
}

/// The LeddarSDK ROS driver's `PointCloud2` (one point per echo: `indices`, `distances`,
/// optional `amplitudes` and `flags`) → one Leddar frame, nearest valid echo per channel.
pub fn decode_cloud(data: &[u8], max_range_m: f64) -> CdrResult<LeddarFrame> {
    let mut c = Cdr::new(data)?;
    let t_ms = c.header()?;
    let height = c.u32("height")? as usize;
    let width = c.u32("width")? as usize;
    let nfields = c.u32("fields")? as usize;
    if nfields > 1000 {
        return Err(CdrError(format!("{nfields} fields")));
    }
    let mut fields: BTreeMap<String, Field> = BTreeMap::new();
    for _ in 0..nfields {
        let name = c.string("fields.name")?;
        let offset = c.u32("fields.offset")? as usize;
        let datatype = c.u8("fields.datatype")?;
        let _count = c.u32("fields.count")?;
        fields.insert(name, Field { offset, datatype });
    }
    let big = c.u8("is_bigendian")? != 0;
    let point_step = c.u32("point_step")? as usize;
    let _row_step = c.u32("row_step")?;
    let bytes = c.bytes("data")?;
    let need = |n: &str| {
        fields.get(n).copied().ok_or_else(|| {
            CdrError(format!(
                "the point cloud has no `{n}` field (fields: {}); expected the LeddarSDK ROS \
                 driver's indices, distances, amplitudes, flags",
                fields.keys().cloned().collect::<Vec<_>>().join(", ")
            ))
        })
    };
    let fi = need("indices")?;
    let fd = need("distances")?;
    let fa = fields.get("amplitudes").copied();
    let ff = fields.get("flags").copied();
    let n = height.saturating_mul(width);
    if point_step == 0 || n.checked_mul(point_step).is_none_or(|b| b > bytes.len()) {
        return Err(CdrError(format!(
            "{} data bytes do not hold {n} points of {point_step} bytes",
            bytes.len()
        )));
    }
    let mut d: [Option<f32>; N_CHANNELS] = [None; N_CHANNELS];
    let mut a = [0f32; N_CHANNELS];
    for k in 0..n {
        let p = &bytes[k * point_step..(k + 1) * point_step];
        let ch = field_value(p, fi, big, "indices")?;
        if !(ch >= 0.0 && ch.fract() == 0.0 && (ch as usize) < N_CHANNELS) {
            return Err(CdrError(format!(
                "point {k}: channel index {ch} is outside the 16 channels (0..15)"
            )));
        }
        let dist = field_value(p, fd, big, "distances")?;
        let amp = match fa {
            Some(f) => field_value(p, f, big, "amplitudes")?,
            None => 0.0,
        };
        let valid = match ff {
            Some(f) => (field_value(p, f, big, "flags")? as u64) & 1 == 1,
            None => true,
        };
        if !valid || !dist.is_finite() || dist < 0.0 || dist > max_range_m {
            continue;
        }
        let ch = ch as usize;
        let m = dist as f32;
        if d[ch].is_none_or(|cur| m < cur) {
            d[ch] = Some(m);
            a[ch] = amp as f32;
        }
    }
    Ok(LeddarFrame {
        t_ms,
        distances: d,
        amplitudes: Some(a),
    })
}

/// A 16-range `sensor_msgs/msg/LaserScan` (range index = segment) → one Leddar frame. A range
/// of 0, ±inf, NaN, outside [range_min, range_max] (range_max itself included: sensors report
/// it for no return), beyond `max_range_m` or equal to the configured sentinel is no echo.
pub fn decode_scan(data: &[u8], opts: &BagOptions) -> CdrResult<LeddarFrame> {
    let mut c = Cdr::new(data)?;
    let t_ms = c.header()?;
    for f in [
        "angle_min",
        "angle_max",
        "angle_increment",
        "time_increment",
        "scan_time",
    ] {
        c.f32(f)?;
    }
    let range_min = c.f32("range_min")?;
    let range_max = c.f32("range_max")?;
    let ranges = c.f32s("ranges")?;
    let intensities = c.f32s("intensities")?;
    if ranges.len() != N_CHANNELS {
        return Err(CdrError(format!(
            "a Leddar scan has 16 ranges (one per segment), this one {}",
            ranges.len()
        )));
    }
    let mut d: [Option<f32>; N_CHANNELS] = [None; N_CHANNELS];
    let mut a = [0f32; N_CHANNELS];
    for (i, &r) in ranges.iter().enumerate() {
        let none = !r.is_finite()
            || r <= 0.0
            || r < range_min
            || r >= range_max
            || f64::from(r) > opts.max_range_m
            || opts.no_echo_range == Some(r);
        if !none {
            d[i] = Some(r);
            a[i] = intensities.get(i).copied().unwrap_or(0.0);
        }
    }
    Ok(LeddarFrame {
        t_ms,
        distances: d,
        amplitudes: (intensities.len() == N_CHANNELS).then_some(a),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeMap;

    /// A little-endian CDR writer for the test messages.
    #[derive(Default)]
    struct W(Vec<u8>);

    impl W {
        fn new() -> Self {
            W(vec![0, 1, 0, 0])
        }
        fn align(&mut self, n: usize) {
            while !(self.0.len() - 4).is_multiple_of(n) {
                self.0.push(0);
            }
        }
        fn u8(&mut self, v: u8) -> &mut Self {
            self.0.push(v);
            self
        }
        fn u32(&mut self, v: u32) -> &mut Self {
            self.align(4);
            self.0.extend_from_slice(&v.to_le_bytes());
            self
        }
        fn f32(&mut self, v: f32) -> &mut Self {
            self.align(4);
            self.0.extend_from_slice(&v.to_le_bytes());
            self
        }
        fn string(&mut self, s: &str) -> &mut Self {
            self.u32(s.len() as u32 + 1);
            self.0.extend_from_slice(s.as_bytes());
            self.0.push(0);
            self
        }
        fn bytes(&mut self, b: &[u8]) -> &mut Self {
            self.u32(b.len() as u32);
            self.0.extend_from_slice(b);
            self
        }
        fn header(&mut self, sec: i32, nsec: u32) -> &mut Self {
            self.u32(sec as u32).u32(nsec).string("leddar")
        }
    }

    fn image(sec: i32, nsec: u32, enc: &str, w: u32, h: u32, px: &[u8]) -> Vec<u8> {
        let c = if enc == "mono8" { 1 } else { 3 };
        let mut m = W::new();
        m.header(sec, nsec)
            .u32(h)
            .u32(w)
            .string(enc)
            .u8(0)
            .u32(w * c)
            .bytes(px);
        m.0
    }

    fn cloud(sec: i32, nsec: u32, echoes: &[(u32, f32, f32, u16)]) -> Vec<u8> {
        let mut m = W::new();
        m.header(sec, nsec).u32(1).u32(echoes.len() as u32).u32(4);
        for (name, off, dt) in [
            ("indices", 0, 6u8),
            ("distances", 4, 7),
            ("amplitudes", 8, 7),
            ("flags", 12, 4),
        ] {
            m.string(name).u32(off).u8(dt).u32(1);
        }
        m.u8(0).u32(16).u32(16 * echoes.len() as u32);
        let mut data = Vec::new();
        for (i, d, a, f) in echoes {
            data.extend_from_slice(&i.to_le_bytes());
            data.extend_from_slice(&d.to_le_bytes());
            data.extend_from_slice(&a.to_le_bytes());
            data.extend_from_slice(&f.to_le_bytes());
            data.extend_from_slice(&[0, 0]);
        }
        m.bytes(&data).u8(1);
        m.0
    }

    fn scan(sec: i32, ranges: &[f32]) -> Vec<u8> {
        let mut m = W::new();
        m.header(sec, 0);
        for v in [0.0, 0.8, 0.05, 0.0, 0.02, 0.1, 50.0] {
            m.f32(v);
        }
        m.u32(ranges.len() as u32);
        for r in ranges {
            m.f32(*r);
        }
        m.u32(0);
        m.0
    }

    fn bag(msgs: &[(&str, &str, Vec<u8>)]) -> Vec<u8> {
        let mut w = mcap::Writer::new(std::io::Cursor::new(Vec::new())).unwrap();
        let mut chans: BTreeMap<String, u16> = BTreeMap::new();
        for (seq, (topic, ty, data)) in msgs.iter().enumerate() {
            let id = match chans.get(*topic) {
                Some(id) => *id,
                None => {
                    let s = w.add_schema(ty, "ros2msg", b"").unwrap();
                    let id = w.add_channel(s, topic, "cdr", &BTreeMap::new()).unwrap();
                    chans.insert(topic.to_string(), id);
                    id
                }
            };
            let header = mcap::records::MessageHeader {
                channel_id: id,
                sequence: seq as u32,
                log_time: seq as u64,
                publish_time: seq as u64,
            };
            w.write_to_known_channel(&header, data).unwrap();
        }
        w.finish().unwrap();
        w.into_inner().into_inner()
    }

    fn opts() -> BagOptions {
        BagOptions {
            camera_topic: "/cam".into(),
            leddar_topic: "/leddar".into(),
            max_range_m: 50.0,
            no_echo_range: None,
        }
    }

    #[test]
    fn images_clouds_and_scans_decode_from_a_bag() -> Result<()> {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("walk.mcap");
        let bgr = [10u8, 20, 30, 40, 50, 60];
        std::fs::write(
            &p,
            bag(&[
                ("/cam", IMAGE, image(100, 250_000_000, "bgr8", 2, 1, &bgr)),
                (
                    "/leddar",
                    CLOUD,
                    cloud(
                        100,
                        260_900_000,
                        &[
                            (0, 2.5, 9.0, 1),
                            (0, 1.5, 3.0, 0),
                            (0, 2.25, 7.0, 1),
                            (15, 0.75, 1.0, 1),
                            (4, -1.0, 1.0, 1),
                        ],
                    ),
                ),
                (
                    "/cam",
                    IMAGE,
                    image(100, 350_000_000, "mono8", 1, 2, &[7, 9]),
                ),
                ("/other", SCAN, scan(1, &[1.0; 16])),
            ]),
        )
        .unwrap();
        let topics = list_bag(&p)?;
        assert_eq!(topics.len(), 3);
        assert_eq!((topics[0].topic.as_str(), topics[0].messages), ("/cam", 2));
        assert_eq!(topics[1].schema, CLOUD);
        let s = bag_streams(&p, &opts())?;
        assert_eq!(s.stem, "walk");
        assert_eq!(
            s.camera.iter().map(|c| c.t_ms).collect::<Vec<_>>(),
            [100_250, 100_350]
        );
        let ImageData::Encoded { bytes, ext } = &s.camera[0].image else {
            panic!()
        };
        assert_eq!(*ext, "png");
        let rgb = image::load_from_memory(bytes).unwrap().to_rgb8();
        assert_eq!(
            rgb.as_raw(),
            &[30, 20, 10, 60, 50, 40],
            "bgr8 turned to RGB"
        );
        let ImageData::Encoded { bytes, .. } = &s.camera[1].image else {
            panic!()
        };
        let g = image::load_from_memory(bytes).unwrap().to_luma8();
        assert_eq!(
            (g.width(), g.height(), g.as_raw().as_slice()),
            (1, 2, &[7u8, 9][..])
        );
        assert_eq!(s.leddar.len(), 1);
        let l = &s.leddar[0];
        assert_eq!(l.t_ms, 100_260, "stamp floored to ms");
        assert_eq!(l.distances[0], Some(2.25), "nearest valid echo");
        assert_eq!(l.amplitudes.unwrap()[0], 7.0);
        assert_eq!(l.distances[15], Some(0.75));
        assert_eq!(l.distances[4], None, "negative distance");
        assert_eq!(l.distances.iter().flatten().count(), 2);

        // A LaserScan: 0, inf, NaN, range_max and the sentinel are no echo.
        let mut r = [1.5f32; 16];
        r[1] = 0.0;
        r[2] = f32::INFINITY;
        r[3] = f32::NAN;
        r[4] = 50.0;
        r[5] = 9.99;
        r[6] = 0.01;
        std::fs::write(
            &p,
            bag(&[
                ("/cam", IMAGE, image(5, 0, "rgb8", 1, 1, &[1, 2, 3])),
                ("/leddar", SCAN, scan(5, &r)),
            ]),
        )
        .unwrap();
        let o = BagOptions {
            no_echo_range: Some(9.99),
            ..opts()
        };
        let s = bag_streams(&p, &o)?;
        let d = s.leddar[0].distances;
        assert_eq!(d[0], Some(1.5));
        assert!(d[1..7].iter().all(Option::is_none), "{d:?}");
        assert_eq!(d[7..].iter().flatten().count(), 9);
        Ok(())
    }

    #[test]
    fn bad_bags_name_topic_message_and_field() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("b.mcap");
        let ok_cam = image(1, 0, "mono8", 1, 1, &[1]);
        let ok_led = cloud(1, 0, &[(0, 1.0, 1.0, 1)]);
        let mut truncated = ok_led.clone();
        truncated.truncate(30);
        type Msgs<'a> = Vec<(&'a str, &'a str, Vec<u8>)>;
        let cases: Vec<(Msgs, &str)> = vec![
            (
                vec![("/cam", IMAGE, ok_cam.clone())],
                "topic `/leddar` message 0: field `topic`: the Leddar topic is not in the bag; it has: /cam",
            ),
            (
                vec![
                    ("/cam", CLOUD, ok_led.clone()),
                    ("/leddar", CLOUD, ok_led.clone()),
                ],
                "topic `/cam` message 0: field `type`",
            ),
            (
                vec![
                    ("/cam", IMAGE, image(1, 0, "rgb16", 1, 1, &[1; 6])),
                    ("/leddar", CLOUD, ok_led.clone()),
                ],
                "topic `/cam` message 0: field `data`: image encoding `rgb16` is not supported",
            ),
            (
                vec![
                    ("/cam", IMAGE, ok_cam.clone()),
                    ("/leddar", CLOUD, ok_led.clone()),
                    ("/leddar", CLOUD, truncated),
                ],
                "topic `/leddar` message 1: field `data`: truncated message",
            ),
            (
                vec![
                    ("/cam", IMAGE, ok_cam.clone()),
                    ("/leddar", CLOUD, cloud(2, 0, &[(16, 1.0, 1.0, 1)])),
                ],
                "topic `/leddar` message 0: field `data`: point 0: channel index 16",
            ),
            (
                vec![
                    ("/cam", IMAGE, ok_cam.clone()),
                    ("/leddar", CLOUD, cloud(2, 0, &[])),
                    ("/leddar", CLOUD, cloud(1, 0, &[])),
                ],
                "topic `/leddar` message 1: field `header.stamp`: Leddar frame times must increase",
            ),
            (
                vec![
                    ("/cam", IMAGE, ok_cam.clone()),
                    ("/leddar", SCAN, scan(1, &[1.0; 8])),
                ],
                "topic `/leddar` message 0: field `ranges`: a Leddar scan has 16 ranges",
            ),
        ];
        for (msgs, want) in cases {
            std::fs::write(&p, bag(&msgs)).unwrap();
            let e = bag_streams(&p, &opts()).unwrap_err().to_string();
            assert!(e.contains(want), "got {e:?}, want {want:?}");
            assert!(e.starts_with(&p.display().to_string()), "{e}");
        }
        std::fs::write(&p, b"not an mcap").unwrap();
        let e = bag_streams(&p, &opts()).unwrap_err().to_string();
        assert!(e.contains("not a readable MCAP file"), "{e}");
    }
}
