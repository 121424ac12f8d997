//! Structural and geometric checks of an [`Anatomy`].

use super::{ATTACH_TOLERANCE_MM, Anatomy, AnatomyError};

/// Slack on arc-length range checks, mm (absorbs float round-off of written files).
const ARC_SLACK_MM: f64 = 1e-6;

impl Anatomy {
    /// Checks the anatomy; the first problem found is returned, naming its place.
    ///
    /// Checks, in order: at least one branch; per branch ≥ 2 points, as many radii as points, fresh
    /// `cum_arc_mm`, finite coordinates, finite radii > 0; unique branch names; the root is index 0
    /// and has no parent, every other branch has a parent that exists and comes before it; attach arc
    /// inside the parent and the child's point 0 within [`ATTACH_TOLERANCE_MM`] of the parent's
    /// centreline there; at least one target, unique target names, target branch exists and arc in
    /// `[0, length]`; finite insertion point; finite, non-zero insertion direction. Never panics.
    pub fn validate(&self) -> Result<(), AnatomyError> {
        if self.branches.is_empty() {
            return Err(AnatomyError::NoBranches);
        }
        for (bi, b) in self.branches.iter().enumerate() {
            if b.points_mm.len() < 2 {
                return Err(AnatomyError::TooFewPoints {
                    branch: b.name.clone(),
                    count: b.points_mm.len(),
                });
            }
            if b.radii_mm.len() != b.points_mm.len() {
                return Err(AnatomyError::LengthMismatch {
                    branch: b.name.clone(),
                    points: b.points_mm.len(),
                    radii: b.radii_mm.len(),
                });
            }
            for (pi, p) in b.points_mm.iter().enumerate() {
                if !p.iter().all(|c| c.is_finite()) {
                    return Err(AnatomyError::NonFiniteCoordinate {
                        branch: b.name.clone(),
                        point: pi,
                        value: [p.x, p.y, p.z],
                    });
                }
            }
            for (pi, &r) in b.radii_mm.iter().enumerate() {
                if !r.is_finite() {
                    return Err(AnatomyError::NonFiniteRadius {
                        branch: b.name.clone(),
                        point: pi,
                        radius_mm: r,
                    });
                }
                if r <= 0.0 {
                    return Err(AnatomyError::NonPositiveRadius {
                        branch: b.name.clone(),
                        point: pi,
                        radius_mm: r,
                    });
                }
            }
            if b.cum_arc_mm.len() != b.points_mm.len() {
                return Err(AnatomyError::StaleArcLengths {
                    branch: b.name.clone(),
                    point: b.cum_arc_mm.len(),
                });
            }
            let mut acc = 0.0;
            let mut prev: Option<&nalgebra::Vector3<f64>> = None;
            for ((pi, p), &cum) in b.points_mm.iter().enumerate().zip(&b.cum_arc_mm) {
                if let Some(q) = prev {
                    acc += (p - q).norm();
                }
                prev = Some(p);
                if (cum - acc).abs() > 1e-6 * (1.0 + acc) {
                    return Err(AnatomyError::StaleArcLengths {
                        branch: b.name.clone(),
                        point: pi,
                    });
                }
            }
            if let Some(first) = self.branches.iter().take(bi).position(|o| o.name == b.name) {
                return Err(AnatomyError::DuplicateBranch {
                    name: b.name.clone(),
                    first,
                    second: bi,
                });
            }
        }
        for (bi, b) in self.branches.iter().enumerate() {
            match (&b.attach, bi) {
                (Some(_), 0) => {
                    return Err(AnatomyError::RootHasParent {
                        branch: b.name.clone(),
                    });
                }
                (None, 0) => {}
                (None, _) => {
                    return Err(AnatomyError::MissingParent {
                        branch: b.name.clone(),
                        index: bi,
                    });
                }
                (Some(att), _) => {
                    let Some(parent) = self.branches.get(att.parent) else {
                        return Err(AnatomyError::DanglingParent {
                            branch: b.name.clone(),
                            parent: format!("#{}", att.parent),
                        });
                    };
                    if att.parent >= bi {
                        return Err(AnatomyError::ParentAfterChild {
                            branch: b.name.clone(),
                            index: bi,
                            parent: parent.name.clone(),
                            parent_index: att.parent,
                        });
                    }
                    let len = parent.length_mm();
                    if !att.arc_mm.is_finite()
                        || att.arc_mm < -ARC_SLACK_MM
                        || att.arc_mm > len + ARC_SLACK_MM
                    {
                        return Err(AnatomyError::AttachArcOutside {
                            branch: b.name.clone(),
                            parent: parent.name.clone(),
                            arc_mm: att.arc_mm,
                            parent_length_mm: len,
                        });
                    }
                    let (on_parent, _) = parent.at_arc(att.arc_mm);
                    let d = b
                        .points_mm
                        .first()
                        .map_or(f64::INFINITY, |p0| (p0 - on_parent).norm());
                    if d > ATTACH_TOLERANCE_MM {
                        return Err(AnatomyError::AttachOffCentreline {
                            branch: b.name.clone(),
                            parent: parent.name.clone(),
                            arc_mm: att.arc_mm,
                            distance_mm: d,
                            tolerance_mm: ATTACH_TOLERANCE_MM,
                        });
                    }
                }
            }
        }
        if self.targets.is_empty() {
            return Err(AnatomyError::NoTargets);
        }
        for (ti, t) in self.targets.iter().enumerate() {
            if self.targets.iter().take(ti).any(|o| o.name == t.name) {
                return Err(AnatomyError::DuplicateTarget {
                    name: t.name.clone(),
                });
            }
            let Some(b) = self.branches.get(t.branch) else {
                return Err(AnatomyError::TargetBranchMissing {
                    target: t.name.clone(),
                    branch: format!("#{}", t.branch),
                });
            };
            let len = b.length_mm();
            if !t.arc_mm.is_finite() || t.arc_mm < -ARC_SLACK_MM || t.arc_mm > len + ARC_SLACK_MM {
                return Err(AnatomyError::TargetArcOutside {
                    target: t.name.clone(),
                    branch: b.name.clone(),
                    arc_mm: t.arc_mm,
                    length_mm: len,
                });
            }
        }
        let p = self.insertion_mm;
        if !p.iter().all(|c| c.is_finite()) {
            return Err(AnatomyError::NonFiniteInsertion {
                value: [p.x, p.y, p.z],
            });
        }
        let d = self.insertion_dir;
        if !d.iter().all(|c| c.is_finite()) || d.norm() <= 1e-12 {
            return Err(AnatomyError::BadInsertionDirection {
                value: [d.x, d.y, d.z],
            });
        }
        Ok(())
    }

    /// Normalises the insertion direction, then [`validate`](Self::validate)s. Loaders call this.
    pub fn normalize_and_validate(&mut self) -> Result<(), AnatomyError> {
        let d = self.insertion_dir;
        if d.iter().all(|c| c.is_finite())
            && let Some(n) = d.try_normalize(1e-12)
        {
            self.insertion_dir = n;
        }
        self.validate()
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::super::{Anatomy, Attach, Branch, Target};
    use super::*;
    use nalgebra::Vector3;

    fn line(
        name: &str,
        from: Vector3<f64>,
        dir: Vector3<f64>,
        n: usize,
        attach: Option<Attach>,
    ) -> Branch {
        let pts = (0..n).map(|i| from + dir * i as f64).collect::<Vec<_>>();
        Branch::new(name, pts, vec![1.0; n], attach)
    }

    fn sample() -> Anatomy {
        let root = line("root", Vector3::zeros(), Vector3::x(), 21, None);
        let kid = line(
            "kid",
            Vector3::new(10.0, 0.0, 0.0),
            Vector3::y(),
            11,
            Some(Attach {
                parent: 0,
                arc_mm: 10.0,
            }),
        );
        Anatomy {
            name: "t".into(),
            branches: vec![root, kid],
            insertion_mm: Vector3::zeros(),
            insertion_dir: Vector3::x(),
            targets: vec![Target {
                name: "T".into(),
                branch: 1,
                arc_mm: 5.0,
            }],
            wire: "0.035".into(),
        }
    }

    #[test]
    fn sample_is_valid() {
        sample().validate().unwrap();
    }

    #[test]
    fn each_defect_is_named() {
        let mut a = sample();
        a.branches[1].points_mm[3].y = f64::NAN;
        let e = a.validate().unwrap_err();
        assert!(
            matches!(e, AnatomyError::NonFiniteCoordinate { point: 3, .. }),
            "{e}"
        );
        assert!(e.to_string().contains("`kid` point 3"), "{e}");

        let mut a = sample();
        a.branches[1].radii_mm[4] = 0.0;
        let e = a.validate().unwrap_err();
        assert!(
            matches!(e, AnatomyError::NonPositiveRadius { point: 4, .. }),
            "{e}"
        );

        let mut a = sample();
        a.branches[1].radii_mm[2] = -1.0;
        assert!(matches!(
            a.validate().unwrap_err(),
            AnatomyError::NonPositiveRadius { point: 2, .. }
        ));

        let mut a = sample();
        a.branches[1].radii_mm.pop();
        assert!(matches!(
            a.validate().unwrap_err(),
            AnatomyError::LengthMismatch { .. }
        ));

        let mut a = sample();
        a.branches[1] = line(
            "kid",
            Vector3::new(10.0, 0.0, 0.0),
            Vector3::y(),
            1,
            Some(Attach {
                parent: 0,
                arc_mm: 10.0,
            }),
        );
        assert!(matches!(
            a.validate().unwrap_err(),
            AnatomyError::TooFewPoints { count: 1, .. }
        ));

        let mut a = sample();
        a.branches[1].attach = Some(Attach {
            parent: 7,
            arc_mm: 10.0,
        });
        assert!(matches!(
            a.validate().unwrap_err(),
            AnatomyError::DanglingParent { .. }
        ));

        let mut a = sample();
        a.branches[1].attach = Some(Attach {
            parent: 0,
            arc_mm: 5.0,
        });
        assert!(matches!(
            a.validate().unwrap_err(),
            AnatomyError::AttachOffCentreline { .. }
        ));

        let mut a = sample();
        a.branches[1].attach = Some(Attach {
            parent: 0,
            arc_mm: 25.0,
        });
        assert!(matches!(
            a.validate().unwrap_err(),
            AnatomyError::AttachArcOutside { .. }
        ));

        let mut a = sample();
        a.branches[1].attach = Some(Attach {
            parent: 1,
            arc_mm: 0.0,
        });
        assert!(matches!(
            a.validate().unwrap_err(),
            AnatomyError::ParentAfterChild { .. }
        ));

        let mut a = sample();
        a.branches[0].attach = Some(Attach {
            parent: 1,
            arc_mm: 0.0,
        });
        assert!(matches!(
            a.validate().unwrap_err(),
            AnatomyError::RootHasParent { .. }
        ));

        let mut a = sample();
        a.branches[1].name = "root".into();
        assert!(matches!(
            a.validate().unwrap_err(),
            AnatomyError::DuplicateBranch { .. }
        ));

        let mut a = sample();
        a.targets[0].arc_mm = 10.5;
        let e = a.validate().unwrap_err();
        assert!(matches!(e, AnatomyError::TargetArcOutside { .. }));
        assert!(e.to_string().contains("target `T`"), "{e}");

        let mut a = sample();
        a.targets.push(a.targets[0].clone());
        assert!(matches!(
            a.validate().unwrap_err(),
            AnatomyError::DuplicateTarget { .. }
        ));

        let mut a = sample();
        a.targets.clear();
        assert!(matches!(a.validate().unwrap_err(), AnatomyError::NoTargets));

        let mut a = sample();
        a.insertion_dir = Vector3::zeros();
        assert!(matches!(
            a.normalize_and_validate().unwrap_err(),
            AnatomyError::BadInsertionDirection { .. }
        ));

        let mut a = sample();
        a.insertion_dir = Vector3::new(3.0, 0.0, 0.0);
        a.normalize_and_validate().unwrap();
        assert!((a.insertion_dir.norm() - 1.0).abs() < 1e-12);

        let mut a = sample();
        a.branches[1].points_mm[5].x += 1.0;
        assert!(matches!(
            a.validate().unwrap_err(),
            AnatomyError::StaleArcLengths { .. }
        ));

        let mut a = sample();
        a.branches.clear();
        assert!(matches!(
            a.validate().unwrap_err(),
            AnatomyError::NoBranches
        ));
    }
}
