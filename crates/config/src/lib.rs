//! The one reader and checker of curbfuse's TOML files (run and simulator configurations,
//! parameter files, `dataset.toml`).
//!
//! A file is parsed with [`Source::parse`] (unknown keys and wrong types refused by serde), then
//! range-checked by the type's own check, which reports a [`ConfigError`] on a dotted key
//! (`train.lr`, `curriculum[1].epochs`) without knowing where the value came from;
//! [`Source::locate`] then adds the file and the line of that key. So every error, a typo or a
//! value out of range, reads `FILE:LINE: key `KEY`: MESSAGE`.
//!
//! ```
//! use curb_config::{ConfigError, Source, check};
//!
//! #[derive(serde::Deserialize)]
//! #[serde(deny_unknown_fields)]
//! struct Train { lr: f64 }
//! #[derive(serde::Deserialize)]
//! #[serde(deny_unknown_fields)]
//! struct Run { train: Train }
//!
//! let text = "# a run\n[train]\nlr = 7.0\n";
//! let src = Source::new("run.toml", text);
//! let run: Run = src.parse().unwrap();
//! let e = check::real("train.lr", run.train.lr, 1e-6, 1.0).map_err(|e| src.locate(e)).unwrap_err();
//! assert_eq!(e.to_string(), "run.toml:3: key `train.lr`: 7 is outside [0.000001, 1]");
//! ```
use std::fmt;

use serde::de::DeserializeOwned;

/// A configuration value that is wrong: which dotted key, what is wrong, and (once located) the
/// file it came from and its 1-based line.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub struct ConfigError {
    origin: Option<String>,
    line: usize,
    key: String,
    message: String,
}

impl ConfigError {
    /// An error on the dotted `key` (empty for the file as a whole), not yet placed in a file:
    /// checks return these and [`Source::locate`] adds the file and the line.
    pub fn new(key: impl Into<String>, message: impl Into<String>) -> Self {
        ConfigError {
            origin: None,
            line: 0,
            key: key.into(),
            message: message.into(),
        }
    }

    /// The dotted key (`train.lr`, `leddar_sessions[0].session`; empty for the whole file).
    pub fn key(&self) -> &str {
        &self.key
    }

    /// What is wrong with the value.
    pub fn message(&self) -> &str {
        &self.message
    }

    /// Where the configuration came from (a file path, `command line`), once known.
    pub fn origin(&self) -> Option<&str> {
        self.origin.as_deref()
    }

    /// 1-based line of the key in its file; 0 when not known.
    pub fn line(&self) -> usize {
        self.line
    }

    /// The same error on `prefix.key` (a nested table's own check, reported from its parent).
    pub fn within(mut self, prefix: &str) -> Self {
        if !prefix.is_empty() {
            self.key = if self.key.is_empty() {
                prefix.to_string()
            } else if self.key.starts_with('[') {
                format!("{prefix}{}", self.key)
            } else {
                format!("{prefix}.{}", self.key)
            };
        }
        self
    }
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match (&self.origin, self.line) {
            (Some(o), 0) => write!(f, "{o}: ")?,
            (Some(o), l) => write!(f, "{o}:{l}: ")?,
            (None, _) => write!(f, "configuration ")?,
        }
        if !self.key.is_empty() {
            write!(f, "key `{}`: ", self.key)?;
        }
        write!(f, "{}", self.message)
    }
}

/// A TOML text and the name of where it came from (a file path), to parse it and to place
/// errors at the line of their key.
#[derive(Debug, Clone, Copy)]
pub struct Source<'a> {
    origin: &'a str,
    text: &'a str,
}

impl<'a> Source<'a> {
    /// The text of `origin` (a file path as the user wrote it, or a name such as `built-in
    /// default`).
    pub fn new(origin: &'a str, text: &'a str) -> Self {
        Source { origin, text }
    }

    /// The origin this source reports in errors.
    pub fn origin(&self) -> &'a str {
        self.origin
    }

    /// The TOML text.
    pub fn text(&self) -> &'a str {
        self.text
    }

    /// Deserialize the whole text. Bad TOML, unknown keys (with `deny_unknown_fields`) and wrong
    /// types become a [`ConfigError`] at the line and key toml points at.
    pub fn parse<T: DeserializeOwned>(&self) -> Result<T, ConfigError> {
        toml::from_str(self.text).map_err(|e| self.toml_error(&e))
    }

    /// A toml parse error as a located [`ConfigError`].
    pub fn toml_error(&self, e: &toml::de::Error) -> ConfigError {
        let (line, key) = match e.span() {
            Some(span) => self.key_at(span.start),
            None => (0, String::new()),
        };
        ConfigError {
            origin: Some(self.origin.to_string()),
            line,
            key,
            message: e.message().trim_end().to_string(),
        }
    }

    /// Place `e` in this file: its origin becomes this source's and its line that of its key
    /// (see [`Source::line_of`]). An error already placed is returned as it is.
    pub fn locate(&self, mut e: ConfigError) -> ConfigError {
        if e.origin.is_none() {
            e.origin = Some(self.origin.to_string());
            e.line = self.line_of(&e.key);
        }
        e
    }

    /// 1-based line where the dotted `key` is set; failing that, the line of the deepest table
    /// above it that the file opens (where the key would go); 0 when the file has neither.
    pub fn line_of(&self, key: &str) -> usize {
        let entries = entries(self.text);
        if let Some(e) = entries.iter().find(|e| e.path == key) {
            return e.line;
        }
        let mut prefix = key;
        while let Some(cut) = prefix.rfind(['.', '[']) {
            prefix = &prefix[..cut];
            if let Some(e) = entries.iter().find(|e| e.path == prefix) {
                return e.line;
            }
        }
        0
    }

    /// The 1-based line holding byte `offset`, and the dotted key set (or the table opened) on
    /// that line (empty when the line holds neither).
    pub fn key_at(&self, offset: usize) -> (usize, String) {
        let offset = offset.min(self.text.len());
        let line = self.text.as_bytes()[..offset]
            .iter()
            .filter(|&&b| b == b'\n')
            .count()
            + 1;
        let key = entries(self.text)
            .into_iter()
            .find(|e| e.line == line)
            .map(|e| e.path)
            .unwrap_or_default();
        (line, key)
    }
}

/// A key set, or a table opened, on one line.
struct Entry {
    line: usize,
    path: String,
}

/// Every `key = value` line and `[table]` / `[[array]]` header of `text`, with full dotted paths
/// (array elements as `name[i]`). Continuation lines of multi-line arrays and strings are
/// skipped.
fn entries(text: &str) -> Vec<Entry> {
    let mut out = Vec::new();
    let mut table = String::new();
    let mut arrays: Vec<(String, usize)> = Vec::new();
    let mut depth = 0i32;
    let mut in_multiline = false;
    for (i, raw) in text.lines().enumerate() {
        let line = i + 1;
        if in_multiline {
            if raw.matches("\"\"\"").count() % 2 == 1 || raw.matches("'''").count() % 2 == 1 {
                in_multiline = false;
            }
            continue;
        }
        let l = strip_comment(raw).trim();
        if depth > 0 {
            depth += bracket_balance(l);
            continue;
        }
        if l.is_empty() {
            continue;
        }
        if let Some(inner) = l.strip_prefix("[[").and_then(|r| r.strip_suffix("]]")) {
            let name = resolve(&join_key(inner), &arrays);
            let idx = match arrays.iter_mut().find(|(n, _)| *n == name) {
                Some((_, n)) => {
                    *n += 1;
                    *n
                }
                None => {
                    arrays.push((name.clone(), 0));
                    0
                }
            };
            table = format!("{name}[{idx}]");
            out.push(Entry {
                line,
                path: table.clone(),
            });
        } else if let Some(inner) = l.strip_prefix('[').and_then(|r| r.strip_suffix(']')) {
            table = resolve(&join_key(inner), &arrays);
            out.push(Entry {
                line,
                path: table.clone(),
            });
        } else if let Some((k, v)) = split_assignment(l) {
            let key = join_key(k);
            let path = if table.is_empty() {
                key
            } else {
                format!("{table}.{key}")
            };
            out.push(Entry { line, path });
            let v = v.trim_start();
            if (v.starts_with("\"\"\"") && v.matches("\"\"\"").count() == 1)
                || (v.starts_with("'''") && v.matches("'''").count() == 1)
            {
                in_multiline = true;
            } else if v.starts_with('[') {
                depth = bracket_balance(v);
            }
        }
    }
    out
}

/// `a.b[i].c` for a header `a.b.c` whose `a.b` is an array of tables, of which `i` is the last.
fn resolve(path: &str, arrays: &[(String, usize)]) -> String {
    let mut out = String::new();
    for seg in path.split('.') {
        if !out.is_empty() {
            out.push('.');
        }
        out.push_str(seg);
        if let Some((_, i)) = arrays.iter().find(|(n, _)| *n == out)
            && out.len() < path.len()
        {
            out = format!("{out}[{i}]");
        }
    }
    out
}

/// A TOML key (`a . "b" . c`) as a plain dotted path (`a.b.c`).
fn join_key(k: &str) -> String {
    k.split('.')
        .map(|s| s.trim().trim_matches(['"', '\'']))
        .collect::<Vec<_>>()
        .join(".")
}

/// The key and value of `key = value` (the `=` outside quotes), if the line is one.
fn split_assignment(l: &str) -> Option<(&str, &str)> {
    let mut quote = None;
    for (i, c) in l.char_indices() {
        match (quote, c) {
            (None, '"' | '\'') => quote = Some(c),
            (Some(q), c) if c == q => quote = None,
            (None, '=') => return Some((&l[..i], &l[i + 1..])),
            _ => {}
        }
    }
    None
}

/// The line without its `# comment` (a `#` inside a string is kept).
fn strip_comment(l: &str) -> &str {
    let mut quote = None;
    for (i, c) in l.char_indices() {
        match (quote, c) {
            (None, '"' | '\'') => quote = Some(c),
            (Some(q), c) if c == q => quote = None,
            (None, '#') => return &l[..i],
            _ => {}
        }
    }
    l
}

/// Opening minus closing square brackets outside strings.
fn bracket_balance(l: &str) -> i32 {
    let mut quote = None;
    let mut n = 0;
    for c in l.chars() {
        match (quote, c) {
            (None, '"' | '\'') => quote = Some(c),
            (Some(q), c) if c == q => quote = None,
            (None, '[') => n += 1,
            (None, ']') => n -= 1,
            _ => {}
        }
    }
    n
}

/// Range checks that name the key; they return unplaced errors for [`Source::locate`].
pub mod check {
    use std::fmt::Display;

    use crate::ConfigError;

    /// `v` finite and within `[lo, hi]`.
    pub fn real(key: &str, v: f64, lo: f64, hi: f64) -> Result<(), ConfigError> {
        if v.is_finite() && v >= lo && v <= hi {
            Ok(())
        } else {
            Err(ConfigError::new(
                key,
                format!("{v} is outside [{lo}, {hi}]"),
            ))
        }
    }

    /// `v` within `[lo, hi]` (integers and other ordered values).
    pub fn int<T: PartialOrd + Display + Copy>(
        key: &str,
        v: T,
        lo: T,
        hi: T,
    ) -> Result<(), ConfigError> {
        if v >= lo && v <= hi {
            Ok(())
        } else {
            Err(ConfigError::new(
                key,
                format!("{v} is outside [{lo}, {hi}]"),
            ))
        }
    }

    /// A `[min, max]` pair, both finite and within `[lo, hi]`, min ≤ max.
    pub fn real_interval(key: &str, v: [f64; 2], lo: f64, hi: f64) -> Result<(), ConfigError> {
        real(key, v[0], lo, hi)?;
        real(key, v[1], lo, hi)?;
        ordered(key, v)
    }

    /// A `[min, max]` pair within `[lo, hi]`, min ≤ max.
    pub fn int_interval<T: PartialOrd + Display + Copy>(
        key: &str,
        v: [T; 2],
        lo: T,
        hi: T,
    ) -> Result<(), ConfigError> {
        int(key, v[0], lo, hi)?;
        int(key, v[1], lo, hi)?;
        ordered(key, v)
    }

    fn ordered<T: PartialOrd + Display + Copy>(key: &str, v: [T; 2]) -> Result<(), ConfigError> {
        if v[0] > v[1] {
            return Err(ConfigError::new(
                key,
                format!("min {} is above max {}", v[0], v[1]),
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct Session {
        session: String,
        #[serde(default)]
        leddar: Option<Mount>,
    }

    #[derive(Debug, serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct Mount {
        mount_height_m: f64,
    }

    #[derive(Debug, serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct Doc {
        name: String,
        #[serde(default)]
        channels: Vec<f64>,
        #[serde(default)]
        train: Option<toml::Table>,
        #[serde(default)]
        sessions: Vec<Session>,
    }

    const TEXT: &str = "\
# header comment
name = \"walk # one\"   # trailing
channels = [
  1.0, 2.0, # lr = 3
  3.0,
]

[train]
lr = 0.1
\"batch\" . size = 4

[[sessions]]
session = \"a\"

[[sessions]]
session = \"b\"
[sessions.leddar]
mount_height_m = 0.9
";

    #[test]
    fn keys_are_found_on_their_lines() {
        let s = Source::new("d.toml", TEXT);
        assert_eq!(s.line_of("name"), 2);
        assert_eq!(s.line_of("channels"), 3);
        assert_eq!(s.line_of("train"), 8);
        assert_eq!(s.line_of("train.lr"), 9);
        assert_eq!(s.line_of("train.batch.size"), 10);
        assert_eq!(s.line_of("sessions[0].session"), 13);
        assert_eq!(s.line_of("sessions[1].session"), 16);
        assert_eq!(s.line_of("sessions[1].leddar.mount_height_m"), 18);
        // Not set: the table it would go in; nothing at all: 0.
        assert_eq!(s.line_of("train.epochs"), 8);
        assert_eq!(s.line_of("sessions[1].leddar.tilt"), 17);
        assert_eq!(s.line_of("model.width"), 0);
        // `lr = 3` inside the array's comment is not a key.
        assert_eq!(s.line_of("lr"), 0);
    }

    #[test]
    fn parse_errors_name_file_line_and_key() {
        let text = TEXT.replace("mount_height_m = 0.9", "mount_height = 0.9");
        let e = Source::new("d.toml", &text).parse::<Doc>().unwrap_err();
        assert_eq!(e.line(), 18, "{e}");
        assert_eq!(e.key(), "sessions[1].leddar.mount_height", "{e}");
        assert!(
            e.to_string().starts_with(
                "d.toml:18: key `sessions[1].leddar.mount_height`: unknown field `mount_height`"
            ),
            "{e}"
        );
        let text = TEXT.replace("session = \"a\"", "session = 3");
        let e = Source::new("d.toml", &text).parse::<Doc>().unwrap_err();
        assert_eq!((e.line(), e.key()), (13, "sessions[0].session"), "{e}");
        let e = Source::new("x.toml", "name = \n")
            .parse::<Doc>()
            .unwrap_err();
        assert_eq!(e.origin(), Some("x.toml"));
        assert!(e.line() >= 1, "{e}");
        assert!(Source::new("d.toml", TEXT).parse::<Doc>().is_ok());
    }

    #[test]
    fn range_errors_are_placed_once() {
        let s = Source::new("d.toml", TEXT);
        let e = s.locate(check::real("train.lr", 7.0, 0.0, 1.0).unwrap_err());
        assert_eq!(
            e.to_string(),
            "d.toml:9: key `train.lr`: 7 is outside [0, 1]"
        );
        // A second locate (another file) keeps the first placement.
        let again = Source::new("other.toml", "").locate(e.clone());
        assert_eq!(again, e);
        let e = check::int("n", 0u32, 1, 9).unwrap_err();
        assert_eq!(e.to_string(), "configuration key `n`: 0 is outside [1, 9]");
        assert_eq!(e.within("leddar").key(), "leddar.n");
        assert!(check::real("x", f64::NAN, 0.0, 1.0).is_err());
        assert!(check::real_interval("x", [0.5, 0.2], 0.0, 1.0).is_err());
        assert!(check::int_interval("x", [1, 2], 0, 3).is_ok());
    }
}
