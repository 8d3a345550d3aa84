//! Sequence warning policy: warn when at least `k` of the last `n` frames of a session are
//! predicted positive. Reports misses (a curb approach never warned), false-alarm events per hour
//! of walking and the warning delay in frames.
//!
//! Definitions (per session, frames ordered by timestamp):
//! - a *curb approach* is a maximal run of consecutive truth-positive frames;
//! - it is *warned* when the policy is on at any frame of the run; its *delay* is the index in the
//!   run of the first warned frame (0 = warned on the first positive frame);
//! - a *false-alarm event* is a warning onset (off → on) on a truth-negative frame; a warning that
//!   merely lasts past the end of an approach is not a new event;
//! - walking time is the session's timestamp span plus one frame period (the median frame gap,
//!   or `frame_period_ms` when timestamps are missing).
use std::collections::BTreeMap;

use curb_data::Label;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::metrics::Prediction;

/// A k-of-n warning policy.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct KOfN {
    /// Positive frames needed in the window (1 ≤ k ≤ n).
    pub k: usize,
    /// Window length in frames (≥ 1).
    pub n: usize,
}

impl std::str::FromStr for KOfN {
    type Err = Error;

    /// Parse `K-of-N` (e.g. `3-of-5`) or `K/N`.
    fn from_str(s: &str) -> Result<Self> {
        let bad = || Error::Invalid(format!("policy `{s}`: expected K-of-N, e.g. 3-of-5"));
        let (a, b) = s
            .split_once("-of-")
            .or_else(|| s.split_once('/'))
            .ok_or_else(bad)?;
        let k: usize = a.trim().parse().map_err(|_| bad())?;
        let n: usize = b.trim().parse().map_err(|_| bad())?;
        if k == 0 || n == 0 || k > n {
            return Err(Error::Invalid(format!(
                "policy `{s}`: need 1 <= k <= n, got k={k}, n={n}"
            )));
        }
        Ok(KOfN { k, n })
    }
}

/// Outcome of the policy over all sessions.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PolicyReport {
    /// The policy evaluated.
    pub policy: KOfN,
    /// Sessions evaluated.
    pub sessions: usize,
    /// Curb approaches (runs of positive frames).
    pub approaches: usize,
    /// Approaches never warned.
    pub misses: usize,
    /// False-alarm events (warning onsets on negative frames).
    pub false_alarm_events: usize,
    /// Walking time, hours.
    pub hours: f64,
    /// False-alarm events per hour of walking.
    pub false_alarms_per_hour: f64,
    /// Mean warning delay over warned approaches, frames.
    pub mean_delay_frames: f64,
    /// Largest warning delay over warned approaches, frames.
    pub max_delay_frames: usize,
    /// Per-session detail: session → (approaches, misses, false alarms).
    pub per_session: BTreeMap<String, [usize; 3]>,
}

/// Evaluate a k-of-n policy over predictions grouped by session. Frames without a session form
/// one session `""`; frames without timestamps keep their input order.
pub fn evaluate_policy(
    preds: &[Prediction],
    policy: KOfN,
    frame_period_ms: f64,
) -> Result<PolicyReport> {
    if policy.k == 0 || policy.k > policy.n {
        return Err(Error::Invalid(format!(
            "policy needs 1 <= k <= n, got k={}, n={}",
            policy.k, policy.n
        )));
    }
    let mut sessions: BTreeMap<String, Vec<(usize, &Prediction)>> = BTreeMap::new();
    for (i, p) in preds.iter().enumerate() {
        sessions
            .entry(p.session.clone().unwrap_or_default())
            .or_default()
            .push((i, p));
    }
    let mut rep = PolicyReport {
        policy,
        sessions: sessions.len(),
        approaches: 0,
        misses: 0,
        false_alarm_events: 0,
        hours: 0.0,
        false_alarms_per_hour: 0.0,
        mean_delay_frames: 0.0,
        max_delay_frames: 0,
        per_session: BTreeMap::new(),
    };
    let mut delays = Vec::new();
    for (name, mut frames) in sessions {
        frames.sort_by_key(|(i, p)| (p.timestamp_ms.unwrap_or(i64::MIN), *i));
        let warned: Vec<bool> = (0..frames.len())
            .map(|t| {
                let lo = (t + 1).saturating_sub(policy.n);
                frames[lo..=t]
                    .iter()
                    .filter(|(_, p)| p.predicted == Label::Positive)
                    .count()
                    >= policy.k
            })
            .collect();
        let (mut approaches, mut misses, mut alarms) = (0, 0, 0);
        let mut t = 0;
        while t < frames.len() {
            if frames[t].1.truth == Label::Positive {
                let start = t;
                while t < frames.len() && frames[t].1.truth == Label::Positive {
                    t += 1;
                }
                approaches += 1;
                match (start..t).find(|&u| warned[u]) {
                    Some(u) => delays.push(u - start),
                    None => misses += 1,
                }
            } else {
                if warned[t] && (t == 0 || !warned[t - 1]) {
                    alarms += 1;
                }
                t += 1;
            }
        }
        let ts: Vec<i64> = frames.iter().filter_map(|(_, p)| p.timestamp_ms).collect();
        let ms = if ts.len() == frames.len() && ts.len() >= 2 {
            let mut gaps: Vec<i64> = ts.windows(2).map(|w| w[1] - w[0]).collect();
            gaps.sort_unstable();
            let period = gaps[gaps.len() / 2].max(0) as f64;
            (ts[ts.len() - 1] - ts[0]) as f64 + period
        } else {
            frames.len() as f64 * frame_period_ms
        };
        rep.hours += ms / 3_600_000.0;
        rep.approaches += approaches;
        rep.misses += misses;
        rep.false_alarm_events += alarms;
        rep.per_session.insert(name, [approaches, misses, alarms]);
    }
    if rep.hours > 0.0 {
        rep.false_alarms_per_hour = rep.false_alarm_events as f64 / rep.hours;
    }
    if !delays.is_empty() {
        rep.mean_delay_frames = delays.iter().sum::<usize>() as f64 / delays.len() as f64;
        rep.max_delay_frames = delays.iter().copied().max().unwrap_or(0);
    }
    Ok(rep)
}

impl PolicyReport {
    /// A plain-text summary for the terminal.
    pub fn to_text(&self) -> String {
        format!(
            "policy {}-of-{}: sessions {}, curb approaches {}, missed {}, false-alarm events {} \
             ({:.2}/h over {:.3} h), warning delay mean {:.2} / max {} frames\n",
            self.policy.k,
            self.policy.n,
            self.sessions,
            self.approaches,
            self.misses,
            self.false_alarm_events,
            self.false_alarms_per_hour,
            self.hours,
            self.mean_delay_frames,
            self.max_delay_frames
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use curb_data::Tags;

    fn seq(truth: &str, pred: &str) -> Vec<Prediction> {
        truth
            .chars()
            .zip(pred.chars())
            .enumerate()
            .map(|(i, (t, p))| {
                let l = |c| {
                    if c == '1' {
                        Label::Positive
                    } else {
                        Label::Negative
                    }
                };
                Prediction {
                    truth: l(t),
                    predicted: l(p),
                    p_positive: 0.5,
                    logits: None,
                    session: Some("s".into()),
                    timestamp_ms: Some(i as i64 * 100),
                    tags: Tags::new(),
                    id: String::new(),
                }
            })
            .collect()
    }

    #[test]
    fn parses_policy() -> Result<()> {
        assert_eq!("3-of-5".parse::<KOfN>()?, KOfN { k: 3, n: 5 });
        assert!("6-of-5".parse::<KOfN>().is_err());
        assert!("x".parse::<KOfN>().is_err());
        Ok(())
    }

    #[test]
    fn counts_misses_delay_and_false_alarms() -> Result<()> {
        // approach 1 (frames 2..5) warned at frame 4 with 2-of-3 (delay 2);
        // approach 2 (frames 10..11) never predicted → miss;
        // a false alarm onset at frames 13..14.
        let preds = seq("0011110000110000", "0001110000000110");
        let r = evaluate_policy(&preds, KOfN { k: 2, n: 3 }, 100.0)?;
        assert_eq!(r.approaches, 2);
        assert_eq!(r.misses, 1);
        assert_eq!(r.max_delay_frames, 2);
        assert_eq!(r.false_alarm_events, 1);
        assert!((r.hours - 1.6 / 3600.0).abs() < 1e-12);
        Ok(())
    }

    #[test]
    fn warning_tail_after_approach_is_not_an_alarm() -> Result<()> {
        let preds = seq("0111000", "0111000");
        let r = evaluate_policy(&preds, KOfN { k: 1, n: 3 }, 100.0)?;
        assert_eq!(r.false_alarm_events, 0);
        assert_eq!(r.misses, 0);
        Ok(())
    }
}
