//! Reader of LeddarTech's LJR records ("Leddar Json Record", written by LeddarSDK's
//! `LdLjrRecorder`): one JSON object per line, dispatched on its one top-level key.
//! data_specs/ljr.md is the normative description of what is accepted.
//!
//! - `{"header":{"prot_version":1,"devicetype":9,"protocol":4,"timestamp":<UNIX s>}}` first;
//! - `{"prop":[{"id":…,"val":…},…]}` second, and again whenever the configuration changes;
//! - `{"frame":{…}}` for every acquisition. Up to SDK 4.3.0.396 a frame carries `ts` (sensor
//!   clock, milliseconds) and 4-element echoes `[channel, distance, amplitude, flags]`; from
//!   4.3.0.675 on there is no `ts` (the time is property 6657 in `echoes_prop` or `states`) and
//!   echoes have 8 elements `[channel, distance, amplitude, flags, x, y, z, timestamp]`. A frame
//!   may carry only `states`.
//!
//! Channels are 0-based, their count is properties 4128 × 4129 (horizontal × vertical
//! segments; the device's own count when absent). Per channel the nearest valid echo (flags
//! bit 0 set, distance ≥ 0 and within the configured range) wins; a channel without one is no
//! echo. Distances are metres, except for recordings made over CAN (protocol 5), which carry
//! the sensor's CAN distance unit given by property 0xAA1017.
use std::collections::HashMap;
use std::path::Path;

use curb_fs::AtPath;
use serde_json::{Map, Value};

use crate::error::{Error, Result};
use crate::preprocess::N_CHANNELS;
use crate::spec::{Label, LeddarDistances, LeddarRecord, Tags};

/// The `prot_version` of the header this reader accepts (LeddarSDK's `LJR_PROT_VERSION`).
pub const LJR_PROT_VERSION: u64 = 1;
/// Property id of the number of horizontal segments (LeddarSDK `ID_HSEGMENT`, 0x1020).
pub const PROP_HSEGMENT: u64 = 0x1020;
/// Property id of the number of vertical segments (`ID_VSEGMENT`, 0x1021).
pub const PROP_VSEGMENT: u64 = 0x1021;
/// Property id of the number of reference segments (`ID_RSEGMENT`, 0x1023); their echoes follow
/// the measuring channels and are not distances to the scene.
pub const PROP_RSEGMENT: u64 = 0x1023;
/// Property id of the acquisition timestamp, sensor clock in milliseconds (`ID_RS_TIMESTAMP`,
/// 0x1A01 = 6657).
pub const PROP_TIMESTAMP: u64 = 0x1A01;
/// Property id of the CAN distance unit (`ID_COM_CAN_PORT_ECHOES_RES`, 0xAA1017): 1 = m,
/// 10 = dm, 100 = cm, 1000 = mm (distance in metres = value / unit).
pub const PROP_CAN_DISTANCE_UNIT: u64 = 0xAA1017;
/// Header `protocol` of a recording made over CAN bus (LeddarSDK `P_CAN`).
pub const PROTOCOL_CAN: u64 = 5;

/// Device types (header `devicetype`) of the 16-channel Leddar sensors curbfuse reads.
pub const SIXTEEN_CHANNEL_DEVICES: [u32; 4] = [7, 8, 9, 14];

/// LeddarSDK's name of a header `devicetype` (`LT_COMM_DEVICE_TYPE_*`), when known.
pub fn device_name(devicetype: u32) -> Option<&'static str> {
    Some(match devicetype {
        2 => "DTec",
        4 => "SideTec M",
        5 => "Tracker",
        6 => "VTec",
        7 => "M16 evaluation kit",
        8 => "IS16",
        9 => "M16",
        10 => "single-channel evaluation kit",
        11 => "single-channel long range",
        13 => "LeddarVu8",
        14 => "M16 laser",
        15 => "LCA3 discrete",
        16 => "Tracker (transportation)",
        17 => "LCA2 reference design",
        18 => "Pixell",
        19 => "Cyclop",
        _ => return None,
    })
}

/// `devicetype 9 (M16)`, or `devicetype 99 (unknown)`.
pub fn describe_device(devicetype: u32) -> String {
    format!(
        "devicetype {devicetype} ({})",
        device_name(devicetype).unwrap_or("unknown to curbfuse")
    )
}

/// The channel count a device has when the record does not give properties 4128 × 4129.
fn default_channels(devicetype: u32) -> Option<usize> {
    match devicetype {
        7 | 8 | 9 | 14 => Some(16),
        13 => Some(8),
        _ => None,
    }
}

/// The header line of an LJR record.
#[derive(Debug, Clone, PartialEq)]
pub struct LjrHeader {
    /// `devicetype`: LeddarSDK's device type (9 M16, 14 M16 laser, 7 M16 evaluation kit,
    /// 8 IS16, 13 Vu8, …).
    pub devicetype: u32,
    /// `protocol`: the connection the record was made over (1 Modbus, 4 USB, 5 CAN, …); `None`
    /// when the header has no `protocol` key.
    pub protocol: Option<u64>,
    /// `timestamp`: host time the recording started, seconds since the UNIX epoch.
    pub timestamp_s: Option<u64>,
}

/// One acquisition of an LJR record, reduced to one echo per channel.
#[derive(Debug, Clone, PartialEq)]
pub struct LjrFrame {
    /// 1-based line of the frame in the file.
    pub line: usize,
    /// Sensor clock, milliseconds (frame `ts`, or property 6657).
    pub timestamp_ms: i64,
    /// Per channel (0-based), the nearest valid echo's distance in metres; `None` = no echo.
    pub distances: Vec<Option<f32>>,
    /// Per channel, that echo's amplitude (sensor units; 0 for no echo).
    pub amplitudes: Vec<f32>,
}

/// A whole LJR record: header, channel count and frames with echoes.
#[derive(Debug, Clone, PartialEq)]
pub struct LjrRecording {
    /// The header line.
    pub header: LjrHeader,
    /// Measuring channels of the device (properties 4128 × 4129, else the device's own), as
    /// configured at the last frame.
    pub channels: usize,
    /// Frames that carry `echoes`, in file order (times strictly increasing).
    pub frames: Vec<LjrFrame>,
    /// Frames that carry only `states` (legal; they hold no distances).
    pub states_only_frames: usize,
    /// `prop` lines after the second line (configuration changes).
    pub property_changes: usize,
    /// Echoes left out: invalid flag or negative distance.
    pub invalid_echoes: usize,
    /// Valid echoes farther than the configured range.
    pub beyond_range_echoes: usize,
    /// Echoes of reference segments (property 4131), left out.
    pub reference_echoes: usize,
}

impl LjrRecording {
    /// Refuse a record that is not of a 16-channel Leddar (M16 family, IS16), naming its
    /// devicetype; `path` names the file.
    pub fn require_16_channels(&self, path: &Path) -> Result<()> {
        let d = self.header.devicetype;
        if !SIXTEEN_CHANNEL_DEVICES.contains(&d) || self.channels != N_CHANNELS {
            return Err(Error::invalid(
                path,
                1,
                "header.devicetype",
                format!(
                    "{} with {} channel(s) is not a 16-channel Leddar; curbfuse reads the M16 \
                     (9), M16 laser (14), M16 evaluation kit (7) and IS16 (8) with 16 channels",
                    describe_device(d),
                    self.channels
                ),
            ));
        }
        Ok(())
    }

    /// The frames as walker Leddar records (16 channels; see [`Self::require_16_channels`]).
    /// `label` gives each frame's label from its sensor time in ms, `None` leaves it out.
    pub fn leddar_records(
        &self,
        path: &Path,
        session: &str,
        mut label: impl FnMut(i64) -> Option<Label>,
    ) -> Result<Vec<LeddarRecord>> {
        self.require_16_channels(path)?;
        let mut out = Vec::with_capacity(self.frames.len());
        for f in &self.frames {
            let Some(l) = label(f.timestamp_ms) else {
                continue;
            };
            let mut d: LeddarDistances = [None; N_CHANNELS];
            let mut a = [0.0f32; N_CHANNELS];
            d.copy_from_slice(&f.distances[..N_CHANNELS]);
            a.copy_from_slice(&f.amplitudes[..N_CHANNELS]);
            out.push(LeddarRecord {
                line: f.line,
                label: l,
                session: Some(session.to_string()),
                timestamp_ms: Some(f.timestamp_ms),
                split: None,
                distances: d,
                amplitudes: Some(a),
                tags: Tags::new(),
            });
        }
        Ok(out)
    }
}

/// Read a 16-channel LJR record; every frame gets `label` and `session`. Distances beyond
/// `max_range_m` (metres) are no echo.
pub fn read_ljr(
    path: &Path,
    label: Label,
    session: &str,
    max_range_m: f64,
) -> Result<Vec<LeddarRecord>> {
    read_ljr_recording(path, max_range_m)?.leddar_records(path, session, |_| Some(label))
}

/// Read and parse the LJR record at `path` (any device type the reader knows the channel
/// count of).
pub fn read_ljr_recording(path: &Path, max_range_m: f64) -> Result<LjrRecording> {
    let bytes = std::fs::read(path).at(path)?;
    parse_ljr(&bytes, path, max_range_m)
}

/// The sensor configuration as the `prop` lines left it: property id → (`val`, its line).
#[derive(Default)]
struct Props(HashMap<u64, (Value, usize)>);

impl Props {
    /// The first value of property `id` as a non-negative integer.
    fn uint(&self, id: u64, path: &Path) -> Result<Option<u64>> {
        let Some((v, line)) = self.0.get(&id) else {
            return Ok(None);
        };
        let first = match v {
            Value::Array(a) => a.first().unwrap_or(&Value::Null),
            other => other,
        };
        first.as_u64().map(Some).ok_or_else(|| {
            Error::invalid(
                path,
                *line,
                format!("prop[id={id}].val"),
                format!("must be an integer >= 0, got {v}"),
            )
        })
    }
}

/// What the current configuration says about channels and units.
struct Config {
    channels: usize,
    reference: usize,
    /// Multiply a recorded distance by this to get metres.
    to_metres: f64,
}

fn config(header: &LjrHeader, props: &Props, path: &Path, line: usize) -> Result<Config> {
    let h = props.uint(PROP_HSEGMENT, path)?;
    let v = props.uint(PROP_VSEGMENT, path)?;
    let channels = match (h, v) {
        (Some(h), Some(v)) => (h * v) as usize,
        (Some(h), None) => h as usize,
        _ => default_channels(header.devicetype).ok_or_else(|| {
            Error::invalid(
                path,
                line,
                format!("prop[id={PROP_HSEGMENT}]"),
                format!(
                    "{} does not say its channel count: property {PROP_HSEGMENT} (0x1020, \
                     horizontal segments) is missing",
                    describe_device(header.devicetype)
                ),
            )
        })?,
    };
    if channels == 0 {
        return Err(Error::invalid(
            path,
            line,
            format!("prop[id={PROP_HSEGMENT}]"),
            "properties 4128 × 4129 give 0 channels",
        ));
    }
    let reference = props.uint(PROP_RSEGMENT, path)?.unwrap_or(0) as usize;
    let to_metres = if header.protocol == Some(PROTOCOL_CAN) {
        match props.uint(PROP_CAN_DISTANCE_UNIT, path)? {
            Some(u @ (1 | 10 | 100 | 1000)) => 1.0 / u as f64,
            Some(u) => {
                let pl = props.0.get(&PROP_CAN_DISTANCE_UNIT).map_or(line, |p| p.1);
                return Err(Error::invalid(
                    path,
                    pl,
                    format!("prop[id={PROP_CAN_DISTANCE_UNIT}].val"),
                    format!(
                        "CAN distance unit must be 1 (m), 10 (dm), 100 (cm) or 1000 (mm), got {u}"
                    ),
                ));
            }
            None => {
                return Err(Error::invalid(
                    path,
                    line,
                    format!("prop[id={PROP_CAN_DISTANCE_UNIT}]"),
                    format!(
                        "a recording over CAN (header protocol 5) carries distances in the \
                         sensor's CAN distance unit, but property {PROP_CAN_DISTANCE_UNIT} \
                         (0xAA1017, distance units) is missing from the properties"
                    ),
                ));
            }
        }
    } else {
        1.0
    };
    Ok(Config {
        channels,
        reference,
        to_metres,
    })
}

fn only_key<'a>(
    obj: &'a Map<String, Value>,
    path: &Path,
    line: usize,
) -> Result<(&'a str, &'a Value)> {
    let mut it = obj.iter();
    match (it.next(), it.next()) {
        (Some((k, v)), None) => Ok((k.as_str(), v)),
        (None, _) => Err(Error::invalid(
            path,
            line,
            "line",
            "an empty object; expected one of `header`, `prop`, `frame`",
        )),
        (Some((a, _)), Some((b, _))) => Err(Error::invalid(
            path,
            line,
            b.as_str(),
            format!("a line holds one key (`header`, `prop` or `frame`), got `{a}` and `{b}`"),
        )),
    }
}

fn parse_header(v: &Value, path: &Path, line: usize) -> Result<LjrHeader> {
    let h = v
        .as_object()
        .ok_or_else(|| Error::invalid(path, line, "header", "must be an object"))?;
    let ver = h
        .get("prot_version")
        .ok_or_else(|| Error::invalid(path, line, "header.prot_version", "is missing"))?;
    if ver.as_u64() != Some(LJR_PROT_VERSION) {
        return Err(Error::invalid(
            path,
            line,
            "header.prot_version",
            format!("LJR protocol version {ver} is not supported (only {LJR_PROT_VERSION})"),
        ));
    }
    let devicetype = h
        .get("devicetype")
        .ok_or_else(|| Error::invalid(path, line, "header.devicetype", "is missing"))?;
    let devicetype = devicetype
        .as_u64()
        .and_then(|d| u32::try_from(d).ok())
        .ok_or_else(|| {
            Error::invalid(
                path,
                line,
                "header.devicetype",
                format!("must be an unsigned integer, got {devicetype}"),
            )
        })?;
    let uint = |key: &str| -> Result<Option<u64>> {
        match h.get(key) {
            None => Ok(None),
            Some(x) => x.as_u64().map(Some).ok_or_else(|| {
                Error::invalid(
                    path,
                    line,
                    format!("header.{key}"),
                    format!("must be an unsigned integer, got {x}"),
                )
            }),
        }
    };
    Ok(LjrHeader {
        devicetype,
        protocol: uint("protocol")?,
        timestamp_s: uint("timestamp")?,
    })
}

/// Apply a `prop` array (the second line or a configuration change).
fn apply_props(v: &Value, field: &str, props: &mut Props, path: &Path, line: usize) -> Result<()> {
    let arr = v
        .as_array()
        .ok_or_else(|| Error::invalid(path, line, field, "must be an array of properties"))?;
    for (i, p) in arr.iter().enumerate() {
        let (id, val) = prop_entry(p, field, i, path, line)?;
        if let Some(val) = val {
            props.0.insert(id, (val.clone(), line));
        }
    }
    Ok(())
}

/// `(id, val)` of one property object; `val` may be absent (LeddarSDK skips such entries).
fn prop_entry<'a>(
    p: &'a Value,
    field: &str,
    i: usize,
    path: &Path,
    line: usize,
) -> Result<(u64, Option<&'a Value>)> {
    let o = p.as_object().ok_or_else(|| {
        Error::invalid(
            path,
            line,
            format!("{field}[{i}]"),
            "a property is an object {\"id\":…,\"val\":…}",
        )
    })?;
    let id = o.get("id").and_then(Value::as_u64).ok_or_else(|| {
        Error::invalid(
            path,
            line,
            format!("{field}[{i}].id"),
            "missing or not an unsigned integer",
        )
    })?;
    Ok((id, o.get("val")))
}

/// Property 6657 in a frame's `echoes_prop` or `states` array.
fn frame_prop_time(
    frame: &Map<String, Value>,
    path: &Path,
    line: usize,
) -> Result<Option<(i64, String)>> {
    for key in ["echoes_prop", "states"] {
        let Some(v) = frame.get(key) else {
            continue;
        };
        let field = format!("frame.{key}");
        let arr = v
            .as_array()
            .ok_or_else(|| Error::invalid(path, line, &field, "must be an array of properties"))?;
        for (i, p) in arr.iter().enumerate() {
            let (id, val) = prop_entry(p, &field, i, path, line)?;
            if id != PROP_TIMESTAMP {
                continue;
            }
            let f = format!("{field}[{i}].val");
            let ts = val.and_then(as_ms).ok_or_else(|| {
                Error::invalid(
                    path,
                    line,
                    &f,
                    "property 6657 (timestamp) must be an integer number of milliseconds >= 0",
                )
            })?;
            return Ok(Some((ts, f)));
        }
    }
    Ok(None)
}

/// An integer ≥ 0 (a float with no fraction accepted), as `i64` milliseconds.
fn as_ms(v: &Value) -> Option<i64> {
    if let Some(u) = v.as_u64() {
        return i64::try_from(u).ok();
    }
    v.as_f64()
        .filter(|x| x.is_finite() && *x >= 0.0 && x.fract() == 0.0 && *x < 9.0e15)
        .map(|x| x as i64)
}

/// Parse LJR bytes (`path` names the file in errors). Distances beyond `max_range_m` (metres)
/// are no echo. Never panics on arbitrary input.
pub fn parse_ljr(bytes: &[u8], path: &Path, max_range_m: f64) -> Result<LjrRecording> {
    let text = std::str::from_utf8(bytes).map_err(|e| {
        let line = bytes[..e.valid_up_to()]
            .iter()
            .filter(|&&b| b == b'\n')
            .count()
            + 1;
        Error::invalid(path, line, "line", "not valid UTF-8")
    })?;
    let mut header: Option<LjrHeader> = None;
    let mut props = Props::default();
    let mut seen_props = false;
    let mut rec = LjrRecording {
        header: LjrHeader {
            devicetype: 0,
            protocol: None,
            timestamp_s: None,
        },
        channels: 0,
        frames: Vec::new(),
        states_only_frames: 0,
        property_changes: 0,
        invalid_echoes: 0,
        beyond_range_echoes: 0,
        reference_echoes: 0,
    };
    let mut cfg: Option<Config> = None;
    let mut last: Option<(i64, usize)> = None;
    for (i, raw) in text.lines().enumerate() {
        let line = i + 1;
        let l = raw.trim();
        if l.is_empty() {
            continue;
        }
        let v: Value = serde_json::from_str(l).map_err(|e| {
            let what = if e.is_eof() {
                "truncated line (the JSON object does not end)".to_string()
            } else {
                format!("not JSON: {e}")
            };
            Error::invalid(path, line, "line", what)
        })?;
        let Value::Object(obj) = v else {
            return Err(Error::invalid(
                path,
                line,
                "line",
                "not a JSON object; every LJR line is one object",
            ));
        };
        let (key, val) = only_key(&obj, path, line)?;
        match (key, &header, seen_props) {
            ("header", None, _) => header = Some(parse_header(val, path, line)?),
            ("header", Some(_), _) => {
                return Err(Error::invalid(
                    path,
                    line,
                    "header",
                    "a second header; only the first line is the header",
                ));
            }
            (_, None, _) => {
                return Err(Error::invalid(
                    path,
                    line,
                    key,
                    "the first line of an LJR record must be its `header`",
                ));
            }
            ("prop", Some(h), _) => {
                apply_props(val, "prop", &mut props, path, line)?;
                if seen_props {
                    rec.property_changes += 1;
                }
                seen_props = true;
                // A configuration change may change the channel count or the CAN unit.
                cfg = Some(config(h, &props, path, line)?);
            }
            ("frame", Some(_), false) => {
                return Err(Error::invalid(
                    path,
                    line,
                    "frame",
                    "the second line of an LJR record must be its `prop` line",
                ));
            }
            ("frame", Some(_), true) => {
                let Some(c) = &cfg else {
                    return Err(Error::invalid(path, line, "prop", "no properties read"));
                };
                let frame = val
                    .as_object()
                    .ok_or_else(|| Error::invalid(path, line, "frame", "must be an object"))?;
                let echoes = match frame.get("echoes") {
                    None => {
                        if frame.contains_key("states") {
                            rec.states_only_frames += 1;
                            // Still check the time's shape.
                            frame_prop_time(frame, path, line)?;
                            continue;
                        }
                        return Err(Error::invalid(
                            path,
                            line,
                            "frame",
                            "a frame carries `echoes` or `states`, this one neither",
                        ));
                    }
                    Some(e) => e.as_array().ok_or_else(|| {
                        Error::invalid(path, line, "frame.echoes", "must be an array")
                    })?,
                };
                let (ts, field) = match frame.get("ts") {
                    Some(t) => (
                        as_ms(t).ok_or_else(|| {
                            Error::invalid(
                                path,
                                line,
                                "frame.ts",
                                format!("must be an integer number of milliseconds >= 0, got {t}"),
                            )
                        })?,
                        "frame.ts".to_string(),
                    ),
                    None => frame_prop_time(frame, path, line)?.ok_or_else(|| {
                        Error::invalid(
                            path,
                            line,
                            "frame.ts",
                            "the frame has no `ts` and no property 6657 (timestamp) in \
                             `echoes_prop` or `states`",
                        )
                    })?,
                };
                if let Some((prev, pl)) = last
                    && ts <= prev
                {
                    return Err(Error::invalid(
                        path,
                        line,
                        field,
                        format!(
                            "frame times must increase: {ts} ms after {prev} ms (line {pl}); \
                             a repeated time is a duplicate frame"
                        ),
                    ));
                }
                last = Some((ts, line));
                let f = reduce_echoes(echoes, c, max_range_m, &mut rec).map_err(|(k, m)| {
                    Error::invalid(path, line, format!("frame.echoes[{k}]"), m)
                })?;
                rec.channels = c.channels;
                rec.frames.push(LjrFrame {
                    line,
                    timestamp_ms: ts,
                    distances: f.0,
                    amplitudes: f.1,
                });
            }
            (other, Some(_), _) => {
                return Err(Error::invalid(
                    path,
                    line,
                    other,
                    format!("unknown LJR line `{other}`; expected `header`, `prop` or `frame`"),
                ));
            }
        }
    }
    let Some(h) = header else {
        return Err(Error::invalid(
            path,
            1,
            "header",
            "empty record: an LJR record starts with its header line",
        ));
    };
    let Some(c) = cfg else {
        return Err(Error::invalid(
            path,
            text.lines().count().max(1),
            "prop",
            "truncated record: the header and the `prop` line are required",
        ));
    };
    if rec.frames.is_empty() {
        rec.channels = c.channels;
    }
    rec.header = h;
    Ok(rec)
}

type Reduced = (Vec<Option<f32>>, Vec<f32>);

/// One distance per channel: the nearest valid echo. `Err((echo index, message))` on a
/// malformed echo.
fn reduce_echoes(
    echoes: &[Value],
    c: &Config,
    max_range_m: f64,
    rec: &mut LjrRecording,
) -> std::result::Result<Reduced, (usize, String)> {
    let mut d: Vec<Option<f32>> = vec![None; c.channels];
    let mut a = vec![0.0f32; c.channels];
    for (k, e) in echoes.iter().enumerate() {
        let arr = e
            .as_array()
            .ok_or((k, format!("an echo is an array, got {e}")))?;
        if arr.len() != 4 && arr.len() != 8 {
            return Err((
                k,
                format!(
                    "an echo is [channel, distance, amplitude, flags] (SDK up to 4.3.0.396) or \
                     [channel, distance, amplitude, flags, x, y, z, timestamp] (4.3.0.675 on); \
                     got {} elements",
                    arr.len()
                ),
            ));
        }
        let limit = c.channels + c.reference;
        let ch = arr[0].as_u64().ok_or((
            k,
            format!("channel must be an integer >= 0, got {}", arr[0]),
        ))?;
        if ch as usize >= limit || ch > u32::MAX as u64 {
            return Err((
                k,
                format!(
                    "channel {ch} is outside the device's {} channels (0..{}; properties 4128 × \
                     4129{})",
                    c.channels,
                    c.channels - 1,
                    if c.reference > 0 {
                        format!(", plus {} reference segment(s)", c.reference)
                    } else {
                        String::new()
                    }
                ),
            ));
        }
        let dist = arr[1]
            .as_f64()
            .ok_or((k, format!("distance must be a number, got {}", arr[1])))?;
        let amp = arr[2]
            .as_f64()
            .ok_or((k, format!("amplitude must be a number, got {}", arr[2])))?;
        let flags = arr[3]
            .as_u64()
            .ok_or((k, format!("flags must be an integer >= 0, got {}", arr[3])))?;
        if arr.len() == 8 {
            for (j, name) in [(4, "x"), (5, "y"), (6, "z")] {
                if !arr[j].is_number() {
                    return Err((k, format!("{name} must be a number, got {}", arr[j])));
                }
            }
            if as_ms(&arr[7]).is_none() && arr[7].as_u64().is_none() {
                return Err((
                    k,
                    format!("timestamp must be an integer >= 0, got {}", arr[7]),
                ));
            }
        }
        let ch = ch as usize;
        if ch >= c.channels {
            rec.reference_echoes += 1;
            continue;
        }
        if flags & 1 == 0 || dist < 0.0 {
            rec.invalid_echoes += 1;
            continue;
        }
        let metres = dist * c.to_metres;
        if metres > max_range_m {
            rec.beyond_range_echoes += 1;
            continue;
        }
        let m = metres as f32;
        if d[ch].is_none_or(|cur| m < cur) {
            d[ch] = Some(m);
            a[ch] = amp as f32;
        }
    }
    Ok((d, a))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fixture(name: &str) -> std::path::PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../data_specs/examples/ljr")
            .join(name)
    }

    fn parse(s: &str) -> Result<LjrRecording> {
        parse_ljr(s.as_bytes(), Path::new("x.ljr"), 50.0)
    }

    const M16: &str = "{\"header\":{\"prot_version\":1,\"devicetype\":9,\"protocol\":4,\"timestamp\":1}}\n{\"prop\":[{\"id\":4128,\"val\":16},{\"id\":4129,\"val\":1}]}\n";

    #[test]
    fn sdk_4_3_0_396_record_reduces_to_the_nearest_valid_echo() -> Result<()> {
        let r = read_ljr_recording(&fixture("m16-usb-sdk-4.3.0.396.ljr"), 50.0)?;
        assert_eq!(r.header.devicetype, 9);
        assert_eq!(r.header.protocol, Some(4));
        assert_eq!(r.header.timestamp_s, Some(1_700_000_000));
        assert_eq!(r.channels, 16);
        assert_eq!((r.states_only_frames, r.property_changes), (1, 1));
        assert_eq!(r.frames.len(), 2);
        let f = &r.frames[0];
        assert_eq!((f.line, f.timestamp_ms), (3, 120_040));
        assert_eq!(f.distances[0], Some(2.5), "nearest of 2.5 and 7.75");
        assert_eq!(f.amplitudes[0], 310.25, "the chosen echo's amplitude");
        assert_eq!(f.distances[1], Some(2.375));
        assert_eq!(f.distances[3], Some(1.9375), "flags 9: bit 0 set = valid");
        assert_eq!(
            f.distances[4], None,
            "a negative distance is an invalid echo"
        );
        assert_eq!(f.distances[5], None, "flags 0 = invalid");
        assert_eq!(f.distances[15], Some(0.875));
        assert_eq!(f.distances.iter().filter(|d| d.is_some()).count(), 4);
        let g = &r.frames[1];
        assert_eq!((g.line, g.timestamp_ms), (6, 120_120));
        assert_eq!((g.distances[2], g.amplitudes[2]), (Some(1.125), 99.0));
        assert_eq!(g.distances[7], Some(3.0));
        assert_eq!(g.distances[14], None, "60.5 m is beyond the 50 m range");
        assert_eq!((r.invalid_echoes, r.beyond_range_echoes), (2, 1));
        let recs = r.leddar_records(Path::new("x.ljr"), "walk", |_| Some(Label::Negative))?;
        assert_eq!(recs.len(), 2);
        assert_eq!(recs[1].distances[2], Some(1.125));
        assert_eq!(recs[1].timestamp_ms, Some(120_120));
        assert_eq!(recs[1].session.as_deref(), Some("walk"));
        Ok(())
    }

    #[test]
    fn sdk_4_3_0_675_record_takes_its_time_from_property_6657() -> Result<()> {
        let r = read_ljr_recording(&fixture("m16-laser-sdk-4.3.0.675.ljr"), 50.0)?;
        assert_eq!(r.header.devicetype, 14);
        assert_eq!((r.states_only_frames, r.property_changes), (1, 1));
        let t: Vec<(usize, i64)> = r.frames.iter().map(|f| (f.line, f.timestamp_ms)).collect();
        assert_eq!(t, [(4, 250_020), (6, 250_060)]);
        let f = &r.frames[0];
        assert_eq!(f.distances[0], Some(2.5), "the nearer echo has flags 0");
        assert_eq!(f.distances[6], Some(1.75));
        assert_eq!(f.distances[9], None, "negative distance");
        assert_eq!(f.distances[15], Some(0.875));
        assert_eq!(
            (r.frames[1].distances[1], r.frames[1].amplitudes[1]),
            (Some(2.0), 120.0)
        );
        r.require_16_channels(Path::new("x"))?;
        Ok(())
    }

    #[test]
    fn can_recordings_are_read_in_their_can_unit() -> Result<()> {
        let r = read_ljr_recording(&fixture("m16-can-cm.ljr"), 50.0)?;
        assert_eq!(r.frames[0].distances[0], Some(2.5), "250 cm");
        assert_eq!(r.frames[0].distances[8], Some(1.25));
        assert_eq!(
            r.frames[1].distances[0],
            Some(2.5),
            "2500 mm after the unit changed mid-file"
        );
        let no_unit = "{\"header\":{\"prot_version\":1,\"devicetype\":9,\"protocol\":5}}\n{\"prop\":[{\"id\":4128,\"val\":16}]}\n";
        let e = parse(no_unit).unwrap_err().to_string();
        assert!(e.starts_with("x.ljr:2: field `prop[id=11145239]`"), "{e}");
        assert!(e.contains("0xAA1017"), "{e}");
        let bad_unit = "{\"header\":{\"prot_version\":1,\"devicetype\":9,\"protocol\":5}}\n{\"prop\":[{\"id\":11145239,\"val\":7}]}\n";
        let e = parse(bad_unit).unwrap_err().to_string();
        assert!(e.contains("x.ljr:2: field `prop[id=11145239].val`"), "{e}");
        Ok(())
    }

    #[test]
    fn the_defines_example_shape_reads_and_a_vu8_is_refused_by_name() -> Result<()> {
        let p = fixture("vu8-defines-shape.ljr");
        let r = read_ljr_recording(&p, 50.0)?;
        assert_eq!((r.header.devicetype, r.header.protocol), (13, None));
        assert_eq!(
            r.channels, 8,
            "a Vu8 without 4128/4129 has its own 8 channels"
        );
        assert_eq!(r.frames.len(), 1);
        assert_eq!(r.frames[0].timestamp_ms, 1_000_500);
        assert_eq!(r.frames[0].distances[2], Some(4.0), "flags 9 is valid");
        assert_eq!(r.frames[0].distances[7], Some(0.5));
        assert_eq!(r.property_changes, 1);
        let e = read_ljr(&p, Label::Positive, "s", 50.0)
            .unwrap_err()
            .to_string();
        assert!(e.contains(":1: field `header.devicetype`"), "{e}");
        assert!(e.contains("devicetype 13 (LeddarVu8)"), "{e}");
        Ok(())
    }

    /// LeddarTech's own example (LdLjrDefines.h), when `../shared/real` lies beside the
    /// checkout: every channel's distance is its echo's value, exactly.
    #[test]
    fn leddartech_example_reads_exactly() -> Result<()> {
        let p = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../../shared/real/leddar/LeddarSDK_ljr_doc_example_minified.ljr");
        if !p.is_file() {
            println!("skipped: {} is absent", p.display());
            return Ok(());
        }
        let r = read_ljr_recording(&p, 50.0)?;
        assert_eq!(r.header.devicetype, 13);
        assert_eq!(r.header.timestamp_s, Some(1_539_197_928));
        assert_eq!((r.channels, r.frames.len(), r.property_changes), (8, 1, 1));
        assert_eq!(r.frames[0].timestamp_ms, 6_346_777);
        // The expected values straight from the file's echoes.
        let text = std::fs::read_to_string(&p).unwrap();
        let frame: Value = serde_json::from_str(text.lines().nth(2).unwrap()).unwrap();
        let echoes = frame["frame"]["echoes"].as_array().unwrap();
        assert_eq!(echoes.len(), 8);
        for e in echoes {
            let ch = e[0].as_u64().unwrap() as usize;
            let d = e[1].as_f64().unwrap() as f32;
            assert_eq!(r.frames[0].distances[ch], Some(d), "channel {ch}");
            assert_eq!(r.frames[0].amplitudes[ch], e[2].as_f64().unwrap() as f32);
        }
        let e = read_ljr(&p, Label::Positive, "s", 50.0)
            .unwrap_err()
            .to_string();
        assert!(e.contains("devicetype 13 (LeddarVu8)"), "{e}");
        Ok(())
    }

    #[test]
    fn channel_count_is_4128_times_4129_and_reference_segments_are_left_out() -> Result<()> {
        let two_rows = "{\"header\":{\"prot_version\":1,\"devicetype\":8}}\n{\"prop\":[{\"id\":4128,\"val\":8},{\"id\":4129,\"val\":2},{\"id\":4131,\"val\":1}]}\n{\"frame\":{\"ts\":1,\"echoes\":[[15,1.0,1.0,1],[16,0.1,1.0,1]]}}\n";
        let r = parse(two_rows)?;
        assert_eq!(r.channels, 16);
        assert_eq!(r.frames[0].distances[15], Some(1.0));
        assert_eq!(r.reference_echoes, 1);
        let eight = "{\"header\":{\"prot_version\":1,\"devicetype\":9}}\n{\"prop\":[{\"id\":4128,\"val\":8}]}\n{\"frame\":{\"ts\":1,\"echoes\":[[8,1.0,1.0,1]]}}\n";
        let e = parse(eight).unwrap_err().to_string();
        assert!(e.starts_with("x.ljr:3: field `frame.echoes[0]`"), "{e}");
        assert!(e.contains("outside the device's 8 channels"), "{e}");
        let unknown = "{\"header\":{\"prot_version\":1,\"devicetype\":18}}\n{\"prop\":[]}\n";
        let e = parse(unknown).unwrap_err().to_string();
        assert!(e.contains("x.ljr:2: field `prop[id=4128]`"), "{e}");
        assert!(e.contains("devicetype 18 (Pixell)"), "{e}");
        Ok(())
    }

    #[test]
    fn a_frame_may_hold_only_states_and_blank_lines_are_skipped() -> Result<()> {
        let s = format!(
            "{M16}\n{{\"frame\":{{\"states\":[{{\"id\":6657,\"val\":5}}]}}}}\n{{\"frame\":{{\"echoes\":[],\"states\":[{{\"id\":6657,\"val\":9}}]}}}}\n"
        );
        let r = parse(&s)?;
        assert_eq!(r.states_only_frames, 1);
        assert_eq!(r.frames.len(), 1);
        assert_eq!((r.frames[0].line, r.frames[0].timestamp_ms), (5, 9));
        assert!(
            r.frames[0].distances.iter().all(Option::is_none),
            "no entry = no echo"
        );
        Ok(())
    }

    /// Every bad input names the file, the line and the field.
    #[test]
    fn bad_input_names_file_line_and_field() {
        let frame = |body: &str| format!("{M16}{{\"frame\":{body}}}\n");
        let cases: Vec<(String, &str)> = vec![
            (String::new(), "x.ljr:1: field `header`"),
            (
                format!("{M16}{{\"frame\":{{\"ts\":1,\"echoes\":[[0,1."),
                "x.ljr:3: field `line`: truncated line",
            ),
            (format!("{M16}[1,2]\n"), "x.ljr:3: field `line`: not a JSON object"),
            (format!("{M16}{{\"event\":{{}}}}\n"), "x.ljr:3: field `event`: unknown LJR line"),
            (
                format!("{M16}{{\"frame\":{{}},\"prop\":[]}}\n"),
                "x.ljr:3: field `prop`",
            ),
            (
                frame("{\"ts\":1,\"echoes\":[[0,1.0,1.0]]}"),
                "x.ljr:3: field `frame.echoes[0]`: an echo is",
            ),
            (
                frame("{\"ts\":1,\"echoes\":[[0,1.0,1.0,1,0,0,0]]}"),
                "x.ljr:3: field `frame.echoes[0]`: an echo is",
            ),
            (
                frame("{\"ts\":1,\"echoes\":[[0,1.0,1.0,1],[16,1.0,1.0,1]]}"),
                "x.ljr:3: field `frame.echoes[1]`: channel 16 is outside the device's 16",
            ),
            (
                frame("{\"ts\":1,\"echoes\":[[0,\"far\",1.0,1]]}"),
                "x.ljr:3: field `frame.echoes[0]`: distance must be a number",
            ),
            (
                format!(
                    "{M16}{{\"frame\":{{\"ts\":7,\"echoes\":[]}}}}\n{{\"frame\":{{\"ts\":7,\"echoes\":[]}}}}\n"
                ),
                "x.ljr:4: field `frame.ts`: frame times must increase: 7 ms after 7 ms (line 3)",
            ),
            (
                format!(
                    "{M16}{{\"frame\":{{\"echoes\":[],\"echoes_prop\":[{{\"id\":6657,\"val\":9}}]}}}}\n{{\"frame\":{{\"echoes\":[],\"echoes_prop\":[{{\"id\":6657,\"val\":8}}]}}}}\n"
                ),
                "x.ljr:4: field `frame.echoes_prop[0].val`: frame times must increase",
            ),
            (
                frame("{\"echoes\":[]}"),
                "x.ljr:3: field `frame.ts`: the frame has no `ts` and no property 6657",
            ),
            (
                frame("{\"ts\":-5,\"echoes\":[]}"),
                "x.ljr:3: field `frame.ts`",
            ),
            (
                "{\"header\":{\"prot_version\":1,\"devicetype\":9}}\n{\"frame\":{\"ts\":1,\"echoes\":[]}}\n".into(),
                "x.ljr:2: field `frame`: the second line",
            ),
            (
                "{\"prop\":[]}\n".into(),
                "x.ljr:1: field `prop`: the first line",
            ),
            (
                format!("{M16}{{\"header\":{{\"prot_version\":1,\"devicetype\":9}}}}\n"),
                "x.ljr:3: field `header`: a second header",
            ),
            (
                "{\"header\":{\"prot_version\":2,\"devicetype\":9}}\n{\"prop\":[]}\n".into(),
                "x.ljr:1: field `header.prot_version`",
            ),
            (
                "{\"header\":{\"prot_version\":1}}\n".into(),
                "x.ljr:1: field `header.devicetype`: is missing",
            ),
            (
                "{\"header\":{\"prot_version\":1,\"devicetype\":9}}\n".into(),
                "x.ljr:1: field `prop`: truncated record",
            ),
            (
                "{\"header\":{\"prot_version\":1,\"devicetype\":9}}\n{\"prop\":[{\"id\":4128,\"val\":\"16\"}]}\n".into(),
                "x.ljr:2: field `prop[id=4128].val`",
            ),
            (
                "{\"header\":{\"prot_version\":1,\"devicetype\":9}}\n{\"prop\":[{\"val\":1}]}\n".into(),
                "x.ljr:2: field `prop[0].id`",
            ),
            (
                frame("{\"ts\":1,\"echoes\":[],\"states\":[{\"id\":6657,\"val\":\"x\"}]}").replace("\"ts\":1,", ""),
                "x.ljr:3: field `frame.states[0].val`",
            ),
        ];
        for (text, want) in cases {
            match parse(&text) {
                Err(e @ Error::Invalid { .. }) => {
                    let msg = e.to_string();
                    assert!(
                        msg.starts_with(want),
                        "for {text:?}: got {msg:?}, want {want:?}"
                    )
                }
                other => panic!("expected Invalid for {text:?}, got {other:?}"),
            }
        }
    }
}
