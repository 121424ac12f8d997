//! Smooth centreline construction from straight pieces and circular arcs (tangent-continuous, so the
//! only sharp angles in a generated tree are its bifurcations), plus a tiny deterministic RNG.

use super::{Attach, Branch};
use nalgebra::Vector3;

/// Spacing between generated centreline points, mm (the last piece of each segment is shorter).
pub const SAMPLE_SPACING_MM: f64 = 1.0;

/// Most samples one piece may have (guards absurd parameter values against huge allocations).
const MAX_SAMPLES_PER_PIECE: f64 = 100_000.0;

pub use crate::rng::SplitMix64;

/// Any unit vector perpendicular to `t`.
pub fn any_perpendicular(t: &Vector3<f64>) -> Vector3<f64> {
    let helper = if t.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    t.cross(&helper)
        .try_normalize(1e-12)
        .unwrap_or_else(Vector3::z)
}

/// Unit component of `hint` perpendicular to unit `t` (any perpendicular if `hint` is parallel).
pub fn perpendicular_toward(t: &Vector3<f64>, hint: &Vector3<f64>) -> Vector3<f64> {
    (hint - t * hint.dot(t))
        .try_normalize(1e-9)
        .unwrap_or_else(|| any_perpendicular(t))
}

/// Unit direction deviating `angle_rad` from unit `t` toward `hint`.
pub fn deviate(t: &Vector3<f64>, hint: &Vector3<f64>, angle_rad: f64) -> Vector3<f64> {
    let d = perpendicular_toward(t, hint);
    t * angle_rad.cos() + d * angle_rad.sin()
}

/// Builds a tangent-continuous polyline from straight pieces and circular arcs.
#[derive(Debug, Clone)]
pub struct CurveBuilder {
    points_mm: Vec<Vector3<f64>>,
    tangent: Vector3<f64>,
}

impl CurveBuilder {
    /// Starts at `start_mm` heading along `dir` (normalised; `+x` if degenerate).
    pub fn new(start_mm: Vector3<f64>, dir: Vector3<f64>) -> Self {
        Self {
            points_mm: vec![start_mm],
            tangent: dir.try_normalize(1e-12).unwrap_or_else(Vector3::x),
        }
    }

    fn here(&self) -> Vector3<f64> {
        self.points_mm
            .last()
            .copied()
            .unwrap_or_else(Vector3::zeros)
    }

    /// Number of points so far.
    pub fn len(&self) -> usize {
        self.points_mm.len()
    }

    /// Whether there are no points (never: the start point is one).
    pub fn is_empty(&self) -> bool {
        self.points_mm.is_empty()
    }

    /// Current unit tangent.
    pub fn tangent(&self) -> Vector3<f64> {
        self.tangent
    }

    /// Appends points as they are (already sampled about every mm) and sets the tangent at the end.
    pub fn push_points(
        &mut self,
        points_mm: &[Vector3<f64>],
        end_tangent: Vector3<f64>,
    ) -> &mut Self {
        self.points_mm.extend_from_slice(points_mm);
        self.tangent = end_tangent.try_normalize(1e-12).unwrap_or(self.tangent);
        self
    }

    /// Goes straight on for `len_mm` (nothing if not positive).
    pub fn straight(&mut self, len_mm: f64) -> &mut Self {
        if !len_mm.is_finite() || len_mm <= 1e-9 {
            return self;
        }
        let n = (len_mm / SAMPLE_SPACING_MM)
            .ceil()
            .clamp(1.0, MAX_SAMPLES_PER_PIECE) as usize;
        let p0 = self.here();
        for i in 1..=n {
            self.points_mm
                .push(p0 + self.tangent * (len_mm * i as f64 / n as f64));
        }
        self
    }

    /// Follows a circular arc of length `len_mm` turning by `angle_rad` toward `toward` (its
    /// component perpendicular to the current tangent). The bend radius is `len_mm / angle_rad`,
    /// but never below `min_radius_mm` (the angle is reduced instead).
    pub fn arc(
        &mut self,
        len_mm: f64,
        angle_rad: f64,
        toward: Vector3<f64>,
        min_radius_mm: f64,
    ) -> &mut Self {
        if !len_mm.is_finite() || len_mm <= 1e-9 {
            return self;
        }
        let mut angle = angle_rad.abs();
        if !angle.is_finite() || angle < 1e-9 {
            return self.straight(len_mm);
        }
        if min_radius_mm > 0.0 && len_mm / angle < min_radius_mm {
            angle = len_mm / min_radius_mm;
        }
        let radius = len_mm / angle;
        let t0 = self.tangent;
        let b0 = perpendicular_toward(&t0, &toward);
        let p0 = self.here();
        let n = (len_mm / SAMPLE_SPACING_MM)
            .ceil()
            .clamp(1.0, MAX_SAMPLES_PER_PIECE) as usize;
        for i in 1..=n {
            let a = angle * i as f64 / n as f64;
            self.points_mm
                .push(p0 + t0 * (radius * a.sin()) + b0 * (radius * (1.0 - a.cos())));
        }
        self.tangent = (t0 * angle.cos() + b0 * angle.sin())
            .try_normalize(1e-12)
            .unwrap_or(t0);
        self
    }

    /// Applies a list of pieces scaled to a total length.
    pub fn pieces(
        &mut self,
        total_len_mm: f64,
        pieces: &[Piece],
        tortuosity: f64,
        min_radius_mm: f64,
    ) -> &mut Self {
        for p in pieces {
            match *p {
                Piece::Straight { frac } => {
                    self.straight(frac * total_len_mm);
                }
                Piece::Arc {
                    frac,
                    angle_deg,
                    toward,
                } => {
                    self.arc(
                        frac * total_len_mm,
                        (angle_deg * tortuosity).to_radians(),
                        toward,
                        min_radius_mm,
                    );
                }
            }
        }
        self
    }

    /// Finishes into a [`Branch`] with a radius profile given as `(fraction of length, radius_mm)`
    /// knots, blended with smoothstep between knots (C¹ radius along the branch).
    pub fn finish(self, name: &str, radius_knots: &[(f64, f64)], attach: Option<Attach>) -> Branch {
        let n = self.points_mm.len();
        let tmp = Branch::new(name, self.points_mm, vec![0.0; n], attach);
        let len = tmp.length_mm();
        let radii = tmp
            .cum_arc_mm
            .iter()
            .map(|&s| profile(radius_knots, if len > 0.0 { s / len } else { 0.0 }))
            .collect();
        Branch {
            radii_mm: radii,
            ..tmp
        }
    }
}

/// One piece of a branch recipe, its length a fraction of the branch length.
#[derive(Debug, Clone, Copy)]
pub enum Piece {
    /// A straight piece.
    Straight {
        /// Fraction of the branch length.
        frac: f64,
    },
    /// A circular arc turning by `angle_deg × tortuosity` toward a world direction.
    Arc {
        /// Fraction of the branch length.
        frac: f64,
        /// Turning angle at tortuosity 1, degrees.
        angle_deg: f64,
        /// World direction to turn toward.
        toward: Vector3<f64>,
    },
}

/// Straight piece shorthand.
pub fn s(frac: f64) -> Piece {
    Piece::Straight { frac }
}

/// Arc piece shorthand.
pub fn a(frac: f64, angle_deg: f64, toward: [f64; 3]) -> Piece {
    Piece::Arc {
        frac,
        angle_deg,
        toward: Vector3::new(toward[0], toward[1], toward[2]),
    }
}

/// Smoothstep-blended piecewise profile over `(fraction, value)` knots sorted by fraction.
pub fn profile_at(knots: &[(f64, f64)], u: f64) -> f64 {
    profile(knots, u)
}

/// Smoothstep-blended piecewise profile over knots sorted by their first element.
fn profile(knots: &[(f64, f64)], u: f64) -> f64 {
    let Some(&(u0, r0)) = knots.first() else {
        return 0.0;
    };
    if u <= u0 {
        return r0;
    }
    for w in knots.windows(2) {
        let &[(ua, ra), (ub, rb)] = w else { continue };
        if u <= ub {
            let t = if ub > ua {
                ((u - ua) / (ub - ua)).clamp(0.0, 1.0)
            } else {
                1.0
            };
            let t = t * t * (3.0 - 2.0 * t);
            return ra + (rb - ra) * t;
        }
    }
    knots.last().map_or(r0, |k| k.1)
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    #[test]
    fn rng_is_deterministic_and_in_range() {
        let mut a = SplitMix64::from_state(7);
        let mut b = SplitMix64::from_state(7);
        for _ in 0..1000 {
            let x = a.uniform();
            assert_eq!(x.to_bits(), b.uniform().to_bits());
            assert!((0.0..1.0).contains(&x));
        }
    }

    #[test]
    fn arc_is_smooth_and_sampled_near_1mm() {
        let mut c = CurveBuilder::new(Vector3::zeros(), Vector3::x());
        c.straight(10.0)
            .arc(
                31.4159,
                std::f64::consts::FRAC_PI_2 * 2.0,
                Vector3::y(),
                5.0,
            )
            .straight(5.0);
        let end_t = c.tangent();
        let br = c.finish("b", &[(0.0, 2.0), (1.0, 1.0)], None);
        assert!((end_t - (-Vector3::x())).norm() < 1e-9);
        for w in br.points_mm.windows(3) {
            let (d0, d1) = (w[1] - w[0], w[2] - w[1]);
            assert!(d0.norm() <= 1.0 + 1e-9 && d0.norm() > 0.5);
            assert!(d0.angle(&d1) < 0.11, "kink {}", d0.angle(&d1));
        }
        assert!((br.radii_mm[0] - 2.0).abs() < 1e-12);
        assert!((br.radii_mm.last().copied().unwrap() - 1.0).abs() < 1e-12);
    }
}
