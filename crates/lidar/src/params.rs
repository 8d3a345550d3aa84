//! The detection parameter file (`--params FILE.toml`): [`DetectParams`] as TOML, unknown keys
//! refused, ranges checked, errors naming the file; [`defaults_toml`] prints the defaults.
use std::path::Path;

use curb_config::{ConfigError, Source};
use curb_fs::AtPath;

use crate::error::{Error, Result};
use crate::pipeline::DetectParams;

/// The default parameters as TOML (what `curbfuse lidar params` prints).
pub fn defaults_toml() -> String {
    toml::to_string(&DetectParams::default()).unwrap_or_default()
}

fn unknown_keys(file: &toml::Table, known: &toml::Table, prefix: &str, out: &mut Vec<String>) {
    for (k, v) in file {
        let name = if prefix.is_empty() {
            k.clone()
        } else {
            format!("{prefix}.{k}")
        };
        match (v, known.get(k)) {
            (_, None) => out.push(name),
            (toml::Value::Table(f), Some(toml::Value::Table(d))) => unknown_keys(f, d, &name, out),
            _ => {}
        }
    }
}

/// Parse parameter TOML (`path` only names the file in errors): every key must be one of
/// [`DetectParams`]'s (absent keys keep their defaults) and every value in range; errors name the
/// file, the line and the key.
pub fn parse_params(path: &Path, text: &str) -> Result<DetectParams> {
    let origin = path.display().to_string();
    let src = Source::new(&origin, text);
    let table: toml::Table = src.parse()?;
    let known: toml::Table = toml::from_str(&defaults_toml()).unwrap_or_default();
    let mut unknown = Vec::new();
    unknown_keys(&table, &known, "", &mut unknown);
    // The first in the file is the one whose line the error gives.
    unknown.sort_by_key(|k| src.line_of(k));
    if let Some(first) = unknown.first() {
        let e = ConfigError::new(
            first.as_str(),
            format!(
                "unknown parameter{} {} (`curbfuse lidar params` lists them)",
                if unknown.len() > 1 { "s" } else { "" },
                unknown
                    .iter()
                    .map(|k| format!("`{k}`"))
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        );
        return Err(src.locate(e).into());
    }
    // Lay the file over the defaults, so that a partial table (say `[profile.igpr.theta]` with
    // one key) keeps the defaults of the keys it leaves out.
    let mut merged = known;
    overlay(&mut merged, table);
    let p: DetectParams = toml::Value::Table(merged)
        .try_into()
        .map_err(|e: toml::de::Error| {
            // The merged table has no spans: the file alone, read again, finds the line.
            match toml::from_str::<DetectParams>(text) {
                Err(e2) if e2.message() == e.message() => src.toml_error(&e2),
                _ => src.locate(ConfigError::new("", e.message().trim_end())),
            }
        })?;
    p.check().map_err(|e| match e {
        Error::Config(e) => Error::Config(src.locate(e)),
        other => other,
    })?;
    Ok(p)
}

/// Read a parameter file (see [`parse_params`]).
pub fn read_params(path: &Path) -> Result<DetectParams> {
    let text = std::fs::read_to_string(path).at(path)?;
    parse_params(path, &text)
}

fn overlay(base: &mut toml::Table, top: toml::Table) {
    for (k, v) in top {
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(t)) => overlay(b, t),
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn defaults_round_trip_and_partial_files_keep_defaults() {
        let p = parse_params(Path::new("d.toml"), &defaults_toml()).unwrap();
        assert_eq!(p, DetectParams::default());
        let p = parse_params(
            Path::new("p.toml"),
            "[profile]\nobstacle_height_m = 0.05\n[profile.igpr.theta]\nlength = 8.0\n",
        )
        .unwrap();
        assert_eq!(p.profile.obstacle_height_m, 0.05);
        assert_eq!(p.profile.igpr.theta.length, 8.0);
        assert_eq!(p.candidates, DetectParams::default().candidates);
    }

    #[test]
    fn unknown_keys_bad_types_and_ranges_name_the_file() {
        let err =
            |name: &str, text: &str| parse_params(Path::new(name), text).unwrap_err().to_string();
        let e = err("u.toml", "[profile.igpr.theta]\nlenght = 8.0\n");
        assert!(
            e.starts_with("u.toml:2: key `profile.igpr.theta.lenght`: unknown parameter"),
            "{e}"
        );
        let e = err("t.toml", "[candidates]\n\nmax_height_m = \"high\"\n");
        assert!(
            e.starts_with("t.toml:3: key `candidates.max_height_m`"),
            "{e}"
        );
        let e = err("r.toml", "[candidates]\nmax_height_m = -1.0\n");
        assert_eq!(e, "r.toml:2: key `candidates.max_height_m`: must be > 0");
        let e = err(
            "s.toml",
            "[candidates]\nring_step_m = 0.04\nring_step_face_points = 11\n",
        );
        assert_eq!(
            e,
            "s.toml:3: key `candidates.ring_step_face_points`: must be at most 10"
        );
        // A nested table's own check reports the key under its parent, on its line.
        let e = err(
            "n.toml",
            "[profile]\nl_g_m = 2.0\n\n[profile.igpr.theta]\nlength = -3.0\n",
        );
        assert_eq!(e, "n.toml:5: key `profile.igpr.theta.length`: must be > 0");
        let e = err(
            "c.toml",
            "[chains]\nmin_rings = 3\nlink_per_range_gap = -1.0\n",
        );
        assert_eq!(e, "c.toml:3: key `chains.link_per_range_gap`: must be ≥ 0");
        let e = err("w.toml", "[chains]\nstraight_width_m = -0.1\n");
        assert_eq!(e, "w.toml:2: key `chains.straight_width_m`: must be ≥ 0");
    }
}
