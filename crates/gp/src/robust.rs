//! Robust helpers for the iGPR initial training set and frame: Huber-loss line fit by IRLS
//! (paper eq. 15), DBSCAN clustering, and the PCA rotation to a horizontal frame (eqs. 2–3).

/// A line y = slope·x + intercept with the robust residual scale of its fit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Line {
    /// dy/dx.
    pub slope: f64,
    /// y at x = 0.
    pub intercept: f64,
    /// Robust residual scale (1.4826 × median |residual|), units of y.
    pub scale: f64,
}

impl Line {
    /// y on the line at `x`.
    #[inline]
    pub fn at(&self, x: f64) -> f64 {
        self.slope * x + self.intercept
    }
}

/// Weighted least-squares line; falls back to a constant when x has no spread.
fn wls(x: &[f64], y: &[f64], w: &[f64]) -> (f64, f64) {
    let (mut sw, mut sx, mut sy) = (0.0, 0.0, 0.0);
    for i in 0..x.len() {
        sw += w[i];
        sx += w[i] * x[i];
        sy += w[i] * y[i];
    }
    if sw <= 0.0 {
        return (0.0, 0.0);
    }
    let (mx, my) = (sx / sw, sy / sw);
    let (mut sxx, mut sxy) = (0.0, 0.0);
    for i in 0..x.len() {
        let dx = x[i] - mx;
        sxx += w[i] * dx * dx;
        sxy += w[i] * dx * (y[i] - my);
    }
    if sxx <= 1e-300 {
        return (0.0, my);
    }
    let k = sxy / sxx;
    (k, my - k * mx)
}

/// Median of a small slice (copied; NaN-free input); 0 for an empty slice.
pub fn median(v: &[f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let n = s.len();
    if n % 2 == 1 {
        s[n / 2]
    } else {
        0.5 * (s[n / 2 - 1] + s[n / 2])
    }
}

/// Huber-loss line fit by iteratively reweighted least squares: the Huber threshold is
/// `k` × the robust residual scale (never below `min_scale`), 30 iterations at most.
/// Needs ≥ 1 point; with one point (or no x spread) the line is constant.
pub fn huber_line(x: &[f64], y: &[f64], k: f64, min_scale: f64) -> Line {
    let n = x.len();
    let mut w = vec![1.0; n];
    let (mut slope, mut intercept) = wls(x, y, &w);
    let mut r = vec![0.0; n];
    let mut scale = min_scale;
    for _ in 0..30 {
        for i in 0..n {
            r[i] = (y[i] - slope * x[i] - intercept).abs();
        }
        scale = (1.4826 * median(&r)).max(min_scale);
        let delta = k * scale;
        for i in 0..n {
            w[i] = if r[i] <= delta { 1.0 } else { delta / r[i] };
        }
        let (s2, i2) = wls(x, y, &w);
        let done = (s2 - slope).abs() < 1e-12 && (i2 - intercept).abs() < 1e-12;
        slope = s2;
        intercept = i2;
        if done {
            break;
        }
    }
    Line {
        slope,
        intercept,
        scale,
    }
}

/// DBSCAN on 2-D points: cluster label per point (`None` = noise). `eps` in the units of the
/// points; a core point has ≥ `min_pts` neighbours within `eps` (itself included).
pub fn dbscan(x: &[f64], y: &[f64], eps: f64, min_pts: usize) -> Vec<Option<usize>> {
    let n = x.len();
    let eps2 = eps * eps;
    let neigh = |i: usize| -> Vec<usize> {
        (0..n)
            .filter(|&j| {
                let (dx, dy) = (x[i] - x[j], y[i] - y[j]);
                dx * dx + dy * dy <= eps2
            })
            .collect()
    };
    let mut label: Vec<Option<usize>> = vec![None; n];
    let mut visited = vec![false; n];
    let mut next = 0;
    for i in 0..n {
        if visited[i] {
            continue;
        }
        visited[i] = true;
        let nb = neigh(i);
        if nb.len() < min_pts {
            continue;
        }
        let c = next;
        next += 1;
        label[i] = Some(c);
        let mut queue = nb;
        while let Some(j) = queue.pop() {
            if label[j].is_none() {
                label[j] = Some(c);
            }
            if visited[j] {
                continue;
            }
            visited[j] = true;
            let nb2 = neigh(j);
            if nb2.len() >= min_pts {
                queue.extend(nb2);
            }
        }
    }
    label
}

/// A 2-D rigid transform to the PCA frame: u along the principal axis, v across it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rotation2 {
    /// Centroid (x, y) subtracted first (eq. 3).
    pub centre: (f64, f64),
    /// Angle of the principal axis from +x, radians, in (−π/2, π/2].
    pub angle_rad: f64,
}

impl Rotation2 {
    /// Principal-axis frame of the points (eq. 2). Identity angle for fewer than 2 points.
    pub fn pca(x: &[f64], y: &[f64]) -> Self {
        let n = x.len().max(1) as f64;
        let mx = x.iter().sum::<f64>() / n;
        let my = y.iter().sum::<f64>() / n;
        let (mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0);
        for i in 0..x.len() {
            let (dx, dy) = (x[i] - mx, y[i] - my);
            sxx += dx * dx;
            syy += dy * dy;
            sxy += dx * dy;
        }
        Rotation2 {
            centre: (mx, my),
            angle_rad: 0.5 * (2.0 * sxy).atan2(sxx - syy),
        }
    }

    /// (x, y) → (u, v).
    #[inline]
    pub fn forward(&self, x: f64, y: f64) -> (f64, f64) {
        let (c, s) = (self.angle_rad.cos(), self.angle_rad.sin());
        let (dx, dy) = (x - self.centre.0, y - self.centre.1);
        (c * dx + s * dy, -s * dx + c * dy)
    }

    /// (u, v) → (x, y).
    #[inline]
    pub fn inverse(&self, u: f64, v: f64) -> (f64, f64) {
        let (c, s) = (self.angle_rad.cos(), self.angle_rad.sin());
        (c * u - s * v + self.centre.0, s * u + c * v + self.centre.1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn huber_ignores_a_gross_outlier() {
        let x: Vec<f64> = (0..12).map(|i| i as f64 * 0.1).collect();
        let mut y: Vec<f64> = x.iter().map(|v| 0.2 * v + 1.0).collect();
        y[7] += 5.0;
        let l = huber_line(&x, &y, 1.345, 1e-6);
        assert!((l.slope - 0.2).abs() < 1e-3, "slope {}", l.slope);
        assert!((l.intercept - 1.0).abs() < 1e-3);
        // Ordinary least squares is pulled far off by the same outlier.
        let (k, _) = wls(&x, &y, &[1.0; 12]);
        assert!((k - 0.2).abs() > 0.5);
    }

    #[test]
    fn dbscan_separates_two_groups_and_noise() {
        let x = [0.0, 0.1, 0.2, 0.3, 5.0, 5.1, 5.2, 10.0];
        let y = [0.0; 8];
        let l = dbscan(&x, &y, 0.15, 2);
        assert_eq!(l[0], l[3]);
        assert_eq!(l[4], l[6]);
        assert_ne!(l[0], l[4]);
        assert_eq!(l[7], None);
    }

    #[test]
    fn pca_rotates_a_vertical_line_horizontal() {
        let x = [1.0, 1.0, 1.0, 1.0];
        let y = [0.0, 1.0, 2.0, 3.0];
        let r = Rotation2::pca(&x, &y);
        for i in 0..4 {
            let (u, v) = r.forward(x[i], y[i]);
            assert!(v.abs() < 1e-12, "v {v}");
            let (bx, by) = r.inverse(u, v);
            assert!((bx - x[i]).abs() < 1e-12 && (by - y[i]).abs() < 1e-12);
        }
    }
}
