//! Train/validation split: the `split` column when given; otherwise stratified by session (no
//! session in both splits), or stratified by frame when there are no sessions; seeded.
//!
//! The stratification is greedy: groups (sessions, or single frames) are sorted by name, shuffled
//! with the seed, and each goes to val when that brings val's per-class counts closer to
//! `val_fraction` of each class. With two or more groups each split gets at least one.
use std::collections::BTreeMap;

use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;

use crate::pairing::Sample;
use crate::spec::{Label, Split};

/// Default share of frames (and sessions) in the validation split.
pub const DEFAULT_VAL_FRACTION: f64 = 0.3;

/// How the split was decided.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SplitMethod {
    /// Every frame had a `split` value.
    Column,
    /// Stratified by session.
    BySession,
    /// Stratified by frame (no sessions).
    ByFrame,
    /// A mix: some frames from the column, the rest stratified.
    Mixed,
}

impl std::fmt::Display for SplitMethod {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            SplitMethod::Column => "split column",
            SplitMethod::BySession => "stratified by session",
            SplitMethod::ByFrame => "stratified by frame",
            SplitMethod::Mixed => "split column + stratified rest",
        })
    }
}

/// Frames per class in each split (index = class index: negative, positive).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ClassBalance {
    /// Train frames per class.
    pub train: [usize; 2],
    /// Val frames per class.
    pub val: [usize; 2],
}

impl std::fmt::Display for ClassBalance {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let row = |f: &mut std::fmt::Formatter<'_>, name: &str, c: [usize; 2]| {
            let n = c[0] + c[1];
            let pos = if n > 0 {
                100.0 * c[1] as f64 / n as f64
            } else {
                0.0
            };
            writeln!(
                f,
                "  {name:<5} {n:>7} frames: negative {:>7}  positive {:>7}  ({pos:.1}% positive)",
                c[0], c[1]
            )
        };
        row(f, "train", self.train)?;
        row(f, "val", self.val)
    }
}

/// The split of every item, how it was made, its class balance and warnings.
#[derive(Debug, Clone, PartialEq)]
pub struct SplitReport {
    /// One split per input item, same order.
    pub splits: Vec<Split>,
    /// How the split was decided.
    pub method: SplitMethod,
    /// Frames per class and split.
    pub balance: ClassBalance,
    /// E.g. "val has no positive frame".
    pub warnings: Vec<String>,
}

/// Split samples (see the module doc). `val_fraction` is clamped to [0, 1].
pub fn assign_splits(samples: &[Sample], val_fraction: f64, seed: u64) -> Vec<Split> {
    split_report(samples, val_fraction, seed).splits
}

/// [`assign_splits`] with the method, class balance and warnings.
pub fn split_report(samples: &[Sample], val_fraction: f64, seed: u64) -> SplitReport {
    let items: Vec<(Label, Option<&str>, Option<Split>)> = samples
        .iter()
        .map(|s| (s.label, s.session.as_deref(), s.split))
        .collect();
    split_items(&items, val_fraction, seed)
}

/// The split rule on bare `(label, session, split column)` items (used for samples and, in
/// by-label pairing, for each stream on its own).
pub fn split_items(
    items: &[(Label, Option<&str>, Option<Split>)],
    val_fraction: f64,
    seed: u64,
) -> SplitReport {
    let frac = if val_fraction.is_nan() {
        0.0
    } else {
        val_fraction.clamp(0.0, 1.0)
    };
    let mut splits: Vec<Option<Split>> = items.iter().map(|i| i.2).collect();
    let n_fixed = splits.iter().flatten().count();

    // Groups of the items without a split value: by session, else one group per frame.
    let mut groups: BTreeMap<(bool, String), (Vec<usize>, [usize; 2])> = BTreeMap::new();
    let mut any_session = false;
    let mut any_frame = false;
    for (i, (label, session, split)) in items.iter().enumerate() {
        if split.is_some() {
            continue;
        }
        let key = match session {
            Some(s) => {
                any_session = true;
                (false, (*s).to_string())
            }
            None => {
                any_frame = true;
                (true, format!("{i:012}"))
            }
        };
        let g = groups.entry(key).or_default();
        g.0.push(i);
        g.1[label.index()] += 1;
    }
    let method = match (n_fixed > 0, any_session, any_frame) {
        (true, false, false) => SplitMethod::Column,
        (true, _, _) => SplitMethod::Mixed,
        (false, true, false) => SplitMethod::BySession,
        (false, false, true) => SplitMethod::ByFrame,
        (false, true, true) => SplitMethod::Mixed,
        (false, false, false) => SplitMethod::Column,
    };

    // One session cannot be split by session: fall back to a per-frame split and say so.
    if any_session && groups.len() == 1 && frac > 0.0 && frac < 1.0 && items.len() - n_fixed >= 2 {
        let by_frame: Vec<(Label, Option<&str>, Option<Split>)> =
            items.iter().map(|i| (i.0, None, i.2)).collect();
        let mut r = split_items(&by_frame, val_fraction, seed);
        r.warnings.insert(
            0,
            "only one session without a split value: split by frame (frames of that walk are \
             in both splits)"
                .to_string(),
        );
        return r;
    }
    let mut groups: Vec<(Vec<usize>, [usize; 2])> = groups.into_values().collect();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    groups.shuffle(&mut rng);
    let mut total = [0f64; 2];
    for g in &groups {
        total[0] += g.1[0] as f64;
        total[1] += g.1[1] as f64;
    }
    let target = [total[0] * frac, total[1] * frac];
    let cost = |v: [f64; 2]| (v[0] - target[0]).powi(2) + (v[1] - target[1]).powi(2);
    let mut val = [0f64; 2];
    let mut in_val = vec![false; groups.len()];
    for (k, g) in groups.iter().enumerate() {
        let with = [val[0] + g.1[0] as f64, val[1] + g.1[1] as f64];
        if cost(with) < cost(val) {
            in_val[k] = true;
            val = with;
        }
    }
    // With two or more groups and 0 < frac < 1, neither split may be empty.
    if groups.len() >= 2 && frac > 0.0 && frac < 1.0 {
        if !in_val.iter().any(|&v| v) {
            if let Some(k) = best_move(&groups, &in_val, val, &cost, true) {
                in_val[k] = true;
            }
        } else if in_val.iter().all(|&v| v)
            && let Some(k) = best_move(&groups, &in_val, val, &cost, false)
        {
            in_val[k] = false;
        }
    }
    for (g, v) in groups.iter().zip(&in_val) {
        for &i in &g.0 {
            splits[i] = Some(if *v { Split::Val } else { Split::Train });
        }
    }
    let splits: Vec<Split> = splits
        .into_iter()
        .map(|s| s.unwrap_or(Split::Train))
        .collect();

    let mut balance = ClassBalance::default();
    for (item, s) in items.iter().zip(&splits) {
        match s {
            Split::Train => balance.train[item.0.index()] += 1,
            Split::Val => balance.val[item.0.index()] += 1,
        }
    }
    let mut warnings = Vec::new();
    for c in 0..2 {
        let name = Label::CLASS_NAMES[c];
        if balance.train[c] + balance.val[c] == 0 {
            continue;
        }
        if balance.val[c] == 0 && frac > 0.0 {
            warnings.push(format!("the val split has no {name} frame"));
        }
        if balance.train[c] == 0 {
            warnings.push(format!("the train split has no {name} frame"));
        }
    }
    SplitReport {
        splits,
        method,
        balance,
        warnings,
    }
}

/// The group whose move (into val when `into_val`, else out of it) gives the lowest cost.
fn best_move(
    groups: &[(Vec<usize>, [usize; 2])],
    in_val: &[bool],
    val: [f64; 2],
    cost: &dyn Fn([f64; 2]) -> f64,
    into_val: bool,
) -> Option<usize> {
    let sign = if into_val { 1.0 } else { -1.0 };
    (0..groups.len())
        .filter(|&k| in_val[k] != into_val)
        .map(|k| {
            let g = groups[k].1;
            let v = [val[0] + sign * g[0] as f64, val[1] + sign * g[1] as f64];
            (k, cost(v))
        })
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(k, _)| k)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn items(n_sessions: usize, per: usize) -> Vec<(Label, Option<String>)> {
        let mut v = Vec::new();
        for s in 0..n_sessions {
            for i in 0..per {
                let l = if (s + i) % 3 == 0 {
                    Label::Positive
                } else {
                    Label::Negative
                };
                v.push((l, Some(format!("walk{s}"))));
            }
        }
        v
    }

    fn run(v: &[(Label, Option<String>)], seed: u64) -> SplitReport {
        let it: Vec<_> = v.iter().map(|(l, s)| (*l, s.as_deref(), None)).collect();
        split_items(&it, 0.3, seed)
    }

    #[test]
    fn no_session_in_both_splits_and_about_30_percent() {
        let v = items(20, 25);
        let r = run(&v, 7);
        assert_eq!(r.method, SplitMethod::BySession);
        let mut by: BTreeMap<&str, Vec<Split>> = BTreeMap::new();
        for ((_, s), sp) in v.iter().zip(&r.splits) {
            by.entry(s.as_deref().unwrap_or("")).or_default().push(*sp);
        }
        for (s, sp) in by {
            assert!(sp.iter().all(|x| *x == sp[0]), "session {s} split across");
        }
        let val = r.balance.val[0] + r.balance.val[1];
        assert!((125..=175).contains(&val), "val {val} of 500");
        assert!(r.warnings.is_empty(), "{:?}", r.warnings);
    }

    #[test]
    fn seeded_and_seed_sensitive() {
        let v = items(20, 5);
        assert_eq!(run(&v, 1), run(&v, 1));
        assert!((0..10).any(|s| run(&v, s).splits != run(&v, 1).splits));
    }

    #[test]
    fn column_wins_and_frames_fallback() {
        let it = vec![
            (Label::Positive, Some("a"), Some(Split::Val)),
            (Label::Negative, Some("a"), Some(Split::Train)),
        ];
        let r = split_items(&it, 0.3, 0);
        assert_eq!(r.splits, vec![Split::Val, Split::Train]);
        assert_eq!(r.method, SplitMethod::Column);
        let it: Vec<_> = (0..100)
            .map(|i| (Label::from_index(i % 2), None, None))
            .collect();
        let r = split_items(&it, 0.3, 0);
        assert_eq!(r.method, SplitMethod::ByFrame);
        assert_eq!(r.balance.val, [15, 15]);
    }

    #[test]
    fn warns_when_val_lacks_a_class() {
        let it = vec![
            (Label::Positive, Some("a"), None),
            (Label::Negative, Some("b"), None),
            (Label::Negative, Some("c"), None),
        ];
        let r = split_items(&it, 0.3, 3);
        assert!(!r.warnings.is_empty());
        assert!(r.splits.contains(&Split::Val) && r.splits.contains(&Split::Train));
    }
}
