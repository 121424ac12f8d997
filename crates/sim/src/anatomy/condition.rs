//! Centreline conditioning for imported (segmented) centrelines: uniform resampling, then a discrete
//! smoothing spline (Whittaker–Henderson, second differences) on positions and radii, bounded so
//! that no point moves more than a stated fraction of the local lumen radius from the raw
//! centreline.
//!
//! Segmented centrelines (3D Slicer / VMTK exports) carry voxel-scale jitter: 0.1–0.5 mm offsets
//! between 1 mm points, i.e. turns of 2–50° from one point to the next. A guidewire tip pressed
//! into such a wall meets a saw-tooth and folds. Smoothing on a length scale of a few mm removes the
//! saw-tooth and keeps the vessel's real bends (a bend of radius ≥ 10 mm loses at most a fraction of
//! the bound).
//!
//! The smoother minimises `Σ w_i |x_i − p_i|² + λ Σ |x_{i−1} − 2 x_i + x_{i+1}|²` with
//! `λ = (smoothing_mm / spacing_mm)^4` (a cut-off wavelength of about `2π · smoothing_mm`), a banded
//! (pentadiagonal) solve per coordinate. Points that end up further than
//! `max_offset_radius_fraction × r_i` from their raw position get their weight raised and the solve
//! is repeated; any point still outside the bound after that is pulled back onto it, so the bound
//! holds exactly. The first point can be pinned (a child's start on its parent's centreline).

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// Options of [`condition_centreline`] (the `[conditioning]` section of a Slicer `anatomy.toml`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ConditioningOptions {
    /// Resample and smooth at all. Default true for Slicer imports.
    pub enabled: bool,
    /// Spacing of the resampled centreline, mm. Default 1.
    pub spacing_mm: f64,
    /// Smoothing length scale, mm; 0 picks it per branch: the branch's median radius, clamped to
    /// [2.5, 6] mm. Default 0.
    pub smoothing_mm: f64,
    /// Largest offset of a conditioned point from the raw centreline, as a fraction of the raw
    /// radius there (positions), and the largest relative change of a radius. Default 0.5.
    pub max_offset_radius_fraction: f64,
}

impl Default for ConditioningOptions {
    fn default() -> Self {
        Self {
            enabled: true,
            spacing_mm: 1.0,
            smoothing_mm: 0.0,
            max_offset_radius_fraction: 0.5,
        }
    }
}

impl ConditioningOptions {
    /// No conditioning: the raw points are used as they are.
    pub fn off() -> Self {
        Self {
            enabled: false,
            ..Self::default()
        }
    }

    /// Checks the values; the message names the field.
    pub fn check(&self) -> Result<(), String> {
        if !(self.spacing_mm.is_finite() && self.spacing_mm >= 0.1 && self.spacing_mm <= 10.0) {
            return Err(format!(
                "conditioning.spacing_mm must be in [0.1, 10], got {}",
                self.spacing_mm
            ));
        }
        if !(self.smoothing_mm.is_finite() && self.smoothing_mm >= 0.0) {
            return Err(format!(
                "conditioning.smoothing_mm must be finite and >= 0, got {}",
                self.smoothing_mm
            ));
        }
        if !(self.max_offset_radius_fraction.is_finite()
            && self.max_offset_radius_fraction >= 0.0
            && self.max_offset_radius_fraction <= 1.0)
        {
            return Err(format!(
                "conditioning.max_offset_radius_fraction must be in [0, 1], got {}",
                self.max_offset_radius_fraction
            ));
        }
        Ok(())
    }
}

/// A conditioned centreline.
#[derive(Debug, Clone)]
pub struct Conditioned {
    /// Points, mm.
    pub points_mm: Vec<Vector3<f64>>,
    /// Radii, mm.
    pub radii_mm: Vec<f64>,
    /// Pairs (raw arc length, conditioned arc length) at each output point, increasing: maps a
    /// place on the raw polyline to the conditioned one.
    pub arc_map: Vec<(f64, f64)>,
    /// Largest offset of an output point from the raw centreline (at the same raw arc), mm.
    pub max_offset_mm: f64,
}

impl Conditioned {
    /// Conditioned arc length of a raw arc length (linear between samples, clamped).
    pub fn map_arc(&self, raw_arc_mm: f64) -> f64 {
        map_through(&self.arc_map, raw_arc_mm)
    }
}

fn map_through(map: &[(f64, f64)], x: f64) -> f64 {
    let Some(&(x0, y0)) = map.first() else {
        return x;
    };
    if x <= x0 {
        return y0;
    }
    for w in map.windows(2) {
        let &[(xa, ya), (xb, yb)] = w else { continue };
        if x <= xb {
            let t = if xb > xa { (x - xa) / (xb - xa) } else { 1.0 };
            return ya + (yb - ya) * t;
        }
    }
    map.last().map_or(x, |m| m.1)
}

fn cumulative(points: &[Vector3<f64>]) -> Vec<f64> {
    let mut cum = Vec::with_capacity(points.len());
    let mut acc = 0.0;
    let mut prev: Option<&Vector3<f64>> = None;
    for p in points {
        if let Some(q) = prev {
            acc += (p - q).norm();
        }
        cum.push(acc);
        prev = Some(p);
    }
    cum
}

/// Point and radius of a polyline at an arc length (clamped), given its cumulative arcs.
fn sample(points: &[Vector3<f64>], radii: &[f64], cum: &[f64], arc: f64) -> (Vector3<f64>, f64) {
    let n = points.len();
    let first = || {
        let p = points.first().copied().unwrap_or_else(Vector3::zeros);
        (p, radii.first().copied().unwrap_or(0.0))
    };
    if n == 1 {
        return first();
    }
    let total = cum.get(n.saturating_sub(1)).copied().unwrap_or(0.0);
    let a = arc.clamp(0.0, total);
    let j = match cum.binary_search_by(|c| c.total_cmp(&a)) {
        Ok(j) => j.min(n.saturating_sub(2)),
        Err(j) => j.saturating_sub(1).min(n.saturating_sub(2)),
    };
    // `cum` and `radii` have one entry per point (the caller checks).
    let (Some(&[ca, cb]), Some(&[pa, pb]), Some(&[ra, rb])) =
        (cum.get(j..j + 2), points.get(j..j + 2), radii.get(j..j + 2))
    else {
        return first();
    };
    let seg = cb - ca;
    let t = if seg > 0.0 {
        ((a - ca) / seg).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (pa + (pb - pa) * t, ra + (rb - ra) * t)
}

/// Solves `(diag(w) + λ DᵀD) x = diag(w) b` for each of `dim` interleaved coordinates (D: second
/// differences), by a banded Cholesky with half-bandwidth 2. `b` has `n * dim` entries.
// Indexing: `a` and `l` hold `n` band rows of 3, band offsets are <= 2 and `<= i`, `b` and `x`
// hold `n * dim` entries; a banded Cholesky whose index arithmetic is the algorithm.
#[allow(clippy::indexing_slicing)]
fn whittaker(b: &[f64], dim: usize, w: &[f64], lambda: f64) -> Vec<f64> {
    let n = w.len();
    if n < 3 || lambda <= 0.0 {
        return b.to_vec();
    }
    // Band storage: a[i][k] = A[i][i - k], k = 0..=2.
    let mut a = vec![[0.0f64; 3]; n];
    for (i, wi) in w.iter().enumerate() {
        a[i][0] = *wi;
    }
    let d = [1.0, -2.0, 1.0];
    for k in 0..n - 2 {
        for (p, dp) in d.iter().enumerate() {
            for (q, dq) in d.iter().enumerate().take(p + 1) {
                a[k + p][p - q] += lambda * dp * dq;
            }
        }
    }
    // Cholesky: L in the same layout.
    let mut l = vec![[0.0f64; 3]; n];
    for i in 0..n {
        for k in (0..=2usize.min(i)).rev() {
            let j = i - k;
            let mut s = a[i][k];
            // Σ_m L[i][m] L[j][m] over m < j within the band.
            for m in i.saturating_sub(2)..j {
                s -= l[i][i - m] * l[j][j - m];
            }
            if k == 0 {
                l[i][0] = s.max(1e-300).sqrt();
            } else {
                l[i][k] = s / l[j][0];
            }
        }
    }
    let mut x = vec![0.0; n * dim];
    for c in 0..dim {
        // Forward: L y = W b.
        let mut y = vec![0.0; n];
        for i in 0..n {
            let mut s = w[i] * b[i * dim + c];
            for m in i.saturating_sub(2)..i {
                s -= l[i][i - m] * y[m];
            }
            y[i] = s / l[i][0];
        }
        // Backward: Lᵀ x = y.
        for i in (0..n).rev() {
            let mut s = y[i];
            for m in (i + 1)..(i + 3).min(n) {
                s -= l[m][m - i] * x[m * dim + c];
            }
            x[i * dim + c] = s / l[i][0];
        }
    }
    x
}

/// Resamples and smooths a raw centreline (see the module docs). `pin_first` keeps the first point
/// exactly where it is. With `opts.enabled == false` the raw points are returned unchanged.
pub fn condition_centreline(
    points_mm: &[Vector3<f64>],
    radii_mm: &[f64],
    pin_first: bool,
    opts: &ConditioningOptions,
) -> Conditioned {
    let cum = cumulative(points_mm);
    let total = cum.last().copied().unwrap_or(0.0);
    if !opts.enabled || points_mm.len() < 2 || radii_mm.len() != points_mm.len() || total <= 0.0 {
        return Conditioned {
            points_mm: points_mm.to_vec(),
            radii_mm: radii_mm.to_vec(),
            arc_map: cum.iter().map(|&c| (c, c)).collect(),
            max_offset_mm: 0.0,
        };
    }
    let h = opts.spacing_mm.max(0.1);
    let n_seg = ((total / h).round() as usize).max(1);
    let step = total / n_seg as f64;
    let mut raw_p = Vec::with_capacity(n_seg + 1);
    let mut raw_r = Vec::with_capacity(n_seg + 1);
    let mut raw_arc = Vec::with_capacity(n_seg + 1);
    for i in 0..=n_seg {
        let arc = (i as f64 * step).min(total);
        let (p, r) = sample(points_mm, radii_mm, &cum, arc);
        raw_p.push(p);
        raw_r.push(r.max(1e-6));
        raw_arc.push(arc);
    }
    let n = raw_p.len();
    let smoothing = if opts.smoothing_mm > 0.0 {
        opts.smoothing_mm
    } else {
        let mut rs = raw_r.clone();
        rs.sort_by(f64::total_cmp);
        rs.get(rs.len() / 2).copied().unwrap_or(2.5).clamp(2.5, 6.0)
    };
    let lambda = (smoothing / step).powi(4);
    let frac = opts.max_offset_radius_fraction;
    // Ends: a smoothing spline follows the data more closely at a free or pinned end (fewer
    // curvature terms hold it), so the data weight ramps up over the first and last 4 mm.
    let mut w: Vec<f64> = (0..n)
        .map(|i| {
            let e = (i.min(n - 1 - i) as f64 * step / 4.0).clamp(0.0, 1.0);
            0.1 + 0.9 * e * e * (3.0 - 2.0 * e)
        })
        .collect();
    if pin_first && let Some(w0) = w.first_mut() {
        *w0 = 1e10;
    }
    let b: Vec<f64> = raw_p.iter().flat_map(|p| [p.x, p.y, p.z]).collect();
    let mut x = b.clone();
    for _ in 0..8 {
        x = whittaker(&b, 3, &w, lambda);
        let mut violated = false;
        let raw = raw_p.iter().zip(&raw_r);
        for ((&[x0, x1, x2], (p, &r)), wi) in x.as_chunks::<3>().0.iter().zip(raw).zip(&mut w) {
            let d = (Vector3::new(x0, x1, x2) - p).norm();
            if d > frac * r {
                *wi *= 8.0;
                violated = true;
            }
        }
        if !violated {
            break;
        }
    }
    let mut pts: Vec<Vector3<f64>> = x
        .as_chunks::<3>()
        .0
        .iter()
        .map(|&[x0, x1, x2]| Vector3::new(x0, x1, x2))
        .collect();
    let mut max_off = 0.0f64;
    for ((pt, p0), &r0) in pts.iter_mut().zip(&raw_p).zip(&raw_r) {
        let off = *pt - p0;
        let d = off.norm();
        let bound = frac * r0;
        if d > bound && d > 0.0 {
            *pt = p0 + off * (bound / d);
        }
        max_off = max_off.max((*pt - p0).norm());
    }
    if pin_first && let (Some(pt), Some(&p0)) = (pts.first_mut(), raw_p.first()) {
        *pt = p0;
    }
    // Radii: the same smoother, each within the same fraction of its raw value.
    let wr = vec![1.0; n];
    let rr = whittaker(&raw_r, 1, &wr, lambda);
    let radii: Vec<f64> = rr
        .iter()
        .zip(&raw_r)
        .map(|(&r, &r0)| r.clamp(r0 * (1.0 - frac), r0 * (1.0 + frac)).max(1e-3))
        .collect();
    let new_cum = cumulative(&pts);
    Conditioned {
        points_mm: pts,
        radii_mm: radii,
        arc_map: raw_arc.into_iter().zip(new_cum).collect(),
        max_offset_mm: max_off,
    }
}

/// Largest turn between consecutive segments of a polyline, radians (a jaggedness measure).
pub fn max_turn_rad(points_mm: &[Vector3<f64>]) -> f64 {
    points_mm
        .windows(3)
        .map(|w| {
            let &[p0, p1, p2] = w else { return 0.0 };
            let (a, b) = (p1 - p0, p2 - p1);
            if a.norm() < 1e-9 || b.norm() < 1e-9 {
                0.0
            } else {
                a.angle(&b)
            }
        })
        .fold(0.0, f64::max)
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use crate::rng::SplitMix64;

    fn arc_points(n: usize, radius_bend: f64) -> Vec<Vector3<f64>> {
        (0..n)
            .map(|i| {
                let t = i as f64 / radius_bend;
                Vector3::new(radius_bend * t.sin(), radius_bend * (1.0 - t.cos()), 0.0)
            })
            .collect()
    }

    #[test]
    fn smoothing_removes_jitter_keeps_the_bend_and_respects_the_bound() {
        let clean = arc_points(80, 20.0);
        let mut rng = SplitMix64::new(3);
        let noisy: Vec<Vector3<f64>> = clean
            .iter()
            .map(|p| {
                p + Vector3::new(
                    rng.range(-0.35, 0.35),
                    rng.range(-0.35, 0.35),
                    rng.range(-0.35, 0.35),
                )
            })
            .collect();
        let radii = vec![3.0; noisy.len()];
        assert!(max_turn_rad(&noisy) > 0.5);
        let opts = ConditioningOptions::default();
        let c = condition_centreline(&noisy, &radii, true, &opts);
        assert_eq!(c.points_mm[0], noisy[0], "pinned");
        assert!(c.max_offset_mm <= 0.5 * 3.0 + 1e-9);
        assert!(
            max_turn_rad(&c.points_mm) < 0.12,
            "{}",
            max_turn_rad(&c.points_mm)
        );
        // Close to the clean arc everywhere (the bend survives).
        let clean_b = crate::anatomy::Branch::new("c", clean.clone(), vec![3.0; 80], None);
        for p in &c.points_mm[1..] {
            assert!(clean_b.project(p).1 < 0.6, "{}", clean_b.project(p).1);
        }
        // Radii stay within the bound and the arc map is monotone.
        assert!(c.radii_mm.iter().all(|&r| (1.5..=4.5).contains(&r)));
        assert!(
            c.arc_map
                .windows(2)
                .all(|w| w[1].0 > w[0].0 && w[1].1 > w[0].1)
        );
    }

    #[test]
    fn a_tight_bound_is_held_exactly_and_off_is_identity() {
        let clean = arc_points(40, 8.0);
        let radii = vec![1.0; 40];
        let opts = ConditioningOptions {
            max_offset_radius_fraction: 0.05,
            smoothing_mm: 6.0,
            ..Default::default()
        };
        let c = condition_centreline(&clean, &radii, false, &opts);
        let b = crate::anatomy::Branch::new("c", clean.clone(), radii.clone(), None);
        for p in &c.points_mm {
            assert!(b.project(p).1 <= 0.05 + 1e-9);
        }
        let off = condition_centreline(&clean, &radii, false, &ConditioningOptions::off());
        assert_eq!(off.points_mm, clean);
    }
}
