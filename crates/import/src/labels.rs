//! Time-range labels: a CSV `session,start_ms,end_ms,label[,tags]` that labels the frames of a
//! walk by time (camera clock, milliseconds). A range covers `start_ms <= t < end_ms`; the
//! ranges of one session must come in time order and must not overlap. `tags` holds
//! `key=value` pairs separated by `;` (condition tags of the frames in the range).
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use curb_data::{Error, Label, Result, Tags};
use curb_fs::AtPath;

/// One labelled time range.
#[derive(Debug, Clone, PartialEq)]
pub struct LabelRange {
    /// 1-based line in the labels file.
    pub line: usize,
    /// First millisecond of the range (inclusive).
    pub start_ms: i64,
    /// End of the range (exclusive), milliseconds.
    pub end_ms: i64,
    /// Label of the frames in the range.
    pub label: Label,
    /// Condition tags of the frames in the range.
    pub tags: Tags,
}

/// A labels file: per session, its ranges in time order.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TimeLabels {
    /// The file the ranges came from.
    pub path: PathBuf,
    /// Session → ranges, sorted by start, not overlapping.
    pub sessions: BTreeMap<String, Vec<LabelRange>>,
}

impl TimeLabels {
    /// Read and check a labels file.
    pub fn read(path: &Path) -> Result<Self> {
        let bytes = std::fs::read(path).at(path)?;
        Self::parse(&bytes, path)
    }

    /// Parse labels CSV bytes (`path` names the file in errors).
    pub fn parse(bytes: &[u8], path: &Path) -> Result<Self> {
        let mut rdr = csv::ReaderBuilder::new()
            .has_headers(false)
            .flexible(true)
            .trim(csv::Trim::All)
            .from_reader(bytes.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(bytes));
        let mut rec = csv::StringRecord::new();
        let bad_csv = |e: csv::Error| {
            let line = e.position().map_or(0, |p| p.line() as usize);
            Error::invalid(path, line, "line", format!("not CSV: {e}"))
        };
        if !rdr.read_record(&mut rec).map_err(bad_csv)? {
            return Err(Error::invalid(
                path,
                1,
                "header",
                "empty file: no header row",
            ));
        }
        let header: Vec<String> = rec.iter().map(str::to_string).collect();
        let want = ["session", "start_ms", "end_ms", "label"];
        if header.len() < 4
            || header[..4] != want
            || (header.len() == 5 && header[4] != "tags")
            || header.len() > 5
        {
            return Err(Error::invalid(
                path,
                1,
                "header",
                format!(
                    "the header must be `session,start_ms,end_ms,label` or \
                     `session,start_ms,end_ms,label,tags`, got `{}`",
                    header.join(",")
                ),
            ));
        }
        let mut out = TimeLabels {
            path: path.to_path_buf(),
            sessions: BTreeMap::new(),
        };
        while rdr.read_record(&mut rec).map_err(bad_csv)? {
            let line = rec.position().map_or(0, |p| p.line() as usize);
            if rec.iter().all(str::is_empty) {
                continue;
            }
            if rec.len() != header.len() {
                return Err(Error::invalid(
                    path,
                    line,
                    "line",
                    format!("{} cells, the header has {}", rec.len(), header.len()),
                ));
            }
            let session = rec[0].to_string();
            if session.is_empty() {
                return Err(Error::invalid(path, line, "session", "empty session"));
            }
            let ms = |i: usize, name: &str| -> Result<i64> {
                rec[i].parse::<i64>().map_err(|_| {
                    Error::invalid(
                        path,
                        line,
                        name,
                        format!(
                            "must be an integer number of milliseconds, got `{}`",
                            &rec[i]
                        ),
                    )
                })
            };
            let start_ms = ms(1, "start_ms")?;
            let end_ms = ms(2, "end_ms")?;
            if end_ms <= start_ms {
                return Err(Error::invalid(
                    path,
                    line,
                    "end_ms",
                    format!("the range ends ({end_ms}) at or before it starts ({start_ms})"),
                ));
            }
            let label = Label::parse(&rec[3]).ok_or_else(|| {
                Error::invalid(
                    path,
                    line,
                    "label",
                    format!("must be `positive` or `negative`, got `{}`", &rec[3]),
                )
            })?;
            let tags = if header.len() == 5 {
                parse_tags(&rec[4]).map_err(|m| Error::invalid(path, line, "tags", m))?
            } else {
                Tags::new()
            };
            let ranges = out.sessions.entry(session.clone()).or_default();
            if let Some(prev) = ranges.last() {
                if start_ms < prev.start_ms {
                    return Err(Error::invalid(
                        path,
                        line,
                        "start_ms",
                        format!(
                            "out of order: session `{session}` range starting at {start_ms} ms \
                             comes after the one starting at {} ms (line {}); list each \
                             session's ranges in time order",
                            prev.start_ms, prev.line
                        ),
                    ));
                }
                if start_ms < prev.end_ms {
                    return Err(Error::invalid(
                        path,
                        line,
                        "start_ms",
                        format!(
                            "overlaps: session `{session}` range {start_ms}..{end_ms} ms starts \
                             before the range of line {} ends ({} ms)",
                            prev.line, prev.end_ms
                        ),
                    ));
                }
            }
            ranges.push(LabelRange {
                line,
                start_ms,
                end_ms,
                label,
                tags,
            });
        }
        if out.sessions.is_empty() {
            return Err(Error::invalid(path, 1, "line", "no label ranges"));
        }
        Ok(out)
    }

    /// The range of `session` that covers time `t_ms`, if any.
    pub fn at(&self, session: &str, t_ms: i64) -> Option<&LabelRange> {
        let ranges = self.sessions.get(session)?;
        let i = ranges.partition_point(|r| r.start_ms <= t_ms);
        ranges[..i].last().filter(|r| t_ms < r.end_ms)
    }
}

/// `key=value;key=value` → tags (empty text = no tags).
fn parse_tags(s: &str) -> std::result::Result<Tags, String> {
    let mut tags = Tags::new();
    for part in s.split(';').map(str::trim).filter(|p| !p.is_empty()) {
        let (k, v) = part
            .split_once('=')
            .ok_or_else(|| format!("a tag is `key=value`, got `{part}`"))?;
        let (k, v) = (k.trim(), v.trim());
        if k.is_empty() || v.is_empty() {
            return Err(format!(
                "a tag is `key=value` with both non-empty, got `{part}`"
            ));
        }
        if curb_data::read::is_reserved_column(k) {
            return Err(format!(
                "`{k}` is a reserved column name and cannot be a tag"
            ));
        }
        if tags.insert(k.to_string(), v.to_string()).is_some() {
            return Err(format!("tag `{k}` given twice"));
        }
    }
    Ok(tags)
}

/// How the frames of an import get their labels.
#[derive(Debug, Clone)]
pub enum Labelling {
    /// By time, from a labels file; frames outside every range are left out.
    Ranges(TimeLabels),
    /// One label for the whole input.
    Whole(Label),
}

impl Labelling {
    /// The label and tags of a frame of `session` at `t_ms` (camera clock); `None` = left out.
    pub fn label(&self, session: &str, t_ms: i64) -> Option<(Label, Tags)> {
        match self {
            Labelling::Whole(l) => Some((*l, Tags::new())),
            Labelling::Ranges(r) => r.at(session, t_ms).map(|r| (r.label, r.tags.clone())),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(s: &str) -> Result<TimeLabels> {
        TimeLabels::parse(s.as_bytes(), Path::new("labels.csv"))
    }

    #[test]
    fn ranges_label_by_time_half_open() -> Result<()> {
        let l = parse(
            "session,start_ms,end_ms,label,tags\nw1,1000,2000,negative,light=dusk\nw1,2000,2500,positive,\nw2,0,10,positive,surface=wet;light=day\n",
        )?;
        assert_eq!(l.at("w1", 999), None, "before the first range");
        assert_eq!(l.at("w1", 1000).map(|r| r.label), Some(Label::Negative));
        assert_eq!(l.at("w1", 1999).map(|r| r.line), Some(2));
        assert_eq!(l.at("w1", 2000).map(|r| r.label), Some(Label::Positive));
        assert_eq!(l.at("w1", 2500), None, "end is exclusive");
        assert_eq!(l.at("w3", 5), None, "unknown session");
        let w2 = l.at("w2", 3).unwrap();
        assert_eq!(w2.tags.get("surface").map(String::as_str), Some("wet"));
        assert_eq!(l.at("w1", 1500).unwrap().tags.len(), 1);
        Ok(())
    }

    #[test]
    fn bad_labels_name_the_line_and_field() {
        let h = "session,start_ms,end_ms,label\n";
        let cases = [
            ("", "labels.csv:1: field `header`"),
            ("a,b,c,d\n", "labels.csv:1: field `header`"),
            (
                &*format!("{h}w,10,20,positive\nw,15,30,negative\n"),
                "labels.csv:3: field `start_ms`: overlaps",
            ),
            (
                &*format!("{h}w,10,20,positive\nw,0,5,negative\n"),
                "labels.csv:3: field `start_ms`: out of order",
            ),
            (
                &*format!("{h}w,10,10,positive\n"),
                "labels.csv:2: field `end_ms`",
            ),
            (
                &*format!("{h}w,x,10,positive\n"),
                "labels.csv:2: field `start_ms`",
            ),
            (&*format!("{h}w,1,10,curb\n"), "labels.csv:2: field `label`"),
            (
                &*format!("{h},1,10,positive\n"),
                "labels.csv:2: field `session`",
            ),
            (&*format!("{h}w,1,10\n"), "labels.csv:2: field `line`"),
            (
                "session,start_ms,end_ms,label,tags\nw,1,10,positive,wet\n",
                "labels.csv:2: field `tags`",
            ),
            (
                "session,start_ms,end_ms,label,tags\nw,1,10,positive,d01=3\n",
                "labels.csv:2: field `tags`",
            ),
        ];
        for (text, want) in cases {
            let e = parse(text).unwrap_err().to_string();
            assert!(e.starts_with(want), "{text:?}: got {e:?}, want {want:?}");
        }
    }

    #[test]
    fn other_sessions_may_interleave() -> Result<()> {
        let l = parse(
            "session,start_ms,end_ms,label\na,10,20,positive\nb,0,5,negative\na,20,30,negative\n",
        )?;
        assert_eq!(l.sessions["a"].len(), 2);
        assert_eq!(l.at("b", 0).map(|r| r.label), Some(Label::Negative));
        Ok(())
    }
}
