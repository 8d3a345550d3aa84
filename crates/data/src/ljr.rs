//! LeddarSDK LJR record reader (JSON lines), as accepted by curbfuse; data_specs/ljr.md is the
//! normative description and data_specs/examples/walker-ljr/ a dataset of two example records.
//!
//! Line 1 is the header `{"type":"header","format":"ljr","version":1,…}`, line 2 the properties
//! `{"type":"properties","channel_count":16,"distance_unit":"m",…}`, then one
//! `{"type":"frame","ts":<ms>,"echoes":[[channel, distance, amplitude, flags],…]}` per line.
//! Channels are 0-based (0..15); an echo is valid when `flags & 1 == 1`; per channel the nearest
//! valid echo within the sensor's maximum range is used, a channel without one is no echo.
//! Blank lines are skipped; any other line is an error naming file, line and field.
use std::path::Path;

use serde_json::Value;

use crate::error::{Error, Result};
use crate::preprocess::N_CHANNELS;
use crate::spec::{Label, LeddarDistances, LeddarRecord, Tags};

/// The LJR format version this reader accepts.
pub const LJR_VERSION: i64 = 1;

/// Read an LJR file; every frame gets `label` and `session`.
pub fn read_ljr(
    path: &Path,
    label: Label,
    session: &str,
    max_range_m: f64,
) -> Result<Vec<LeddarRecord>> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    parse_ljr(&bytes, path, label, session, max_range_m)
}

fn get<'a>(
    obj: &'a serde_json::Map<String, Value>,
    key: &str,
    path: &Path,
    line: usize,
) -> Result<&'a Value> {
    obj.get(key)
        .ok_or_else(|| Error::invalid(path, line, key, "required key is missing"))
}

/// Parse LJR bytes (`path` names the file in errors). Never panics on arbitrary input.
pub fn parse_ljr(
    bytes: &[u8],
    path: &Path,
    label: Label,
    session: &str,
    max_range_m: f64,
) -> Result<Vec<LeddarRecord>> {
    let text = std::str::from_utf8(bytes).map_err(|e| {
        let line = bytes[..e.valid_up_to()]
            .iter()
            .filter(|&&b| b == b'\n')
            .count()
            + 1;
        Error::invalid(path, line, "line", "not valid UTF-8")
    })?;
    let mut stage = 0u8; // 0 = expect header, 1 = expect properties, 2 = frames
    let mut scale = 1.0f64;
    let mut out = Vec::new();
    let mut last_ts: Option<(i64, usize)> = None;
    for (i, raw) in text.lines().enumerate() {
        let line = i + 1;
        let l = raw.trim();
        if l.is_empty() {
            continue;
        }
        let v: Value = serde_json::from_str(l)
            .map_err(|e| Error::invalid(path, line, "line", format!("not a JSON object: {e}")))?;
        let Value::Object(obj) = v else {
            return Err(Error::invalid(path, line, "line", "not a JSON object"));
        };
        let ty = get(&obj, "type", path, line)?
            .as_str()
            .ok_or_else(|| Error::invalid(path, line, "type", "must be a string"))?;
        match (stage, ty) {
            (0, "header") => {
                let f = get(&obj, "format", path, line)?;
                if f.as_str() != Some("ljr") {
                    return Err(Error::invalid(
                        path,
                        line,
                        "format",
                        format!("expected \"ljr\", got {f}"),
                    ));
                }
                let ver = get(&obj, "version", path, line)?;
                if ver.as_i64() != Some(LJR_VERSION) {
                    return Err(Error::invalid(
                        path,
                        line,
                        "version",
                        format!(
                            "unsupported LJR version {ver}; this reader supports {LJR_VERSION}"
                        ),
                    ));
                }
                stage = 1;
            }
            (0, other) => {
                return Err(Error::invalid(
                    path,
                    line,
                    "type",
                    format!("the first line must be the header, got type \"{other}\""),
                ));
            }
            (1, "properties") => {
                let n = get(&obj, "channel_count", path, line)?;
                if n.as_u64() != Some(N_CHANNELS as u64) {
                    return Err(Error::invalid(
                        path,
                        line,
                        "channel_count",
                        format!("must be {N_CHANNELS} (Leddar M16), got {n}"),
                    ));
                }
                scale = match obj.get("distance_unit").map(|u| u.as_str()) {
                    None | Some(Some("m")) => 1.0,
                    Some(Some("mm")) => 0.001,
                    Some(_) => {
                        return Err(Error::invalid(
                            path,
                            line,
                            "distance_unit",
                            "must be \"m\" or \"mm\"",
                        ));
                    }
                };
                stage = 2;
            }
            (1, other) => {
                return Err(Error::invalid(
                    path,
                    line,
                    "type",
                    format!("the second line must be the properties, got type \"{other}\""),
                ));
            }
            (_, "frame") => {
                let ts = get(&obj, "ts", path, line)?.as_i64().ok_or_else(|| {
                    Error::invalid(
                        path,
                        line,
                        "ts",
                        "must be an integer number of milliseconds",
                    )
                })?;
                if let Some((prev, pl)) = last_ts
                    && ts <= prev
                {
                    return Err(Error::invalid(
                        path,
                        line,
                        "ts",
                        format!(
                            "timestamps must increase: {ts} ms after {prev} ms (line {pl}); a \
                             repeated timestamp is a duplicate frame"
                        ),
                    ));
                }
                last_ts = Some((ts, line));
                let echoes = get(&obj, "echoes", path, line)?
                    .as_array()
                    .ok_or_else(|| Error::invalid(path, line, "echoes", "must be an array"))?;
                let (distances, amplitudes) = nearest_echoes(echoes, scale, max_range_m)
                    .map_err(|(k, m)| Error::invalid(path, line, format!("echoes[{k}]"), m))?;
                out.push(LeddarRecord {
                    line,
                    label,
                    session: Some(session.to_string()),
                    timestamp_ms: Some(ts),
                    split: None,
                    distances,
                    amplitudes: Some(amplitudes),
                    tags: Tags::new(),
                });
            }
            (_, other) => {
                return Err(Error::invalid(
                    path,
                    line,
                    "type",
                    format!("unexpected line type \"{other}\" (expected \"frame\")"),
                ));
            }
        }
    }
    if stage < 2 {
        return Err(Error::invalid(
            path,
            text.lines().count().max(1),
            "line",
            "truncated LJR: header and properties lines are required",
        ));
    }
    Ok(out)
}

/// Reduce a frame's echoes to one distance per channel: the nearest valid echo (flags bit 0
/// set, within `max_range_m`). `Err((echo index, message))` on a malformed echo.
fn nearest_echoes(
    echoes: &[Value],
    scale: f64,
    max_range_m: f64,
) -> std::result::Result<(LeddarDistances, [f32; N_CHANNELS]), (usize, String)> {
    let mut d: LeddarDistances = [None; N_CHANNELS];
    let mut a = [0.0f32; N_CHANNELS];
    for (k, e) in echoes.iter().enumerate() {
        let arr = e.as_array().filter(|a| a.len() == 4).ok_or((
            k,
            "an echo is [channel, distance, amplitude, flags]".to_string(),
        ))?;
        let ch = arr[0]
            .as_u64()
            .filter(|&c| (c as usize) < N_CHANNELS)
            .ok_or((
                k,
                format!("channel must be an integer 0..15, got {}", arr[0]),
            ))? as usize;
        let dist = arr[1]
            .as_f64()
            .filter(|x| x.is_finite() && *x >= 0.0)
            .ok_or((k, format!("distance must be a number >= 0, got {}", arr[1])))?
            * scale;
        let amp = arr[2]
            .as_f64()
            .filter(|x| x.is_finite())
            .ok_or((k, format!("amplitude must be a number, got {}", arr[2])))?;
        let flags = arr[3]
            .as_u64()
            .ok_or((k, format!("flags must be an integer >= 0, got {}", arr[3])))?;
        if flags & 1 == 0 || dist > max_range_m {
            continue;
        }
        let dist = dist as f32;
        if d[ch].is_none_or(|cur| dist < cur) {
            d[ch] = Some(dist);
            a[ch] = amp as f32;
        }
    }
    Ok((d, a))
}

#[cfg(test)]
mod tests {
    use super::*;

    const HEAD: &str = "{\"type\":\"header\",\"format\":\"ljr\",\"version\":1}\n{\"type\":\"properties\",\"channel_count\":16,\"distance_unit\":\"m\"}\n";

    fn parse(s: &str) -> Result<Vec<LeddarRecord>> {
        parse_ljr(
            s.as_bytes(),
            Path::new("x.ljr"),
            Label::Positive,
            "s1",
            50.0,
        )
    }

    #[test]
    fn nearest_valid_echo_wins_and_missing_is_none() -> Result<()> {
        let s = format!(
            "{HEAD}{{\"type\":\"frame\",\"ts\":10,\"echoes\":[[0,3.0,100,1],[0,2.0,50,1],[0,1.0,9,0],[15,60.0,1,1]]}}\n"
        );
        let r = parse(&s)?;
        assert_eq!(r.len(), 1);
        assert_eq!(r[0].distances[0], Some(2.0));
        assert_eq!(r[0].amplitudes.map(|a| a[0]), Some(50.0));
        assert_eq!(r[0].distances[1], None);
        assert_eq!(r[0].distances[15], None, "beyond max range is no echo");
        assert_eq!(r[0].line, 3);
        assert_eq!(r[0].timestamp_ms, Some(10));
        Ok(())
    }

    #[test]
    fn bad_lines_name_line_and_field() {
        let cases = [
            ("", 1, "line"),
            (&*format!("{HEAD}not json\n"), 3, "line"),
            (
                &*format!("{HEAD}{{\"type\":\"frame\",\"echoes\":[]}}\n"),
                3,
                "ts",
            ),
            (
                &*format!("{HEAD}{{\"type\":\"frame\",\"ts\":1,\"echoes\":[[16,1,1,1]]}}\n"),
                3,
                "echoes[0]",
            ),
            (
                &*format!("{HEAD}{{\"type\":\"frame\",\"ts\":1,\"echoes\":[[1,-1,1,1]]}}\n"),
                3,
                "echoes[0]",
            ),
            (
                &*format!(
                    "{HEAD}{{\"type\":\"frame\",\"ts\":5,\"echoes\":[]}}\n{{\"type\":\"frame\",\"ts\":5,\"echoes\":[]}}\n"
                ),
                4,
                "ts",
            ),
            ("{\"type\":\"frame\",\"ts\":1,\"echoes\":[]}\n", 1, "type"),
        ];
        for (text, want_line, want_field) in cases {
            match parse(text) {
                Err(Error::Invalid { line, field, .. }) => {
                    assert_eq!((line, field.as_str()), (want_line, want_field), "{text}")
                }
                other => panic!("expected Invalid for {text:?}, got {other:?}"),
            }
        }
    }
}
