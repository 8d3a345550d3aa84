//! Per-frame predictions as CSV (`curbfuse val --predictions`): one row per evaluated frame, so
//! errors can be sorted, filtered and joined with other per-frame data.
use std::collections::BTreeSet;

use crate::error::{Error, Result};
use crate::metrics::Prediction;

/// The fixed leading columns; every tag key of any prediction follows, sorted by name.
pub const PREDICTION_COLUMNS: [&str; 8] = [
    "id",
    "session",
    "timestamp_ms",
    "truth",
    "predicted",
    "p_positive",
    "logit_negative",
    "logit_positive",
];

/// The CSV text of `preds`, in their order: [`PREDICTION_COLUMNS`] then one column per tag key
/// (sorted); a missing value (no session, no logits, a tag the frame lacks) is an empty field.
pub fn predictions_csv(preds: &[Prediction]) -> Result<String> {
    let keys: BTreeSet<&str> = preds
        .iter()
        .flat_map(|p| p.tags.keys().map(String::as_str))
        .collect();
    let mut w = csv::Writer::from_writer(Vec::new());
    let bad = |e: csv::Error| Error::Invalid(format!("writing predictions CSV: {e}"));
    let header = PREDICTION_COLUMNS
        .iter()
        .copied()
        .chain(keys.iter().copied());
    w.write_record(header).map_err(bad)?;
    for p in preds {
        let opt = |v: Option<String>| v.unwrap_or_default();
        let mut row = vec![
            p.id.clone(),
            opt(p.session.clone()),
            opt(p.timestamp_ms.map(|t| t.to_string())),
            p.truth.to_string(),
            p.predicted.to_string(),
            format!("{:.6}", p.p_positive),
            opt(p.logits.map(|l| format!("{:.6}", l[0]))),
            opt(p.logits.map(|l| format!("{:.6}", l[1]))),
        ];
        row.extend(keys.iter().map(|k| opt(p.tags.get(*k).cloned())));
        w.write_record(&row).map_err(bad)?;
    }
    let bytes = w
        .into_inner()
        .map_err(|e| Error::Invalid(format!("writing predictions CSV: {e}")))?;
    String::from_utf8(bytes).map_err(|e| Error::Invalid(format!("predictions CSV: {e}")))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use curb_data::Label;

    use super::*;

    fn pred(truth: Label, logits: [f32; 2], id: &str, tags: &[(&str, &str)]) -> Prediction {
        let mut p = Prediction::from_logits(truth, logits, id.into(), 0.5);
        p.tags = tags
            .iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect();
        p
    }

    #[test]
    fn one_row_per_frame_with_the_union_of_tags() {
        let mut a = pred(Label::Positive, [0.0, 2.0], "a,1.png", &[("wet", "1")]);
        a.session = Some("s1".into());
        a.timestamp_ms = Some(500);
        let b = pred(Label::Negative, [0.0, 1.0], "b.png", &[("light", "night")]);
        let text = predictions_csv(&[a, b]).unwrap();
        let mut r = csv::Reader::from_reader(text.as_bytes());
        let header: Vec<String> = r.headers().unwrap().iter().map(String::from).collect();
        let mut want: Vec<&str> = PREDICTION_COLUMNS.to_vec();
        want.extend(["light", "wet"]);
        assert_eq!(header, want);
        let rows: Vec<csv::StringRecord> = r.records().map(|x| x.unwrap()).collect();
        assert_eq!(rows.len(), 2);
        // The comma in the id is quoted, not a column break.
        assert_eq!(&rows[0][0], "a,1.png");
        assert_eq!(
            (&rows[0][1], &rows[0][2], &rows[0][8], &rows[0][9]),
            ("s1", "500", "", "1")
        );
        assert_eq!((&rows[1][3], &rows[1][4]), ("negative", "positive"));
        let p: f32 = rows[1][5].parse().unwrap();
        assert!((p - 1.0 / (1.0 + (-1.0f32).exp())).abs() < 1e-5, "{p}");
        assert_eq!((&rows[1][1], &rows[1][8], &rows[1][9]), ("", "night", ""));
    }
}
