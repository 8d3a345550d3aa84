//! Curb chains: a curb is a line that crosses ring after ring, so candidates are linked to their
//! neighbours on nearby rings, and the chains that cross too few rings are dropped (the foot of
//! a bush, a kerb stone of a flower bed, a bump on the road: a few points on one or two rings),
//! as are the short ones that are not straight (the border of a terrain patch). A candidate left
//! out stays when it lies on the line of kept candidates around it: where a straight curb runs
//! nearly along a ring, consecutive rings meet it metres apart (a ring of range r and the next
//! one dr farther meet a curb tangent to the first about √(2 r dr) apart, 4.5 m at 14 m), so
//! the candidates near the tangent point link to nothing, though they continue a curb line.
use crate::candidates::CurbPoint;

/// Chain parameters.
///
/// | Name | Default | Purpose |
/// |---|---|---|
/// | `min_rings` | 3 | a chain must cross at least this many rings (0 = no chain test) |
/// | `min_points` | 4 | … and hold at least this many candidates |
/// | `min_length_m` | 5.0 | … and reach at least this far (the diagonal of its extent), metres … |
/// | `straight_length_m` | 2.0 | … or at least this far when it is straight: |
/// | `straight_width_m` | 0.05 | … its candidates within this (root mean square) of their line, metres (0 = no straight rule) |
/// | `link_m` | 1.0 | two candidates link within this horizontal distance … |
/// | `link_per_m` | 0.05 | … plus this fraction of the nearer one's range (rings part with range) … |
/// | `link_per_range_gap` | 1.0 | … plus this times the difference of their ranges (a curb crossing the rings at a slant), or when one lies behind the other within `link_m` across the ray |
/// | `ring_gap` | 3 | … when their rings differ by at most this |
/// | `line_reach_m` | 8.0 | a candidate left out stays when the kept ones within this distance, metres, lie on one line (0 = no line rule) … |
/// | `line_width_m` | 0.15 | … it and they within this of that line, metres (they as root mean square) |
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ChainParams {
    /// Rings a chain must cross (0 = keep every candidate).
    pub min_rings: usize,
    /// Candidates a chain must hold.
    pub min_points: usize,
    /// Horizontal extent a chain must reach (the diagonal of its bounding box), metres …
    pub min_length_m: f64,
    /// … or, when it is straight, this extent, metres (a piece of curb between two driveways) …
    pub straight_length_m: f64,
    /// … straight meaning its candidates lie within this root-mean-square distance of their
    /// principal line, metres (the border of a bush or a terrain patch zigzags); 0 = no
    /// straight rule.
    pub straight_width_m: f64,
    /// Link distance, metres …
    pub link_m: f64,
    /// … plus this fraction of the nearer candidate's range …
    pub link_per_m: f64,
    /// … plus this times the difference of the two ranges.
    pub link_per_range_gap: f64,
    /// Largest ring difference of two linked candidates.
    pub ring_gap: u16,
    /// A candidate outside every kept chain stays when the kept candidates within this
    /// horizontal distance, metres, lie on a line it lies on too (0 = no such rule) …
    pub line_reach_m: f64,
    /// … within this distance of that line, metres (and they within it as root mean square).
    pub line_width_m: f64,
}

impl Default for ChainParams {
    fn default() -> Self {
        ChainParams {
            min_rings: 3,
            min_points: 4,
            min_length_m: 5.0,
            straight_length_m: 2.0,
            straight_width_m: 0.05,
            link_m: 1.0,
            link_per_m: 0.05,
            link_per_range_gap: 1.0,
            ring_gap: 3,
            line_reach_m: 8.0,
            line_width_m: 0.15,
        }
    }
}

/// Keep the candidates whose chain crosses at least `min_rings` rings, holds at least
/// `min_points` of them and reaches `min_length_m` (or `straight_length_m` when it is straight
/// within `straight_width_m`); the order of `curbs` is kept.
pub fn keep_chains(curbs: &[CurbPoint], p: &ChainParams) -> Vec<CurbPoint> {
    if p.min_rings == 0 || curbs.is_empty() {
        return curbs.to_vec();
    }
    let n = curbs.len();
    let mut parent: Vec<usize> = (0..n).collect();
    fn root(parent: &mut [usize], mut i: usize) -> usize {
        while parent[i] != i {
            parent[i] = parent[parent[i]];
            i = parent[i];
        }
        i
    }
    // Two candidates of nearby rings link when they lie within the reach of each other (which
    // grows with their range and with the gap between their ranges: a curb that crosses the
    // rings at a slant meets consecutive rings metres apart), or when one lies straight beyond
    // the other as seen from the sensor (within `link_m` across the ray: at long range the
    // rings part by metres, and a curb along the road crosses them one behind the other).
    // Every pair is tried: a scan has a few hundred candidates.
    let reach = |c: &CurbPoint| p.link_m + p.link_per_m * f64::from(c.range_m);
    let azimuth: Vec<f64> = curbs
        .iter()
        .map(|c| f64::from(c.y).atan2(f64::from(c.x)))
        .collect();
    for i in 0..n {
        let a = &curbs[i];
        for j in i + 1..n {
            let b = &curbs[j];
            if a.ring.abs_diff(b.ring) > p.ring_gap {
                continue;
            }
            let (dx, dy) = (f64::from(b.x - a.x), f64::from(b.y - a.y));
            let near = if a.range_m < b.range_m { a } else { b };
            let mut daz = (azimuth[i] - azimuth[j]).abs();
            if daz > std::f64::consts::PI {
                daz = 2.0 * std::f64::consts::PI - daz;
            }
            let across = daz * f64::from(near.range_m);
            let limit =
                reach(near) + p.link_per_range_gap * f64::from((a.range_m - b.range_m).abs());
            if dx * dx + dy * dy <= limit.powi(2) || across <= p.link_m {
                let (ri, rj) = (root(&mut parent, i), root(&mut parent, j));
                parent[ri] = rj;
            }
        }
    }
    let roots: Vec<usize> = (0..n).map(|i| root(&mut parent, i)).collect();
    #[derive(Default)]
    struct Chain {
        count: usize,
        rings: Vec<u16>,
        lo: [f32; 2],
        hi: [f32; 2],
        /// Sums of x, y, x², y², xy (metres), for the spread across the principal line.
        sums: [f64; 5],
    }
    impl Chain {
        /// Root-mean-square distance of the candidates from their principal line, metres:
        /// the square root of the smaller eigenvalue of their 2 × 2 covariance.
        fn width(&self) -> f64 {
            let n = self.count as f64;
            let [sx, sy, sxx, syy, sxy] = self.sums;
            let (mx, my) = (sx / n, sy / n);
            let (cxx, cyy, cxy) = (sxx / n - mx * mx, syy / n - my * my, sxy / n - mx * my);
            let half = (cxx + cyy) / 2.0;
            let small = half - (half * half - (cxx * cyy - cxy * cxy)).max(0.0).sqrt();
            small.max(0.0).sqrt()
        }
    }
    let mut members: std::collections::HashMap<usize, Chain> = Default::default();
    for (i, &r) in roots.iter().enumerate() {
        let c = &curbs[i];
        let e = members.entry(r).or_insert_with(|| Chain {
            lo: [c.x, c.y],
            hi: [c.x, c.y],
            ..Chain::default()
        });
        e.count += 1;
        e.rings.push(c.ring);
        let (x, y) = (f64::from(c.x), f64::from(c.y));
        for (s, v) in e.sums.iter_mut().zip([x, y, x * x, y * y, x * y]) {
            *s += v;
        }
        e.lo = [e.lo[0].min(c.x), e.lo[1].min(c.y)];
        e.hi = [e.hi[0].max(c.x), e.hi[1].max(c.y)];
    }
    let kept: std::collections::HashSet<usize> = members
        .into_iter()
        .filter_map(|(r, mut c)| {
            c.rings.sort_unstable();
            c.rings.dedup();
            let length = f64::from(c.hi[0] - c.lo[0]).hypot(f64::from(c.hi[1] - c.lo[1]));
            let reaches = length >= p.min_length_m
                || (p.straight_width_m > 0.0
                    && length >= p.straight_length_m
                    && c.width() <= p.straight_width_m);
            (c.count >= p.min_points && c.rings.len() >= p.min_rings && reaches).then_some(r)
        })
        .collect();
    let keep: Vec<bool> = roots.iter().map(|r| kept.contains(r)).collect();
    let on_line: Vec<bool> = if p.line_reach_m > 0.0 {
        let chained: Vec<&CurbPoint> = curbs
            .iter()
            .zip(&keep)
            .filter(|(_, k)| **k)
            .map(|(c, _)| c)
            .collect();
        curbs
            .iter()
            .zip(&keep)
            .map(|(c, &k)| !k && lies_on_line(c, &chained, p))
            .collect()
    } else {
        vec![false; n]
    };
    curbs
        .iter()
        .zip(keep.iter().zip(&on_line))
        .filter(|(_, (k, l))| **k || **l)
        .map(|(c, _)| *c)
        .collect()
}

/// Whether the kept candidates within `line_reach_m` of `c` (at least `min_points` of them, on
/// at least `min_rings` rings) lie within `line_width_m` (root mean square) of their principal
/// line, and `c` lies within `line_width_m` of it too.
fn lies_on_line(c: &CurbPoint, chained: &[&CurbPoint], p: &ChainParams) -> bool {
    let near: Vec<&&CurbPoint> = chained
        .iter()
        .filter(|k| f64::from(k.x - c.x).hypot(f64::from(k.y - c.y)) <= p.line_reach_m)
        .collect();
    if near.len() < p.min_points.max(2) {
        return false;
    }
    let mut rings: Vec<u16> = near.iter().map(|k| k.ring).collect();
    rings.sort_unstable();
    rings.dedup();
    if rings.len() < p.min_rings {
        return false;
    }
    let m = near.len() as f64;
    let mx = near.iter().map(|k| f64::from(k.x)).sum::<f64>() / m;
    let my = near.iter().map(|k| f64::from(k.y)).sum::<f64>() / m;
    let (mut cxx, mut cyy, mut cxy) = (0.0, 0.0, 0.0);
    for k in &near {
        let (dx, dy) = (f64::from(k.x) - mx, f64::from(k.y) - my);
        cxx += dx * dx / m;
        cyy += dy * dy / m;
        cxy += dx * dy / m;
    }
    // The principal direction: the eigenvector of the larger eigenvalue.
    let angle = 0.5 * (2.0 * cxy).atan2(cxx - cyy);
    let (ux, uy) = (angle.cos(), angle.sin());
    let across = |x: f64, y: f64| ((x - mx) * -uy + (y - my) * ux).abs();
    let spread = (near
        .iter()
        .map(|k| across(f64::from(k.x), f64::from(k.y)).powi(2))
        .sum::<f64>()
        / m)
        .sqrt();
    spread <= p.line_width_m && across(f64::from(c.x), f64::from(c.y)) <= p.line_width_m
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cp(x: f32, y: f32, ring: u16) -> CurbPoint {
        CurbPoint {
            index: 0,
            x,
            y,
            z: -1.7,
            ring,
            range_m: (x * x + y * y).sqrt(),
            height_above_road_m: 0.1,
        }
    }

    #[test]
    fn a_curb_across_rings_stays_and_a_lone_bump_goes() {
        // A curb 4 m to the left, crossed by rings 10..20 every 1.2 m ahead.
        let mut curbs: Vec<CurbPoint> = (0..10)
            .map(|k| cp(6.0 + 1.2 * k as f32, 4.0, 10 + k as u16))
            .collect();
        // Two points of one ring on the road to the right, far from the curb.
        curbs.push(cp(8.0, -3.0, 12));
        curbs.push(cp(8.2, -3.0, 12));
        let off = ChainParams {
            min_rings: 0,
            ..ChainParams::default()
        };
        assert_eq!(
            keep_chains(&curbs, &off),
            curbs,
            "min_rings 0 keeps everything"
        );
        let p = ChainParams {
            min_length_m: 0.0,
            ..ChainParams::default()
        };
        let kept = keep_chains(&curbs, &p);
        assert_eq!(kept, curbs[..10], "the curb, in its order");
        // Rings too far apart do not link.
        let sparse: Vec<CurbPoint> = (0..5)
            .map(|k| cp(6.0 + 0.5 * k as f32, 4.0, 10 + 4 * k as u16))
            .collect();
        assert!(keep_chains(&sparse, &p).is_empty());
        // Nor do candidates farther apart than the reach at their range: 2.1 m of arc at 10 m.
        let arc: Vec<CurbPoint> = (0..5)
            .map(|k| {
                let a = (12.0 * k as f32).to_radians();
                cp(10.0 * a.cos(), 10.0 * a.sin(), 10 + k as u16)
            })
            .collect();
        assert!(keep_chains(&arc, &p).is_empty());
        // A curb 16 m to the side meets consecutive rings 2.7 m apart: the gap between their
        // ranges (about 1 m) widens the reach, and the chain stays.
        let slant: Vec<CurbPoint> = (0..6)
            .map(|k| cp(5.0 + 2.7 * k as f32, 16.0, 39 + k as u16))
            .collect();
        assert_eq!(keep_chains(&slant, &p), slant);
        // A chain shorter than `min_length_m` goes: the first curb reaches 10.8 m, this one 13.5.
        let long = ChainParams {
            min_length_m: 12.0,
            straight_width_m: 0.0,
            ..p
        };
        assert_eq!(keep_chains(&slant, &long), slant);
        assert!(keep_chains(&curbs, &long).is_empty());
        assert!(keep_chains(&[], &p).is_empty());
    }

    #[test]
    fn a_short_chain_stays_when_it_is_straight() {
        // 3.2 m of curb between two driveways, 5 m to the left, on rings 20..28: shorter than
        // the 5 m a chain must reach, but straight.
        let straight: Vec<CurbPoint> = (0..9)
            .map(|k| cp(8.0 + 0.4 * k as f32, 5.0, 20 + k as u16))
            .collect();
        let p = ChainParams::default();
        assert_eq!(keep_chains(&straight, &p), straight);
        // The border of a bush over the same span zigzags by 20 cm: it goes.
        let zigzag: Vec<CurbPoint> = straight
            .iter()
            .enumerate()
            .map(|(k, c)| cp(c.x, c.y + if k % 2 == 0 { 0.2 } else { -0.2 }, c.ring))
            .collect();
        assert!(keep_chains(&zigzag, &p).is_empty());
        // Nor does a straight chain shorter than `straight_length_m`.
        assert!(keep_chains(&straight[..4], &p).is_empty());
        // Without the straight rule the straight chain goes too.
        let strict = ChainParams {
            straight_width_m: 0.0,
            ..p
        };
        assert!(keep_chains(&straight, &strict).is_empty());
    }

    #[test]
    fn a_candidate_on_the_line_of_a_kept_chain_stays() {
        // A straight curb 14.2 m to the left, nearly along the rings: rings 37.. of ranges
        // 14.3, 15.0, 15.7 … m meet it at x = √(r² − 14.2²): 1.69, 4.84, 6.70 … The first gap
        // (3.15 m) is beyond the reach at that range (2.4 m), so ring 37's candidate links to
        // nothing.
        let d = 14.2f32;
        let curb: Vec<CurbPoint> = (0..10)
            .map(|k| {
                let r = 14.3 + 0.7 * k as f32;
                cp((r * r - d * d).sqrt(), d, 37 + k as u16)
            })
            .collect();
        let no_line = ChainParams {
            line_reach_m: 0.0,
            ..ChainParams::default()
        };
        assert_eq!(keep_chains(&curb, &no_line), curb[1..]);
        // It lies on the line of the kept candidates within 8 m: it stays.
        let p = ChainParams::default();
        assert_eq!(keep_chains(&curb, &p), curb);
        // A bump 0.5 m off that line 4 m past its end, and a candidate on the line 12 m from
        // the nearest kept one, on rings too far to link, stay out.
        let mut more = curb.clone();
        more.push(cp(19.0, d - 0.5, 52));
        more.push(cp(-7.2, d, 52));
        assert_eq!(keep_chains(&more, &p), curb);
        // … while one 4 m past the end on the line stays (4 kept candidates lie within 8 m).
        let mut past = curb.clone();
        past.push(cp(19.0, d + 0.05, 52));
        assert_eq!(keep_chains(&past, &p), past);
        // Around a bend the kept candidates are not on one line: a candidate inside it, on a ring
        // too far to link, stays out.
        let bend: Vec<CurbPoint> = (0..10)
            .map(|k| {
                let a = (9.0 * k as f32).to_radians();
                cp(5.0 + 6.0 * a.sin(), 8.0 - 6.0 * a.cos(), 20 + k as u16)
            })
            .collect();
        let mut inside = bend.clone();
        inside.push(cp(8.0, 4.0, 40));
        assert_eq!(keep_chains(&inside, &p), bend);
    }
}
