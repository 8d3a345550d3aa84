//! The ablation table: one row per model (camera-only, Leddar-only, fusion, iGPR baseline) with
//! its validation metrics, written as Markdown and CSV.
use std::path::Path;

use curb_data::Label;
use curb_fs::AtPath;

use crate::error::Result;
use crate::metrics::Report;

/// Rows of (model name, its report) on one split.
#[derive(Debug, Clone, Default)]
pub struct ComparisonTable {
    /// (name, report) in display order.
    pub rows: Vec<(String, Report)>,
}

const HEADER: [&str; 9] = [
    "model",
    "n",
    "accuracy",
    "pos_precision",
    "pos_recall",
    "pos_f1",
    "neg_precision",
    "neg_recall",
    "neg_f1",
];

impl ComparisonTable {
    /// Add a row.
    pub fn push(&mut self, name: impl Into<String>, report: Report) {
        self.rows.push((name.into(), report));
    }

    fn cells(&self) -> Vec<Vec<String>> {
        self.rows
            .iter()
            .map(|(name, r)| {
                let p = r.class(Label::Positive);
                let n = r.class(Label::Negative);
                vec![
                    name.clone(),
                    r.n.to_string(),
                    format!("{:.4}", r.accuracy),
                    crate::metrics::fmt_metric(p.precision),
                    crate::metrics::fmt_metric(p.recall),
                    crate::metrics::fmt_metric(p.f1),
                    crate::metrics::fmt_metric(n.precision),
                    crate::metrics::fmt_metric(n.recall),
                    crate::metrics::fmt_metric(n.f1),
                ]
            })
            .collect()
    }

    /// The table as GitHub Markdown.
    pub fn to_markdown(&self) -> String {
        let mut s = format!(
            "| {} |\n|{}\n",
            HEADER.join(" | "),
            "---|".repeat(HEADER.len())
        );
        for row in self.cells() {
            s.push_str(&format!("| {} |\n", row.join(" | ")));
        }
        s
    }

    /// The table as CSV (header once).
    pub fn to_csv(&self) -> String {
        let mut s = HEADER.join(",");
        s.push('\n');
        for row in self.cells() {
            s.push_str(&row.join(","));
            s.push('\n');
        }
        s
    }

    /// Write `<stem>.md` and `<stem>.csv` into `dir`.
    pub fn write(&self, dir: &Path, stem: &str) -> Result<()> {
        for (ext, text) in [("md", self.to_markdown()), ("csv", self.to_csv())] {
            let path = dir.join(format!("{stem}.{ext}"));
            std::fs::write(&path, text).at(path)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::{Prediction, evaluate};

    #[test]
    fn markdown_and_csv_have_one_row_per_model() {
        let preds = vec![Prediction::from_logits(
            Label::Positive,
            [0.0, 1.0],
            "a".into(),
            0.5,
        )];
        let mut t = ComparisonTable::default();
        t.push("fusion", evaluate(&preds));
        t.push("camera", evaluate(&preds));
        let md = t.to_markdown();
        assert_eq!(md.lines().count(), 4);
        assert!(md.contains("| fusion | 1 | 1.0000 |"));
        let csv = t.to_csv();
        assert_eq!(csv.lines().count(), 3);
        assert!(
            csv.lines()
                .nth(2)
                .is_some_and(|l| l.starts_with("camera,1,1.0000"))
        );
    }
}
