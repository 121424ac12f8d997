//! Built-in anatomy generators: coronary, carotid (aortic arch) and renal trees.
//!
//! Each kind has a parameter struct whose [`Default`] is the fixed reference instance and whose
//! `randomized(seed)` jitters it deterministically (lengths ±15 %, radii ±10 %, angles ±10°,
//! tortuosity ×[0.6, 1.4], bifurcation positions ±10 %). Carotid and renal use the RAS frame
//! (`+x` patient right, `+y` anterior, `+z` superior); the coronary tree a heart frame (see
//! [`CoronaryParams`]). Units mm. Every branch is built from straight pieces and circular arcs
//! sampled about every 1 mm ([`super::curve`]), so the centreline is tangent-continuous.
//!
//! ```
//! use vlpr_sim::anatomy::{generate, AnatomyKind};
//! let a = generate(AnatomyKind::Coronary, None);
//! a.validate().unwrap();
//! let b = generate(AnatomyKind::Renal, Some(42));
//! assert_eq!(b, generate(AnatomyKind::Renal, Some(42)));
//! ```

use super::curve::{CurveBuilder, SplitMix64, a, deviate, perpendicular_toward, s};
use super::{Anatomy, Attach, Branch, Target};
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

/// Which built-in anatomy.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum AnatomyKind {
    /// Left main → LAD / LCx with D1 and OM1 side branches (0.014" wire).
    Coronary,
    /// Descending aorta → arch → great vessels → left ICA / ECA (0.035" wire).
    Carotid,
    /// Abdominal aorta → renal arteries → segmental branches, SMA and lumbar distractors (0.035").
    Renal,
}

impl AnatomyKind {
    /// All kinds, in a fixed order.
    pub const ALL: [AnatomyKind; 3] = [
        AnatomyKind::Coronary,
        AnatomyKind::Carotid,
        AnatomyKind::Renal,
    ];

    /// The lowercase name (`"coronary"`, `"carotid"`, `"renal"`).
    pub fn as_str(self) -> &'static str {
        match self {
            AnatomyKind::Coronary => "coronary",
            AnatomyKind::Carotid => "carotid",
            AnatomyKind::Renal => "renal",
        }
    }
}

impl fmt::Display for AnatomyKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// An unknown anatomy kind name.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown anatomy kind `{0}` (expected coronary, carotid or renal)")]
pub struct UnknownAnatomyKind(pub String);

impl FromStr for AnatomyKind {
    type Err = UnknownAnatomyKind;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim().to_ascii_lowercase().as_str() {
            "coronary" => Ok(AnatomyKind::Coronary),
            "carotid" => Ok(AnatomyKind::Carotid),
            "renal" => Ok(AnatomyKind::Renal),
            _ => Err(UnknownAnatomyKind(s.to_string())),
        }
    }
}

/// The reference instance (`seed = None`) or a randomised one (deterministic per seed).
pub fn generate(kind: AnatomyKind, seed: Option<u64>) -> Anatomy {
    match (kind, seed) {
        (AnatomyKind::Coronary, None) => CoronaryParams::default().build(),
        (AnatomyKind::Coronary, Some(s)) => CoronaryParams::randomized(s).build(),
        (AnatomyKind::Carotid, None) => CarotidParams::default().build(),
        (AnatomyKind::Carotid, Some(s)) => CarotidParams::randomized(s).build(),
        (AnatomyKind::Renal, None) => RenalParams::default().build(),
        (AnatomyKind::Renal, Some(s)) => RenalParams::randomized(s).build(),
    }
}

/// Length-jitter fraction (±15 %).
const LEN_JITTER: f64 = 0.15;
/// Radius-jitter fraction (±10 %).
const RADIUS_JITTER: f64 = 0.10;
/// Angle jitter, degrees (±10°).
const ANGLE_JITTER_DEG: f64 = 10.0;
/// Tortuosity factor range (the carotid's is widened further, see `CarotidParams::randomized`).
const TORTUOSITY_RANGE: (f64, f64) = (0.6, 1.6);
/// Bifurcation-position jitter fraction (±10 %).
const POSITION_JITTER: f64 = 0.10;

fn target_on(branches: &[Branch], name: &str, branch: usize, margin_mm: f64) -> Target {
    let len = branches.get(branch).map_or(0.0, |b| b.length_mm());
    // At least `margin_mm` before the end, never before the middle of the branch.
    let arc_mm = (len - margin_mm).max(0.5 * len).max(0.0);
    Target {
        name: name.to_string(),
        branch,
        arc_mm,
    }
}

/// Attaches a child at `arc_mm` on `parent`: its start point and the parent's tangent there.
fn on_parent(
    branches: &[Branch],
    parent: usize,
    arc_mm: f64,
) -> (Vector3<f64>, Vector3<f64>, Attach) {
    let Some(p) = branches.get(parent) else {
        return (
            Vector3::zeros(),
            Vector3::x(),
            Attach {
                parent,
                arc_mm: 0.0,
            },
        );
    };
    let arc = arc_mm.clamp(0.0, p.length_mm());
    let (pt, _) = p.at_arc(arc);
    let t = if arc >= p.length_mm() {
        // At the end: the tangent of the last segment, not a centred difference.
        match p.points_mm.as_slice() {
            [.., a, b] => (b - a).try_normalize(1e-12).unwrap_or_else(Vector3::x),
            _ => Vector3::x(),
        }
    } else {
        p.tangent_at_arc(arc)
    };
    (
        pt,
        t,
        Attach {
            parent,
            arc_mm: arc,
        },
    )
}

// ---------------------------------------------------------------------------------------------
// Coronary
// ---------------------------------------------------------------------------------------------

/// Left coronary tree. Heart frame: the left main runs along `+x` from the ostium (origin, the
/// guiding-catheter tip); LAD and LCx split in the `x`–`y` plane (LAD toward `+y`, LCx toward `-y`)
/// and both wrap toward `-z` (over the heart). "Randomised" gives the jitter applied by
/// [`CoronaryParams::randomized`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CoronaryParams {
    /// Left main length, mm. Default 10; randomised ±15 %.
    pub lm_length_mm: f64,
    /// Left main radius, mm. Default 2.0; randomised ±10 %.
    pub lm_radius_mm: f64,
    /// LAD length, mm. Default 80; randomised ±15 %.
    pub lad_length_mm: f64,
    /// LAD proximal radius, mm. Default 1.7; randomised ±10 %.
    pub lad_radius_start_mm: f64,
    /// LAD distal radius, mm. Default 1.1; randomised ±10 %.
    pub lad_radius_end_mm: f64,
    /// LAD deviation from the LM axis, degrees. Default 37; randomised ±10°.
    pub lad_deviation_deg: f64,
    /// LCx length, mm. Default 60; randomised ±15 %.
    pub lcx_length_mm: f64,
    /// LCx proximal radius, mm. Default 1.5; randomised ±10 %.
    pub lcx_radius_start_mm: f64,
    /// LCx distal radius, mm. Default 1.0; randomised ±10 %.
    pub lcx_radius_end_mm: f64,
    /// LCx deviation from the LM axis (opposite side), degrees. Default 38; randomised ±10°.
    pub lcx_deviation_deg: f64,
    /// Where D1 leaves the LAD, mm along the LAD. Default 25; randomised ±10 %.
    pub d1_attach_mm: f64,
    /// D1 take-off angle from the LAD, degrees. Default 50; randomised ±10°.
    pub d1_angle_deg: f64,
    /// D1 length, mm. Default 40; randomised ±15 %.
    pub d1_length_mm: f64,
    /// D1 proximal radius, mm (distal 80 % of it). Default 1.0; randomised ±10 %.
    pub d1_radius_mm: f64,
    /// Where OM1 leaves the LCx, mm along the LCx. Default 25; randomised ±10 %.
    pub om1_attach_mm: f64,
    /// OM1 take-off angle from the LCx, degrees. Default 50; randomised ±10°.
    pub om1_angle_deg: f64,
    /// OM1 length, mm. Default 40; randomised ±15 %.
    pub om1_length_mm: f64,
    /// OM1 proximal radius, mm (distal 80 % of it). Default 1.0; randomised ±10 %.
    pub om1_radius_mm: f64,
    /// Scale of every bend angle. Default 1.0; randomised in [0.6, 1.4].
    pub tortuosity: f64,
    /// Smallest allowed centreline bend radius, mm. Default 10; not randomised.
    pub min_bend_radius_mm: f64,
    /// Distance of each target before its branch end, mm. Default 10; not randomised.
    pub target_margin_mm: f64,
    /// Which coronary tree: the left (LM → LAD / LCx, the default) or the right (RCA). Randomised:
    /// right in 30 % of instances.
    pub side: CoronarySide,
    /// Also build the second diagonal (D2) and obtuse marginal (OM2) with targets, and two septal
    /// perforators off the LAD (distractors). Default false (the reference tree); randomised true.
    pub more_branches: bool,
}

/// Which coronary artery the guiding catheter engages.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CoronarySide {
    /// Left main → LAD / LCx.
    #[default]
    Left,
    /// Right coronary artery → conus, acute marginal, PDA, posterolateral branch.
    Right,
}

impl Default for CoronaryParams {
    fn default() -> Self {
        Self {
            lm_length_mm: 10.0,
            lm_radius_mm: 2.0,
            lad_length_mm: 80.0,
            lad_radius_start_mm: 1.7,
            lad_radius_end_mm: 1.1,
            lad_deviation_deg: 37.0,
            lcx_length_mm: 60.0,
            lcx_radius_start_mm: 1.5,
            lcx_radius_end_mm: 1.0,
            lcx_deviation_deg: 38.0,
            d1_attach_mm: 25.0,
            d1_angle_deg: 50.0,
            d1_length_mm: 40.0,
            d1_radius_mm: 1.0,
            om1_attach_mm: 25.0,
            om1_angle_deg: 50.0,
            om1_length_mm: 40.0,
            om1_radius_mm: 1.0,
            tortuosity: 1.0,
            min_bend_radius_mm: 10.0,
            target_margin_mm: 10.0,
            side: CoronarySide::Left,
            more_branches: false,
        }
    }
}

impl CoronaryParams {
    /// The reference parameters jittered deterministically by `seed`.
    pub fn randomized(seed: u64) -> Self {
        let mut r = SplitMix64::from_state(seed ^ 0xC0_0000_0001);
        let d = Self::default();
        Self {
            lm_length_mm: r.scale(d.lm_length_mm, LEN_JITTER),
            lm_radius_mm: r.scale(d.lm_radius_mm, RADIUS_JITTER),
            lad_length_mm: r.scale(d.lad_length_mm, LEN_JITTER),
            lad_radius_start_mm: r.scale(d.lad_radius_start_mm, RADIUS_JITTER),
            lad_radius_end_mm: r.scale(d.lad_radius_end_mm, RADIUS_JITTER),
            lad_deviation_deg: r.offset(d.lad_deviation_deg, ANGLE_JITTER_DEG),
            lcx_length_mm: r.scale(d.lcx_length_mm, LEN_JITTER),
            lcx_radius_start_mm: r.scale(d.lcx_radius_start_mm, RADIUS_JITTER),
            lcx_radius_end_mm: r.scale(d.lcx_radius_end_mm, RADIUS_JITTER),
            lcx_deviation_deg: r.offset(d.lcx_deviation_deg, ANGLE_JITTER_DEG),
            d1_attach_mm: r.scale(d.d1_attach_mm, POSITION_JITTER),
            d1_angle_deg: r.offset(d.d1_angle_deg, ANGLE_JITTER_DEG),
            d1_length_mm: r.scale(d.d1_length_mm, LEN_JITTER),
            d1_radius_mm: r.scale(d.d1_radius_mm, RADIUS_JITTER),
            om1_attach_mm: r.scale(d.om1_attach_mm, POSITION_JITTER),
            om1_angle_deg: r.offset(d.om1_angle_deg, ANGLE_JITTER_DEG),
            om1_length_mm: r.scale(d.om1_length_mm, LEN_JITTER),
            om1_radius_mm: r.scale(d.om1_radius_mm, RADIUS_JITTER),
            tortuosity: r.range(TORTUOSITY_RANGE.0, TORTUOSITY_RANGE.1),
            side: if r.uniform() < 0.3 {
                CoronarySide::Right
            } else {
                CoronarySide::Left
            },
            more_branches: true,
            ..d
        }
    }

    /// Builds the tree. Branches: `LM` (root), `LAD`, `LCx`, `D1`, `OM1`; targets `LAD_distal`,
    /// `LCx_distal`, `D1`, `OM1`. The result is not validated (the defaults and every
    /// randomised instance are valid; arbitrary parameters may not be).
    pub fn build(&self) -> Anatomy {
        if self.side == CoronarySide::Right {
            return self.build_right();
        }
        let p = self;
        let tort = p.tortuosity;
        let rmin = p.min_bend_radius_mm;
        let mut branches: Vec<Branch> = Vec::new();
        let mut lm = CurveBuilder::new(Vector3::zeros(), Vector3::x());
        lm.straight(p.lm_length_mm);
        branches.push(lm.finish("LM", &[(0.0, p.lm_radius_mm), (1.0, p.lm_radius_mm)], None));

        let (o, t, att) = on_parent(&branches, 0, f64::INFINITY);
        let mut lad = CurveBuilder::new(
            o,
            deviate(&t, &Vector3::y(), p.lad_deviation_deg.to_radians()),
        );
        lad.pieces(
            p.lad_length_mm,
            &[
                s(0.06),
                a(0.14, 25.0, [0.0, 0.0, -1.0]),
                s(0.12),
                a(0.10, 30.0, [0.0, -1.0, 0.0]),
                s(0.10),
                a(0.10, 30.0, [0.0, 1.0, 0.0]),
                s(0.10),
                a(0.12, 25.0, [0.0, 0.0, -1.0]),
                s(0.16),
            ],
            tort,
            rmin,
        );
        branches.push(lad.finish(
            "LAD",
            &[(0.0, p.lad_radius_start_mm), (1.0, p.lad_radius_end_mm)],
            Some(att.clone()),
        ));

        let mut lcx = CurveBuilder::new(
            o,
            deviate(&t, &-Vector3::y(), p.lcx_deviation_deg.to_radians()),
        );
        lcx.pieces(
            p.lcx_length_mm,
            &[
                s(0.10),
                a(0.25, 35.0, [0.0, -1.0, 0.0]),
                s(0.15),
                a(0.20, 25.0, [0.0, 0.0, -1.0]),
                s(0.30),
            ],
            tort,
            rmin,
        );
        branches.push(lcx.finish(
            "LCx",
            &[(0.0, p.lcx_radius_start_mm), (1.0, p.lcx_radius_end_mm)],
            Some(att),
        ));

        let (o, t, att) = on_parent(&branches, 1, p.d1_attach_mm);
        let mut d1 = CurveBuilder::new(
            o,
            deviate(
                &t,
                &Vector3::new(0.0, -0.4, -1.0),
                p.d1_angle_deg.to_radians(),
            ),
        );
        d1.pieces(
            p.d1_length_mm,
            &[s(0.3), a(0.4, 20.0, [0.0, 0.0, -1.0]), s(0.3)],
            tort,
            rmin,
        );
        branches.push(d1.finish(
            "D1",
            &[(0.0, p.d1_radius_mm), (1.0, 0.8 * p.d1_radius_mm)],
            Some(att),
        ));

        let (o, t, att) = on_parent(&branches, 2, p.om1_attach_mm);
        let mut om1 = CurveBuilder::new(
            o,
            deviate(
                &t,
                &Vector3::new(0.3, 0.0, -1.0),
                p.om1_angle_deg.to_radians(),
            ),
        );
        om1.pieces(
            p.om1_length_mm,
            &[s(0.3), a(0.4, 20.0, [1.0, 0.0, 0.0]), s(0.3)],
            tort,
            rmin,
        );
        branches.push(om1.finish(
            "OM1",
            &[(0.0, p.om1_radius_mm), (1.0, 0.8 * p.om1_radius_mm)],
            Some(att),
        ));

        let m = p.target_margin_mm;
        let mut targets = vec![
            target_on(&branches, "LAD_distal", 1, m),
            target_on(&branches, "LCx_distal", 2, m),
            target_on(&branches, "D1", 3, m),
            target_on(&branches, "OM1", 4, m),
        ];
        if p.more_branches {
            // D2 further down the LAD, OM2 further along the LCx (shorter, thinner), and two septal
            // perforators diving from the LAD into the septum (-y, -z): distractors.
            let side = |branches: &mut Vec<Branch>,
                        parent: usize,
                        at: f64,
                        hint: Vector3<f64>,
                        angle_deg: f64,
                        len: f64,
                        radius: f64,
                        bend: [f64; 3],
                        name: &str| {
                let (o, t, att) = on_parent(branches, parent, at);
                let mut c = CurveBuilder::new(o, deviate(&t, &hint, angle_deg.to_radians()));
                c.pieces(len, &[s(0.3), a(0.4, 20.0, bend), s(0.3)], tort, rmin);
                branches.push(c.finish(name, &[(0.0, radius), (1.0, 0.8 * radius)], Some(att)));
                branches.len() - 1
            };
            let d2 = side(
                &mut branches,
                1,
                p.d1_attach_mm + 0.35 * p.lad_length_mm,
                Vector3::new(0.0, -0.4, -1.0),
                p.d1_angle_deg - 5.0,
                0.75 * p.d1_length_mm,
                0.85 * p.d1_radius_mm,
                [0.0, 0.0, -1.0],
                "D2",
            );
            let om2 = side(
                &mut branches,
                2,
                p.om1_attach_mm + 0.3 * p.lcx_length_mm,
                Vector3::new(0.3, 0.0, -1.0),
                p.om1_angle_deg - 5.0,
                0.75 * p.om1_length_mm,
                0.85 * p.om1_radius_mm,
                [1.0, 0.0, 0.0],
                "OM2",
            );
            for (k, frac) in [(1, 0.22), (2, 0.5)] {
                side(
                    &mut branches,
                    1,
                    frac * p.lad_length_mm,
                    Vector3::new(0.0, 1.0, 1.0),
                    70.0,
                    15.0,
                    0.55 * p.d1_radius_mm,
                    [0.0, 1.0, 0.0],
                    &format!("S{k}"),
                );
            }
            targets.push(target_on(&branches, "D2", d2, m));
            targets.push(target_on(&branches, "OM2", om2, m));
        }
        Anatomy {
            name: "coronary".into(),
            branches,
            insertion_mm: Vector3::zeros(),
            insertion_dir: Vector3::x(),
            targets,
            wire: "0.014".into(),
        }
    }
}

impl CoronaryParams {
    /// The right coronary tree, in the same heart frame: the RCA leaves its ostium (origin) along
    /// `+x`, turns down the right atrioventricular groove (`-z`) and round the acute margin toward
    /// the crux (`-x`), with the conus branch (a distractor), the acute marginal (AM), the posterior
    /// descending artery (PDA) and the posterolateral branch (PLB). Lengths follow the LAD/LCx
    /// parameters (RCA 1.5 × LAD length, radii like the LAD's). Targets `RCA_distal`, `AM`, `PDA`.
    fn build_right(&self) -> Anatomy {
        let p = self;
        let tort = p.tortuosity;
        let rmin = p.min_bend_radius_mm;
        let len = 1.5 * p.lad_length_mm;
        let mut rca = CurveBuilder::new(Vector3::zeros(), Vector3::x());
        rca.pieces(
            len,
            &[
                s(0.08),
                a(0.17, 70.0, [0.0, 0.0, -1.0]),
                s(0.25),
                a(0.2, 70.0, [-1.0, 0.0, 0.0]),
                s(0.3),
            ],
            tort,
            rmin,
        );
        let mut branches = vec![rca.finish(
            "RCA",
            &[
                (0.0, p.lm_radius_mm * 0.9),
                (0.6, p.lad_radius_start_mm),
                (1.0, p.lad_radius_end_mm),
            ],
            None,
        )];
        let side = |branches: &mut Vec<Branch>,
                    at: f64,
                    hint: Vector3<f64>,
                    angle_deg: f64,
                    blen: f64,
                    radius: f64,
                    bend: [f64; 3],
                    name: &str| {
            let (o, t, att) = on_parent(branches, 0, at);
            let mut c = CurveBuilder::new(o, deviate(&t, &hint, angle_deg.to_radians()));
            c.pieces(blen, &[s(0.3), a(0.4, 20.0, bend), s(0.3)], tort, rmin);
            branches.push(c.finish(name, &[(0.0, radius), (1.0, 0.8 * radius)], Some(att)));
            branches.len() - 1
        };
        side(
            &mut branches,
            0.05 * len,
            Vector3::new(0.0, 1.0, 0.5),
            60.0,
            20.0,
            0.6 * p.d1_radius_mm,
            [0.0, 0.0, 1.0],
            "Conus",
        );
        let am = side(
            &mut branches,
            0.45 * len,
            Vector3::new(0.0, 1.0, 0.0),
            p.om1_angle_deg,
            p.om1_length_mm,
            p.om1_radius_mm,
            [0.0, 0.0, -1.0],
            "AM",
        );
        let pda = side(
            &mut branches,
            0.8 * len,
            Vector3::new(0.0, 1.0, -1.0),
            p.d1_angle_deg,
            p.d1_length_mm,
            p.d1_radius_mm,
            [0.0, 1.0, 0.0],
            "PDA",
        );
        let (o, t, att) = on_parent(&branches, 0, f64::INFINITY);
        let mut plb = CurveBuilder::new(o, deviate(&t, &Vector3::new(0.0, -1.0, 0.0), 0.5));
        plb.pieces(
            0.8 * p.om1_length_mm,
            &[s(0.4), a(0.3, 20.0, [0.0, -1.0, 0.0]), s(0.3)],
            tort,
            rmin,
        );
        branches.push(plb.finish(
            "PLB",
            &[(0.0, 0.8 * p.om1_radius_mm), (1.0, 0.7 * p.om1_radius_mm)],
            Some(att),
        ));
        let m = p.target_margin_mm;
        let targets = vec![
            target_on(&branches, "RCA_distal", 0, m),
            target_on(&branches, "AM", am, m),
            target_on(&branches, "PDA", pda, m),
        ];
        Anatomy {
            name: "coronary".into(),
            branches,
            insertion_mm: Vector3::zeros(),
            insertion_dir: Vector3::x(),
            targets,
            wire: "0.014".into(),
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Carotid
// ---------------------------------------------------------------------------------------------

/// Aortic arch with the great vessels. RAS frame: `+x` patient right, `+y` anterior, `+z` superior.
/// The root `Aorta` runs from the insertion (lower end of the descending aorta, at
/// `(-arch_curve_radius, 0, -desc_length)`) up, over the arch (a half circle whose plane is turned
/// `arch_tilt_deg` about `z` so the ascending end is anterior) and down the ascending aorta.
/// Positions on the arch are angles from its descending end (0°) to its ascending end (180°).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CarotidParams {
    /// Descending aorta length, mm. Default 40; randomised ±15 %.
    pub desc_length_mm: f64,
    /// Descending aorta radius, mm. Default 12; randomised ±10 %.
    pub desc_radius_mm: f64,
    /// Radius of the arch's centreline curve, mm. Default 35; randomised ±15 %.
    pub arch_curve_radius_mm: f64,
    /// Lumen radius where the arch begins (descending side), mm. Default 12.5; randomised ±10 %.
    pub arch_radius_start_mm: f64,
    /// Lumen radius where the arch ends (ascending side), mm. Default 11; randomised ±10 %.
    pub arch_radius_end_mm: f64,
    /// Ascending aorta length, mm. Default 40; randomised ±15 %.
    pub asc_length_mm: f64,
    /// Turn of the arch plane about `z` toward anterior, degrees. Default 15; randomised ±10°.
    pub arch_tilt_deg: f64,
    /// Left subclavian position on the arch, degrees. Default 60; randomised ±5°.
    pub lsa_arch_deg: f64,
    /// Angle between the LSA axis and the arch's backward tangent, degrees. Default 70; ±10°.
    pub lsa_tangent_deg: f64,
    /// LSA length, mm. Default 70; randomised ±15 %.
    pub lsa_length_mm: f64,
    /// LSA radius, mm. Default 4.5; randomised ±10 %.
    pub lsa_radius_mm: f64,
    /// Left common carotid position on the arch, degrees. Default 85; randomised ±5°.
    pub lcca_arch_deg: f64,
    /// Angle between the LCCA axis and the arch's backward tangent, degrees: above 90 the LCCA
    /// leans toward the wire's direction of travel over the arch, so a pre-bent tip catches it on
    /// push. Default 100; randomised ±10° (so 90–110°).
    pub lcca_tangent_deg: f64,
    /// LCCA length to the carotid bifurcation, mm. Default 90; randomised ±15 %.
    pub lcca_length_mm: f64,
    /// LCCA radius, mm. Default 4.0; randomised ±10 %.
    pub lcca_radius_mm: f64,
    /// ICA length, mm. Default 60; randomised ±15 %.
    pub ica_length_mm: f64,
    /// ICA radius, mm. Default 2.5; randomised ±10 %.
    pub ica_radius_mm: f64,
    /// ICA deviation from the LCCA axis (posterior-lateral), degrees. Default 25; ±10°.
    pub ica_angle_deg: f64,
    /// ECA length, mm. Default 45; randomised ±15 %.
    pub eca_length_mm: f64,
    /// ECA radius, mm. Default 2.0; randomised ±10 %.
    pub eca_radius_mm: f64,
    /// ECA deviation from the LCCA axis (anterior-medial), degrees. Default 30; ±10°.
    pub eca_angle_deg: f64,
    /// Brachiocephalic trunk position on the arch, degrees. Default 115; randomised ±5°.
    pub bct_arch_deg: f64,
    /// Angle between the BCT axis and the arch's forward tangent, degrees. Default 70; ±10°.
    pub bct_tangent_deg: f64,
    /// BCT length, mm. Default 40; randomised ±15 %.
    pub bct_length_mm: f64,
    /// BCT radius, mm. Default 6; randomised ±10 %.
    pub bct_radius_mm: f64,
    /// Right common carotid length, mm. Default 80; randomised ±15 %.
    pub rcca_length_mm: f64,
    /// RCCA radius, mm. Default 4; randomised ±10 %.
    pub rcca_radius_mm: f64,
    /// Right subclavian length, mm. Default 60; randomised ±15 %.
    pub rsa_length_mm: f64,
    /// RSA radius, mm. Default 4.5; randomised ±10 %.
    pub rsa_radius_mm: f64,
    /// Scale of every bend angle of the branches. Default 1.0; randomised in [0.6, 1.4].
    pub tortuosity: f64,
    /// Smallest allowed branch bend radius, mm. Default 15; not randomised.
    pub min_bend_radius_mm: f64,
    /// Distance of each target before its branch end, mm. Default 10; not randomised.
    pub target_margin_mm: f64,
    /// Arch type (Myla's classification by how far below the top of the arch the brachiocephalic
    /// trunk leaves): type I (the default) has the great vessels on the top of a round arch; II and
    /// III make the arch taller (its vertical semi-axis 1.3 and 1.6 × `arch_curve_radius_mm`) and
    /// move the origins down its ascending side (see [`ArchType::origin_shift_deg`]), so the BCT
    /// leaves one to two, or more than two, LCCA diameters below the top. Randomised: I 50 %,
    /// II 30 %, III 20 %.
    pub arch_type: ArchType,
    /// A common origin of the brachiocephalic trunk and the left common carotid (the commonest
    /// "bovine" variant): the LCCA leaves the arch at the BCT's origin. Default false; randomised
    /// true in 20 % of instances.
    pub common_origin: bool,
    /// Length of an iliofemoral segment below the descending aorta, mm: with it the insertion is a
    /// femoral access (an S-curved iliac of radius `iliac_radius_mm` widening into the aorta), and
    /// the paths to the great vessels are 500-750 mm long with a longer `desc_length_mm`, as real
    /// femoral-to-arch paths are. Default 0 (the insertion at the lower end of the descending aorta);
    /// not randomised.
    pub iliofemoral_length_mm: f64,
    /// Radius of the iliofemoral segment at the access, mm. Default 4; not randomised.
    pub iliac_radius_mm: f64,
}

/// Aortic arch type (I, II, III).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum ArchType {
    /// Great vessels from the top of the arch.
    #[default]
    #[serde(rename = "I")]
    I,
    /// BCT origin one to two LCCA diameters below the top.
    #[serde(rename = "II")]
    II,
    /// BCT origin more than two LCCA diameters below the top.
    #[serde(rename = "III")]
    III,
}

impl ArchType {
    /// Vertical semi-axis of the arch over its horizontal one.
    pub fn height_factor(self) -> f64 {
        match self {
            ArchType::I => 1.0,
            ArchType::II => 1.3,
            ArchType::III => 1.6,
        }
    }

    /// How far the origins move along the arch toward its ascending end (BCT, LCCA, LSA), degrees
    /// of the arch's parametric angle.
    pub fn origin_shift_deg(self) -> [f64; 3] {
        match self {
            ArchType::I => [0.0, 0.0, 0.0],
            ArchType::II => [14.0, 9.0, 4.0],
            ArchType::III => [26.0, 17.0, 8.0],
        }
    }
}

impl Default for CarotidParams {
    fn default() -> Self {
        Self {
            desc_length_mm: 40.0,
            desc_radius_mm: 12.0,
            arch_curve_radius_mm: 35.0,
            arch_radius_start_mm: 12.5,
            arch_radius_end_mm: 11.0,
            asc_length_mm: 40.0,
            arch_tilt_deg: 15.0,
            lsa_arch_deg: 60.0,
            lsa_tangent_deg: 70.0,
            lsa_length_mm: 70.0,
            lsa_radius_mm: 4.5,
            lcca_arch_deg: 85.0,
            lcca_tangent_deg: 100.0,
            lcca_length_mm: 90.0,
            lcca_radius_mm: 4.0,
            ica_length_mm: 60.0,
            ica_radius_mm: 2.5,
            ica_angle_deg: 25.0,
            eca_length_mm: 45.0,
            eca_radius_mm: 2.0,
            eca_angle_deg: 30.0,
            bct_arch_deg: 115.0,
            bct_tangent_deg: 70.0,
            bct_length_mm: 40.0,
            bct_radius_mm: 6.0,
            rcca_length_mm: 80.0,
            rcca_radius_mm: 4.0,
            rsa_length_mm: 60.0,
            rsa_radius_mm: 4.5,
            tortuosity: 1.0,
            min_bend_radius_mm: 15.0,
            target_margin_mm: 10.0,
            arch_type: ArchType::I,
            common_origin: false,
            iliofemoral_length_mm: 0.0,
            iliac_radius_mm: 4.0,
        }
    }
}

impl CarotidParams {
    /// The reference parameters jittered deterministically by `seed`.
    pub fn randomized(seed: u64) -> Self {
        let mut r = SplitMix64::from_state(seed ^ 0xCA_0000_0002);
        let d = Self::default();
        Self {
            desc_length_mm: r.scale(d.desc_length_mm, LEN_JITTER),
            desc_radius_mm: r.scale(d.desc_radius_mm, RADIUS_JITTER),
            arch_curve_radius_mm: r.scale(d.arch_curve_radius_mm, LEN_JITTER),
            arch_radius_start_mm: r.scale(d.arch_radius_start_mm, RADIUS_JITTER),
            arch_radius_end_mm: r.scale(d.arch_radius_end_mm, RADIUS_JITTER),
            asc_length_mm: r.scale(d.asc_length_mm, LEN_JITTER),
            arch_tilt_deg: r.offset(d.arch_tilt_deg, ANGLE_JITTER_DEG),
            lsa_arch_deg: r.offset(d.lsa_arch_deg, 5.0),
            lsa_tangent_deg: r.offset(d.lsa_tangent_deg, ANGLE_JITTER_DEG),
            lsa_length_mm: r.scale(d.lsa_length_mm, LEN_JITTER),
            lsa_radius_mm: r.scale(d.lsa_radius_mm, RADIUS_JITTER),
            lcca_arch_deg: r.offset(d.lcca_arch_deg, 5.0),
            lcca_tangent_deg: r.offset(d.lcca_tangent_deg, ANGLE_JITTER_DEG),
            lcca_length_mm: r.scale(d.lcca_length_mm, LEN_JITTER),
            lcca_radius_mm: r.scale(d.lcca_radius_mm, RADIUS_JITTER),
            ica_length_mm: r.scale(d.ica_length_mm, LEN_JITTER),
            ica_radius_mm: r.scale(d.ica_radius_mm, RADIUS_JITTER),
            ica_angle_deg: r.offset(d.ica_angle_deg, ANGLE_JITTER_DEG),
            eca_length_mm: r.scale(d.eca_length_mm, LEN_JITTER),
            eca_radius_mm: r.scale(d.eca_radius_mm, RADIUS_JITTER),
            eca_angle_deg: r.offset(d.eca_angle_deg, ANGLE_JITTER_DEG),
            bct_arch_deg: r.offset(d.bct_arch_deg, 5.0),
            bct_tangent_deg: r.offset(d.bct_tangent_deg, ANGLE_JITTER_DEG),
            bct_length_mm: r.scale(d.bct_length_mm, LEN_JITTER),
            bct_radius_mm: r.scale(d.bct_radius_mm, RADIUS_JITTER),
            rcca_length_mm: r.scale(d.rcca_length_mm, LEN_JITTER),
            rcca_radius_mm: r.scale(d.rcca_radius_mm, RADIUS_JITTER),
            rsa_length_mm: r.scale(d.rsa_length_mm, LEN_JITTER),
            rsa_radius_mm: r.scale(d.rsa_radius_mm, RADIUS_JITTER),
            tortuosity: r.range(TORTUOSITY_RANGE.0, TORTUOSITY_RANGE.1),
            ..d
        }
        .widened(&mut r)
    }

    /// The draws that cover real anatomy: an aorta up to 18 mm in radius, arch types, a common
    /// origin, more tortuous great vessels (after the reference jitter of [`Self::randomized`]).
    fn widened(mut self, r: &mut SplitMix64) -> Self {
        // Aortas of 10-18 mm radius: one scale for the whole aorta (older patients' are wider).
        let k = r.range(0.85, 1.45);
        self.desc_radius_mm *= k;
        self.arch_radius_start_mm *= k;
        self.arch_radius_end_mm *= k;
        self.arch_curve_radius_mm *= k.sqrt();
        let u = r.uniform();
        self.arch_type = if u < 0.5 {
            ArchType::I
        } else if u < 0.8 {
            ArchType::II
        } else {
            ArchType::III
        };
        self.common_origin = r.uniform() < 0.2;
        self.tortuosity *= r.range(1.0, 1.4);
        self
    }

    /// These parameters with every aortic radius scaled so the arch's start has radius `radius_mm`.
    pub fn with_aorta_radius_mm(mut self, radius_mm: f64) -> Self {
        let k = radius_mm / self.arch_radius_start_mm.max(1e-9);
        self.desc_radius_mm *= k;
        self.arch_radius_start_mm *= k;
        self.arch_radius_end_mm *= k;
        self
    }

    /// Builds the tree. Branches: `Aorta` (root), `LSA`, `LCCA`, `BCT`, `LICA`, `LECA`, `RCCA`,
    /// `RSA`; targets `LICA`, `LECA`, `RCCA`. Not validated (see [`CoronaryParams::build`]).
    pub fn build(&self) -> Anatomy {
        let p = self;
        let tort = p.tortuosity;
        let rmin = p.min_bend_radius_mm;
        let rc = p.arch_curve_radius_mm.max(1.0);
        let tilt = p.arch_tilt_deg.to_radians();
        // Horizontal direction from the descending to the ascending aorta.
        let u = Vector3::new(tilt.cos(), tilt.sin(), 0.0);
        let z = Vector3::z();
        let desc_top = -u * rc;
        let start = desc_top - z * p.desc_length_mm;
        let kh = p.arch_type.height_factor();
        // Arch: a half circle (type I) or a half ellipse with vertical semi-axis kh × rc.
        let ellipse = |t: f64| -u * (rc * t.cos()) + z * (kh * rc * t.sin());
        let ellipse_arc = |t: f64| {
            let m = 400;
            (0..m)
                .map(|i| {
                    let (a, b) = (t * i as f64 / m as f64, t * (i + 1) as f64 / m as f64);
                    (ellipse(b) - ellipse(a)).norm()
                })
                .sum::<f64>()
        };
        let arch_len = if kh == 1.0 {
            std::f64::consts::PI * rc
        } else {
            ellipse_arc(std::f64::consts::PI)
        };
        let ilio = p.iliofemoral_length_mm.max(0.0);
        let mut aorta = if ilio > 0.0 {
            // An S-curved iliac from the femoral access up to the aortic bifurcation (net turn zero,
            // so it joins the descending aorta tangentially), shifted to end at its start.
            let mut il = CurveBuilder::new(Vector3::zeros(), z);
            il.pieces(
                ilio,
                &[
                    s(0.15),
                    a(0.25, 25.0, [1.0, 0.3, 0.0]),
                    s(0.2),
                    a(0.25, 25.0, [-1.0, -0.3, 0.0]),
                    s(0.15),
                ],
                1.0,
                40.0,
            );
            let pts = il.finish("i", &[(0.0, 1.0), (1.0, 1.0)], None).points_mm;
            match (pts.first(), pts.last()) {
                (Some(&first), Some(&last)) => {
                    let shift = start - last;
                    let mut b = CurveBuilder::new(first + shift, z);
                    let moved: Vec<Vector3<f64>> = pts.iter().skip(1).map(|q| q + shift).collect();
                    b.push_points(&moved, z);
                    b
                }
                _ => CurveBuilder::new(start, z),
            }
        } else {
            CurveBuilder::new(start, z)
        };
        let ilio_points = aorta.len();
        aorta.straight(p.desc_length_mm);
        let desc_end_index = aorta.len() - 1;
        if kh == 1.0 {
            aorta.arc(arch_len, std::f64::consts::PI, u, 0.0);
        } else {
            let n = (arch_len / super::curve::SAMPLE_SPACING_MM).ceil().max(8.0) as usize;
            // Uniform in arc length: invert the arc table.
            let m = 4 * n;
            let table: Vec<(f64, f64)> = (0..=m)
                .map(|i| {
                    let t = std::f64::consts::PI * i as f64 / m as f64;
                    (t, 0.0)
                })
                .collect();
            let mut cum = Vec::with_capacity(m + 1);
            let mut acc = 0.0;
            cum.push(acc);
            for w in table.windows(2) {
                let &[(ta, _), (tb, _)] = w else { continue };
                acc += (ellipse(tb) - ellipse(ta)).norm();
                cum.push(acc);
            }
            let total = acc;
            let mut pts = Vec::with_capacity(n);
            let mut j = 0;
            for k in 1..=n {
                let target = total * k as f64 / n as f64;
                while j + 1 < m && cum.get(j + 1).is_some_and(|&c| c < target) {
                    j += 1;
                }
                // `cum` and `table` have m + 1 entries and j + 1 <= m.
                let (Some(&[c0, c1]), Some(&[(t0, _), (t1, _)])) =
                    (cum.get(j..j + 2), table.get(j..j + 2))
                else {
                    break;
                };
                let f = ((target - c0) / (c1 - c0).max(1e-12)).clamp(0.0, 1.0);
                let t = t0 + (t1 - t0) * f;
                pts.push(ellipse(t));
            }
            aorta.push_points(&pts, -z);
        }
        aorta.straight(p.asc_length_mm);
        let aorta = if ilio > 0.0 {
            let tmp = aorta.finish("Aorta", &[(0.0, 1.0), (1.0, 1.0)], None);
            let total = tmp.length_mm();
            let cum = &tmp.cum_arc_mm;
            let il_len = cum
                .get(ilio_points.saturating_sub(1))
                .copied()
                .unwrap_or(0.0);
            let desc_end = cum
                .get(desc_end_index)
                .or(cum.last())
                .copied()
                .unwrap_or(0.0);
            let f = |x: f64| if total > 0.0 { x / total } else { 0.0 };
            let knots = [
                (0.0, p.iliac_radius_mm),
                (f(il_len), 0.75 * p.desc_radius_mm),
                (f(il_len + 0.4 * (desc_end - il_len)), p.desc_radius_mm),
                (f(desc_end), p.arch_radius_start_mm),
                (f(desc_end + arch_len), p.arch_radius_end_mm),
                (1.0, p.arch_radius_end_mm),
            ];
            let radii = tmp
                .cum_arc_mm
                .iter()
                .map(|&c| super::curve::profile_at(&knots, f(c)))
                .collect();
            Branch {
                radii_mm: radii,
                ..tmp
            }
        } else {
            let total = p.desc_length_mm + arch_len + p.asc_length_mm;
            let f = |x: f64| if total > 0.0 { x / total } else { 0.0 };
            aorta.finish(
                "Aorta",
                &[
                    (0.0, p.desc_radius_mm),
                    (f(p.desc_length_mm), p.arch_radius_start_mm),
                    (f(p.desc_length_mm + arch_len), p.arch_radius_end_mm),
                    (1.0, p.arch_radius_end_mm),
                ],
                None,
            )
        };
        // Scale from the analytic arch angle to the sampled polyline's arc length.
        let cum = &aorta.cum_arc_mm;
        let desc_len_sampled = if ilio > 0.0 {
            cum.get(desc_end_index)
                .or(cum.last())
                .copied()
                .unwrap_or(0.0)
        } else {
            cum.get(p.desc_length_mm.ceil().max(1.0) as usize)
                .copied()
                .unwrap_or(0.0)
        };
        let arch_start = desc_len_sampled.min(aorta.length_mm());
        let mut branches = vec![aorta];
        let centre = Vector3::zeros();
        let arch_arc = |deg: f64| {
            let t = deg.clamp(1.0, 179.0).to_radians();
            if kh == 1.0 {
                arch_start + rc * t
            } else {
                arch_start + ellipse_arc(t)
            }
        };
        let [bct_shift, lcca_shift, lsa_shift] = p.arch_type.origin_shift_deg();
        let lcca_deg = if p.common_origin {
            p.bct_arch_deg + bct_shift
        } else {
            p.lcca_arch_deg + lcca_shift
        };
        // Start point, forward tangent T and outward normal N on the arch.
        let arch_frame = |branches: &[Branch], deg: f64| {
            let (o, t, att) = on_parent(branches, 0, arch_arc(deg));
            let n = perpendicular_toward(&t, &(o - centre));
            (o, t, n, att)
        };

        // Left subclavian: up and back-left, then arching laterally (-x).
        let (o, t, n, att) = arch_frame(&branches, p.lsa_arch_deg + lsa_shift);
        let dir = tilt_from(&-t, &n, p.lsa_tangent_deg);
        let mut lsa = CurveBuilder::new(o, dir);
        lsa.pieces(
            p.lsa_length_mm,
            &[s(0.25), a(0.35, 45.0, [-1.0, -0.2, 0.0]), s(0.40)],
            tort,
            rmin,
        );
        branches.push(lsa.finish(
            "LSA",
            &[(0.0, p.lsa_radius_mm), (1.0, 0.85 * p.lsa_radius_mm)],
            Some(att),
        ));

        // Left common carotid: leaning back toward the incoming wire, then straightening upward.
        let (o, t, n, att) = arch_frame(&branches, lcca_deg);
        let dir = tilt_from(&-t, &n, p.lcca_tangent_deg);
        let mut lcca = CurveBuilder::new(o, dir);
        lcca.pieces(
            p.lcca_length_mm,
            &[
                s(0.15),
                a(0.30, 25.0, [1.0, 0.0, 0.0]),
                s(0.20),
                a(0.15, 10.0, [0.0, 1.0, 0.0]),
                s(0.20),
            ],
            tort,
            rmin,
        );
        branches.push(lcca.finish(
            "LCCA",
            &[(0.0, p.lcca_radius_mm), (1.0, 0.95 * p.lcca_radius_mm)],
            Some(att),
        ));
        let lcca_i = branches.len() - 1;

        // Brachiocephalic trunk: leaning forward (toward the ascending aorta), then upward.
        let (o, t, n, att) = arch_frame(&branches, p.bct_arch_deg + bct_shift);
        let dir = tilt_from(&t, &n, p.bct_tangent_deg);
        let mut bct = CurveBuilder::new(o, dir);
        bct.pieces(
            p.bct_length_mm,
            &[s(0.4), a(0.4, 20.0, [0.0, 0.0, 1.0]), s(0.2)],
            tort,
            rmin,
        );
        branches.push(bct.finish(
            "BCT",
            &[(0.0, p.bct_radius_mm), (1.0, 0.9 * p.bct_radius_mm)],
            Some(att),
        ));
        let bct_i = branches.len() - 1;

        // Carotid bifurcation.
        let (o, t, att) = on_parent(&branches, lcca_i, f64::INFINITY);
        let mut ica = CurveBuilder::new(
            o,
            deviate(
                &t,
                &Vector3::new(-0.5, -1.0, 0.0),
                p.ica_angle_deg.to_radians(),
            ),
        );
        ica.pieces(
            p.ica_length_mm,
            &[s(0.2), a(0.3, 20.0, [0.0, 0.0, 1.0]), s(0.5)],
            tort,
            rmin,
        );
        branches.push(ica.finish(
            "LICA",
            &[(0.0, p.ica_radius_mm), (1.0, 0.92 * p.ica_radius_mm)],
            Some(att.clone()),
        ));
        let mut eca = CurveBuilder::new(
            o,
            deviate(
                &t,
                &Vector3::new(0.3, 1.0, 0.0),
                p.eca_angle_deg.to_radians(),
            ),
        );
        eca.pieces(
            p.eca_length_mm,
            &[s(0.3), a(0.3, 20.0, [0.0, 0.0, 1.0]), s(0.4)],
            tort,
            rmin,
        );
        branches.push(eca.finish(
            "LECA",
            &[(0.0, p.eca_radius_mm), (1.0, 0.9 * p.eca_radius_mm)],
            Some(att),
        ));
        let (ica_i, eca_i) = (branches.len() - 2, branches.len() - 1);

        // Right side off the BCT.
        let (o, t, att) = on_parent(&branches, bct_i, f64::INFINITY);
        let mut rcca = CurveBuilder::new(o, deviate(&t, &-Vector3::x(), 20f64.to_radians()));
        rcca.pieces(
            p.rcca_length_mm,
            &[s(0.3), a(0.3, 15.0, [0.0, 1.0, 1.0]), s(0.4)],
            tort,
            rmin,
        );
        branches.push(rcca.finish(
            "RCCA",
            &[(0.0, p.rcca_radius_mm), (1.0, 0.95 * p.rcca_radius_mm)],
            Some(att.clone()),
        ));
        let rcca_i = branches.len() - 1;
        let mut rsa = CurveBuilder::new(o, deviate(&t, &Vector3::x(), 55f64.to_radians()));
        rsa.pieces(
            p.rsa_length_mm,
            &[s(0.3), a(0.3, 30.0, [0.0, 0.0, -1.0]), s(0.4)],
            tort,
            rmin,
        );
        branches.push(rsa.finish(
            "RSA",
            &[(0.0, p.rsa_radius_mm), (1.0, 0.85 * p.rsa_radius_mm)],
            Some(att),
        ));

        let m = p.target_margin_mm;
        let insertion = branches
            .first()
            .and_then(|b| b.points_mm.first())
            .copied()
            .unwrap_or_else(Vector3::zeros);
        let targets = vec![
            target_on(&branches, "LICA", ica_i, m),
            target_on(&branches, "LECA", eca_i, m),
            target_on(&branches, "RCCA", rcca_i, m),
        ];
        Anatomy {
            name: "carotid".into(),
            branches,
            insertion_mm: insertion,
            insertion_dir: z,
            targets,
            wire: "0.035".into(),
        }
    }
}

/// Unit direction at `angle_deg` from unit `from`, tilted toward `toward`.
fn tilt_from(from: &Vector3<f64>, toward: &Vector3<f64>, angle_deg: f64) -> Vector3<f64> {
    deviate(from, toward, angle_deg.to_radians())
}

// ---------------------------------------------------------------------------------------------
// Renal
// ---------------------------------------------------------------------------------------------

/// Abdominal aorta with renal arteries. RAS frame: `+x` patient right, `+y` anterior, `+z`
/// superior. The root `Aorta` starts at the origin (insertion, lower end) going up `+z`. Take-off
/// angles are measured from the aorta's caudal direction (`-z`), so 90° is horizontal and 80° points
/// 10° below horizontal.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RenalParams {
    /// Aorta length, mm. Default 120; randomised ±15 %.
    pub aorta_length_mm: f64,
    /// Aorta radius at the lower end, mm. Default 10; randomised ±10 %.
    pub aorta_radius_start_mm: f64,
    /// Aorta radius at the upper end, mm. Default 9; randomised ±10 %.
    pub aorta_radius_end_mm: f64,
    /// Left renal artery origin, mm up the aorta. Default 58; randomised ±10 %.
    pub lra_attach_mm: f64,
    /// Right renal artery origin, mm up the aorta. Default 55; randomised ±10 %.
    pub rra_attach_mm: f64,
    /// Renal take-off angle from the caudal aorta axis, degrees (above 90 the renal leans cranially,
    /// toward the wire's direction of travel from a femoral approach). Default 100; randomised ±10°.
    pub renal_takeoff_deg: f64,
    /// Renal artery length, mm. Default 40; randomised ±15 %.
    pub renal_length_mm: f64,
    /// Renal artery radius, mm. Default 3.0; randomised ±10 %.
    pub renal_radius_mm: f64,
    /// Segmental branch length, mm. Default 25; randomised ±15 %.
    pub segmental_length_mm: f64,
    /// Segmental branch radius, mm. Default 2.0; randomised ±10 %.
    pub segmental_radius_mm: f64,
    /// Segmental deviation from the renal axis (anterior / posterior), degrees. Default 35; ±10°.
    pub segmental_angle_deg: f64,
    /// SMA origin, mm up the aorta. Default 75; randomised ±10 %.
    pub sma_attach_mm: f64,
    /// SMA take-off angle from the caudal aorta axis (anterior), degrees. Default 40; ±10°.
    pub sma_takeoff_deg: f64,
    /// SMA length, mm. Default 60; randomised ±15 %.
    pub sma_length_mm: f64,
    /// SMA radius, mm. Default 3.5; randomised ±10 %.
    pub sma_radius_mm: f64,
    /// Lumbar branch origin, mm up the aorta. Default 25; randomised ±10 %.
    pub lumbar_attach_mm: f64,
    /// Lumbar length, mm. Default 30; randomised ±15 %.
    pub lumbar_length_mm: f64,
    /// Lumbar radius, mm. Default 1.5; randomised ±10 %.
    pub lumbar_radius_mm: f64,
    /// Scale of every bend angle. Default 1.0; randomised in [0.6, 1.4].
    pub tortuosity: f64,
    /// Smallest allowed branch bend radius, mm. Default 15; not randomised.
    pub min_bend_radius_mm: f64,
    /// Distance of each target before its branch end, mm. Default 10; not randomised.
    pub target_margin_mm: f64,
}

impl Default for RenalParams {
    fn default() -> Self {
        Self {
            aorta_length_mm: 120.0,
            aorta_radius_start_mm: 10.0,
            aorta_radius_end_mm: 9.0,
            lra_attach_mm: 58.0,
            rra_attach_mm: 55.0,
            renal_takeoff_deg: 100.0,
            renal_length_mm: 40.0,
            renal_radius_mm: 3.0,
            segmental_length_mm: 25.0,
            segmental_radius_mm: 2.0,
            segmental_angle_deg: 35.0,
            sma_attach_mm: 75.0,
            sma_takeoff_deg: 40.0,
            sma_length_mm: 60.0,
            sma_radius_mm: 3.5,
            lumbar_attach_mm: 25.0,
            lumbar_length_mm: 30.0,
            lumbar_radius_mm: 1.5,
            tortuosity: 1.0,
            min_bend_radius_mm: 15.0,
            target_margin_mm: 10.0,
        }
    }
}

impl RenalParams {
    /// The reference parameters jittered deterministically by `seed`.
    pub fn randomized(seed: u64) -> Self {
        let mut r = SplitMix64::from_state(seed ^ 0x5E_0000_0003);
        let d = Self::default();
        let aorta_length_mm = r.scale(d.aorta_length_mm, LEN_JITTER);
        let k = aorta_length_mm / d.aorta_length_mm;
        Self {
            aorta_length_mm,
            aorta_radius_start_mm: r.scale(d.aorta_radius_start_mm, RADIUS_JITTER),
            aorta_radius_end_mm: r.scale(d.aorta_radius_end_mm, RADIUS_JITTER),
            lra_attach_mm: r.scale(k * d.lra_attach_mm, POSITION_JITTER * 0.5),
            rra_attach_mm: r.scale(k * d.rra_attach_mm, POSITION_JITTER * 0.5),
            renal_takeoff_deg: r.offset(d.renal_takeoff_deg, ANGLE_JITTER_DEG),
            renal_length_mm: r.scale(d.renal_length_mm, LEN_JITTER),
            renal_radius_mm: r.scale(d.renal_radius_mm, RADIUS_JITTER),
            segmental_length_mm: r.scale(d.segmental_length_mm, LEN_JITTER),
            segmental_radius_mm: r.scale(d.segmental_radius_mm, RADIUS_JITTER),
            segmental_angle_deg: r.offset(d.segmental_angle_deg, ANGLE_JITTER_DEG),
            sma_attach_mm: r.scale(k * d.sma_attach_mm, POSITION_JITTER * 0.5),
            sma_takeoff_deg: r.offset(d.sma_takeoff_deg, ANGLE_JITTER_DEG),
            sma_length_mm: r.scale(d.sma_length_mm, LEN_JITTER),
            sma_radius_mm: r.scale(d.sma_radius_mm, RADIUS_JITTER),
            lumbar_attach_mm: r.scale(k * d.lumbar_attach_mm, POSITION_JITTER),
            lumbar_length_mm: r.scale(d.lumbar_length_mm, LEN_JITTER),
            lumbar_radius_mm: r.scale(d.lumbar_radius_mm, RADIUS_JITTER),
            tortuosity: r.range(TORTUOSITY_RANGE.0, TORTUOSITY_RANGE.1),
            ..d
        }
    }

    /// Builds the tree. Branches: `Aorta` (root), `Lumbar`, `RRA`, `LRA`, `SMA`, `LRA_anterior`,
    /// `LRA_posterior`, `RRA_anterior`, `RRA_posterior`; targets `LRA_anterior`, `LRA_posterior`,
    /// `RRA_anterior`, `RRA_posterior`. Not validated (see [`CoronaryParams::build`]).
    pub fn build(&self) -> Anatomy {
        let p = self;
        let tort = p.tortuosity;
        let rmin = p.min_bend_radius_mm;
        let z = Vector3::z();
        let mut aorta = CurveBuilder::new(Vector3::zeros(), z);
        aorta.pieces(
            p.aorta_length_mm,
            &[
                s(0.2),
                a(0.25, 6.0, [0.0, 1.0, 0.0]),
                s(0.1),
                a(0.25, 6.0, [0.0, -1.0, 0.0]),
                s(0.2),
            ],
            tort,
            100.0,
        );
        let mut branches = vec![aorta.finish(
            "Aorta",
            &[(0.0, p.aorta_radius_start_mm), (1.0, p.aorta_radius_end_mm)],
            None,
        )];

        // Renal artery: down-lateral take-off, then curving to lateral, then segmental split.
        let renal =
            |branches: &mut Vec<Branch>, name: &str, attach_mm: f64, side: f64, posterior: f64| {
                let (o, t, att) = on_parent(branches, 0, attach_mm);
                let lateral = perpendicular_toward(&t, &Vector3::new(side, -posterior, 0.0));
                let dir = deviate(&-t, &lateral, p.renal_takeoff_deg.to_radians());
                let mut c = CurveBuilder::new(o, dir);
                c.pieces(
                    p.renal_length_mm,
                    &[s(0.25), a(0.30, 12.0, [0.0, 0.0, 1.0]), s(0.45)],
                    tort,
                    rmin,
                );
                branches.push(c.finish(
                    name,
                    &[(0.0, p.renal_radius_mm), (1.0, 0.9 * p.renal_radius_mm)],
                    Some(att),
                ));
                branches.len() - 1
            };
        let lumbar_i = {
            let (o, t, att) = on_parent(&branches, 0, p.lumbar_attach_mm);
            let dir = deviate(&-t, &Vector3::new(0.5, -1.0, 0.0), 85f64.to_radians());
            let mut c = CurveBuilder::new(o, dir);
            c.pieces(
                p.lumbar_length_mm,
                &[s(0.4), a(0.3, 20.0, [1.0, 0.0, 0.0]), s(0.3)],
                tort,
                rmin,
            );
            branches.push(c.finish(
                "Lumbar",
                &[(0.0, p.lumbar_radius_mm), (1.0, 0.85 * p.lumbar_radius_mm)],
                Some(att),
            ));
            branches.len() - 1
        };
        let _ = lumbar_i;
        let rra_i = renal(&mut branches, "RRA", p.rra_attach_mm, 1.0, 0.35);
        let lra_i = renal(&mut branches, "LRA", p.lra_attach_mm, -1.0, 0.25);
        {
            let (o, t, att) = on_parent(&branches, 0, p.sma_attach_mm);
            let dir = deviate(&-t, &Vector3::y(), p.sma_takeoff_deg.to_radians());
            let mut c = CurveBuilder::new(o, dir);
            c.pieces(
                p.sma_length_mm,
                &[s(0.3), a(0.3, 15.0, [0.0, 0.0, -1.0]), s(0.4)],
                tort,
                rmin,
            );
            branches.push(c.finish(
                "SMA",
                &[(0.0, p.sma_radius_mm), (1.0, 0.85 * p.sma_radius_mm)],
                Some(att),
            ));
        }
        let segmental = |branches: &mut Vec<Branch>, parent: usize, prefix: &str| {
            let (o, t, att) = on_parent(branches, parent, f64::INFINITY);
            let mut out = [0usize; 2];
            for (slot, (suffix, y)) in out.iter_mut().zip([("anterior", 1.0), ("posterior", -1.0)])
            {
                let hint = Vector3::new(0.0, y, 0.0);
                let mut c =
                    CurveBuilder::new(o, deviate(&t, &hint, p.segmental_angle_deg.to_radians()));
                c.pieces(
                    p.segmental_length_mm,
                    &[s(0.4), a(0.3, 15.0, [0.0, 0.0, -y]), s(0.3)],
                    tort,
                    rmin,
                );
                let name = format!("{prefix}_{suffix}");
                branches.push(c.finish(
                    &name,
                    &[
                        (0.0, p.segmental_radius_mm),
                        (1.0, 0.9 * p.segmental_radius_mm),
                    ],
                    Some(att.clone()),
                ));
                *slot = branches.len() - 1;
            }
            out
        };
        let [la, lp] = segmental(&mut branches, lra_i, "LRA");
        let [ra, rp] = segmental(&mut branches, rra_i, "RRA");
        let m = p.target_margin_mm;
        let targets = vec![
            target_on(&branches, "LRA_anterior", la, m),
            target_on(&branches, "LRA_posterior", lp, m),
            target_on(&branches, "RRA_anterior", ra, m),
            target_on(&branches, "RRA_posterior", rp, m),
        ];
        Anatomy {
            name: "renal".into(),
            branches,
            insertion_mm: Vector3::zeros(),
            insertion_dir: z,
            targets,
            wire: "0.035".into(),
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    #[test]
    fn kinds_parse_and_print() {
        for k in AnatomyKind::ALL {
            assert_eq!(k.to_string().parse::<AnatomyKind>().unwrap(), k);
        }
        assert!("aorta".parse::<AnatomyKind>().is_err());
        assert_eq!(
            "Carotid".parse::<AnatomyKind>().unwrap(),
            AnatomyKind::Carotid
        );
    }

    #[test]
    fn references_and_random_instances_validate() {
        for k in AnatomyKind::ALL {
            generate(k, None)
                .validate()
                .unwrap_or_else(|e| panic!("{k} reference: {e}"));
            for seed in 0..50 {
                generate(k, Some(seed))
                    .validate()
                    .unwrap_or_else(|e| panic!("{k} seed {seed}: {e}"));
            }
        }
    }

    #[test]
    fn generation_is_deterministic_per_seed() {
        for k in AnatomyKind::ALL {
            assert_eq!(generate(k, Some(9)), generate(k, Some(9)));
            assert_ne!(generate(k, Some(9)), generate(k, Some(10)));
            assert_eq!(generate(k, None), generate(k, None));
        }
    }

    #[test]
    fn children_start_exactly_on_parent_and_root_at_insertion() {
        for k in AnatomyKind::ALL {
            for seed in [None, Some(1), Some(2)] {
                let a = generate(k, seed);
                assert!((a.branches[0].points_mm[0] - a.insertion_mm).norm() < 1e-12);
                let t0 = (a.branches[0].points_mm[1] - a.branches[0].points_mm[0]).normalize();
                assert!((t0 - a.insertion_dir).norm() < 1e-9);
                for b in &a.branches[1..] {
                    let att = b.attach.as_ref().unwrap();
                    let (p, _) = a.branches[att.parent].at_arc(att.arc_mm);
                    assert!((b.points_mm[0] - p).norm() < 1e-9, "{k} {}", b.name);
                }
            }
        }
    }

    #[test]
    fn randomised_instances_cover_real_anatomy() {
        let mut max_aorta = 0.0f64;
        let mut types = [0usize; 3];
        let mut common = 0;
        let mut right = 0;
        for seed in 0..200 {
            let p = CarotidParams::randomized(seed);
            max_aorta = max_aorta.max(p.arch_radius_start_mm);
            types[p.arch_type as usize] += 1;
            common += usize::from(p.common_origin);
            let c = generate(AnatomyKind::Coronary, Some(seed));
            if c.branch_index("RCA").is_some() {
                right += 1;
                assert!(c.target_index("PDA").is_some() && c.target_index("AM").is_some());
            } else {
                for b in ["D2", "OM2", "S1", "S2"] {
                    assert!(c.branch_index(b).is_some(), "seed {seed}: no {b}");
                }
            }
        }
        assert!(max_aorta > 16.0, "{max_aorta}");
        assert!(types.iter().all(|&n| n > 20), "{types:?}");
        assert!(common > 20 && right > 30, "{common} {right}");
    }

    #[test]
    fn arch_types_lower_the_origins_and_a_common_origin_shares_one() {
        let z_top = |a: &Anatomy| {
            a.branches[0]
                .points_mm
                .iter()
                .map(|p| p.z)
                .fold(f64::MIN, f64::max)
        };
        let drop_of = |a: &Anatomy, name: &str| {
            let b = &a.branches[a.branch_index(name).unwrap()];
            z_top(a) - b.points_mm[0].z
        };
        let lcca_d = 2.0 * CarotidParams::default().lcca_radius_mm;
        let mut last = -1.0;
        for t in [ArchType::I, ArchType::II, ArchType::III] {
            let a = CarotidParams {
                arch_type: t,
                ..Default::default()
            }
            .build();
            a.validate().unwrap();
            let d = drop_of(&a, "BCT");
            assert!(d > last, "{t:?}: BCT {d:.1} mm below the top");
            last = d;
            match t {
                ArchType::I => assert!(d < lcca_d, "{d}"),
                ArchType::II => assert!((lcca_d..=2.0 * lcca_d).contains(&d), "{d}"),
                ArchType::III => assert!(d > 2.0 * lcca_d, "{d}"),
            }
        }
        let a = CarotidParams {
            common_origin: true,
            ..Default::default()
        }
        .build();
        a.validate().unwrap();
        let (b, l) = (
            &a.branches[a.branch_index("BCT").unwrap()],
            &a.branches[a.branch_index("LCCA").unwrap()],
        );
        assert!((b.points_mm[0] - l.points_mm[0]).norm() < 1e-9);
        let r = CarotidParams::default().with_aorta_radius_mm(17.0).build();
        assert!((r.branches[0].at_arc(40.0).1 - 17.0).abs() < 0.6);
    }

    #[test]
    fn params_deserialize_with_defaults_and_deny_unknown() {
        let p: CoronaryParams = toml::from_str("lad_length_mm = 70.0").unwrap();
        assert_eq!(p.lad_length_mm, 70.0);
        assert_eq!(p.lm_length_mm, 10.0);
        assert!(toml::from_str::<RenalParams>("bogus = 1").is_err());
    }
}

/// A difficulty tier of the randomised generators.
///
/// `easy` is [`generate`]'s randomisation (take-offs within ±10° of the reference ones, which lean
/// toward the wire's direction of travel, so a pre-bent tip pushed straight often catches them).
/// `hard` draws, on top of that, take-offs that defeat a straight push: acute and retrograde
/// branches that need a retraction, a rotation of the shaped tip into the ostium and a re-entry.
/// Coronary: D1 and OM1 leave at 75–105° from their parent (against the direction of travel at
/// the top of the range), 20 % thinner, with the bend scale (tortuosity) in [1.2, 1.6] and the
/// LAD / LCx deviating 45–60° from the left main. Carotid (a type III-like arch): the great
/// vessels arise 0–10° further along the arch and point back against the wire's direction of
/// travel (LCCA 50–75° from the arch's backward tangent, brachiocephalic trunk 100–125° from its
/// forward one). Renal: the renal arteries leave 55–75° from the caudal axis (pointing down,
/// against a femoral approach), with segmental branches 40–55° off the renal axis.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Difficulty {
    /// The randomisation of [`generate`].
    #[default]
    Easy,
    /// Acute and retrograde take-offs (see the type's docs).
    Hard,
}

impl Difficulty {
    /// Both tiers, easiest first.
    pub const ALL: [Difficulty; 2] = [Difficulty::Easy, Difficulty::Hard];

    /// The lowercase name (`"easy"`, `"hard"`).
    pub fn as_str(self) -> &'static str {
        match self {
            Difficulty::Easy => "easy",
            Difficulty::Hard => "hard",
        }
    }
}

impl fmt::Display for Difficulty {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// An unknown difficulty tier name.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown difficulty `{0}` (expected easy or hard)")]
pub struct UnknownDifficulty(pub String);

impl FromStr for Difficulty {
    type Err = UnknownDifficulty;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim().to_ascii_lowercase().as_str() {
            "easy" => Ok(Difficulty::Easy),
            "hard" => Ok(Difficulty::Hard),
            _ => Err(UnknownDifficulty(s.to_string())),
        }
    }
}

/// A randomised instance of a difficulty tier (deterministic per seed; `Easy` equals
/// `generate(kind, Some(seed))`).
pub fn generate_tier(kind: AnatomyKind, seed: u64, difficulty: Difficulty) -> Anatomy {
    if difficulty == Difficulty::Easy {
        return generate(kind, Some(seed));
    }
    let mut r = SplitMix64::from_state(seed ^ 0x4A_5D00_0000_0007);
    match kind {
        AnatomyKind::Coronary => {
            let b = CoronaryParams::randomized(seed);
            CoronaryParams {
                d1_angle_deg: r.range(75.0, 105.0),
                om1_angle_deg: r.range(75.0, 105.0),
                d1_radius_mm: 0.8 * b.d1_radius_mm,
                om1_radius_mm: 0.8 * b.om1_radius_mm,
                tortuosity: r.range(1.2, 1.6),
                lad_deviation_deg: r.range(45.0, 60.0),
                lcx_deviation_deg: r.range(45.0, 60.0),
                ..b
            }
            .build()
        }
        AnatomyKind::Carotid => {
            let b = CarotidParams::randomized(seed);
            let shift = r.range(0.0, 10.0);
            CarotidParams {
                lcca_arch_deg: b.lcca_arch_deg + shift,
                bct_arch_deg: b.bct_arch_deg + shift,
                lcca_tangent_deg: r.range(50.0, 75.0),
                bct_tangent_deg: r.range(100.0, 125.0),
                ..b
            }
            .build()
        }
        AnatomyKind::Renal => {
            let b = RenalParams::randomized(seed);
            RenalParams {
                renal_takeoff_deg: r.range(55.0, 75.0),
                segmental_angle_deg: r.range(40.0, 55.0),
                ..b
            }
            .build()
        }
    }
}

#[cfg(test)]
mod tier_tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    #[test]
    fn hard_instances_are_valid_deterministic_and_differ_from_easy() {
        for kind in AnatomyKind::ALL {
            for seed in 0..60u64 {
                let h = generate_tier(kind, seed, Difficulty::Hard);
                h.validate()
                    .unwrap_or_else(|e| panic!("{kind} hard seed {seed}: {e}"));
                assert_eq!(h, generate_tier(kind, seed, Difficulty::Hard));
                assert_ne!(h, generate_tier(kind, seed, Difficulty::Easy));
            }
            assert_eq!(
                generate_tier(kind, 5, Difficulty::Easy),
                generate(kind, Some(5))
            );
        }
        assert_eq!("HARD".parse::<Difficulty>().unwrap(), Difficulty::Hard);
        assert!("medium".parse::<Difficulty>().is_err());
    }
}
