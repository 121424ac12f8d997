//! Observation layouts: every entry of the policy observation and of the classifier's vector input
//! named, with its raw quantity, unit and encoding, and a version derived from all of that.
//!
//! A [`Layout`] is a named sequence of [`Block`]s (`s_pose`, `s_env`, `g_goal`, `s_geo`), each a
//! fixed array of [`Entry`]s. [`crate::features::features_at`] writes every stored float through its
//! entry's [`Entry::encode`], so the table *is* the scaling the code applies, and
//! [`Layout::version`] hashes the table (layout name, block names, entry names, units, encodings,
//! clamps, values when absent). Renaming, reordering, rescaling or re-clamping an entry therefore
//! changes the version, and files that carry the old version (policies, classifier weights,
//! datasets) are refused on load. The versions of the shipped layouts are also pinned in a test,
//! so that a change shows up in review.
//!
//! Three layouts exist: [`ROUTE`], the policy observation `s_pose ‖ s_env ‖ g_goal` of the `route`
//! observation mode, [`LOCAL`], the policy observation `s_pose ‖ s_local ‖ g_goal` of the `local`
//! mode (the paper's state), and [`CLASSIFIER`], the classifier's vector input
//! `s_pose ‖ g_goal ‖ s_geo`.

use std::fmt::Write as _;

/// How an entry's raw value becomes the stored float: `op`, then `min(clamp_max)`, then `as f32`;
/// `absent` where the raw quantity does not exist (no bifurcation ahead).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Scale {
    /// Stored as is (unit vectors, actions, ratios).
    Identity,
    /// Divided by the constant.
    Div(f64),
    /// Multiplied by the constant.
    Mul(f64),
}

/// One named entry of a block.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Entry {
    /// Name, unique within every layout it appears in (`ahead8_x`, `geo_next_bif`).
    pub name: &'static str,
    /// The raw quantity and its unit and frame, in words.
    pub raw: &'static str,
    /// Scaling of the raw value.
    pub scale: Scale,
    /// Upper clamp applied after scaling.
    pub clamp_max: Option<f64>,
    /// Stored value where the raw quantity is absent.
    pub absent: Option<f64>,
}

impl Entry {
    const fn new(name: &'static str, raw: &'static str, scale: Scale) -> Self {
        Self {
            name,
            raw,
            scale,
            clamp_max: None,
            absent: None,
        }
    }

    const fn clamped(mut self, max: f64) -> Self {
        self.clamp_max = Some(max);
        self
    }

    const fn or_absent(mut self, v: f64) -> Self {
        self.absent = Some(v);
        self
    }

    /// The stored value of a raw value (`None`: absent; an entry without an `absent` value stores 0).
    #[inline]
    pub fn encode(&self, raw: Option<f64>) -> f32 {
        let v = match raw {
            None => self.absent.unwrap_or(0.0),
            Some(x) => {
                let y = match self.scale {
                    Scale::Identity => x,
                    Scale::Div(d) => x / d,
                    Scale::Mul(m) => x * m,
                };
                match self.clamp_max {
                    Some(c) => y.min(c),
                    None => y,
                }
            }
        };
        v as f32
    }
}

/// A named group of entries (`s_pose`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Block {
    /// Name of the block.
    pub name: &'static str,
    /// Entries in storage order.
    pub entries: &'static [Entry],
}

impl Block {
    /// Encodes `raw` (one value per entry, in order) into `out`.
    #[inline]
    pub fn encode_into(&self, raw: &[Option<f64>], out: &mut [f32]) {
        debug_assert_eq!(raw.len(), self.entries.len());
        debug_assert_eq!(out.len(), self.entries.len());
        for ((o, e), r) in out.iter_mut().zip(self.entries).zip(raw) {
            *o = e.encode(*r);
        }
    }
}

/// A named sequence of blocks: the layout of one flat vector.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Layout {
    /// Name (`route`, `classifier`); the version starts with it.
    pub name: &'static str,
    /// Blocks in storage order.
    pub blocks: &'static [&'static Block],
}

impl Layout {
    /// Number of floats.
    pub fn dim(&self) -> usize {
        self.blocks.iter().map(|b| b.entries.len()).sum()
    }

    /// Entries in storage order.
    pub fn entries(&self) -> impl Iterator<Item = &'static Entry> + '_ {
        self.blocks.iter().flat_map(|b| b.entries.iter())
    }

    /// Entry names in storage order.
    pub fn names(&self) -> Vec<&'static str> {
        self.entries().map(|e| e.name).collect()
    }

    /// Index of the entry `name` in the flat vector.
    pub fn index_of(&self, name: &str) -> Option<usize> {
        self.entries().position(|e| e.name == name)
    }

    /// The canonical text the version hashes: one line per block and entry, floats as their bits.
    pub fn canonical(&self) -> String {
        fn opt(v: Option<f64>) -> String {
            v.map_or_else(|| "-".into(), |x| format!("{:016x}", x.to_bits()))
        }
        let mut s = format!("layout {}\n", self.name);
        for b in self.blocks {
            let _ = writeln!(s, "block {} {}", b.name, b.entries.len());
            for e in b.entries {
                let scale = match e.scale {
                    Scale::Identity => "id".to_owned(),
                    Scale::Div(d) => format!("div {:016x}", d.to_bits()),
                    Scale::Mul(m) => format!("mul {:016x}", m.to_bits()),
                };
                let _ = writeln!(
                    s,
                    "{}|{}|{}|{}|{}",
                    e.name,
                    e.raw,
                    scale,
                    opt(e.clamp_max),
                    opt(e.absent)
                );
            }
        }
        s
    }

    /// The version: `{name}-{hash}`, the hash a 32-bit fold of FNV-1a 64 over [`Self::canonical`].
    pub fn version(&self) -> String {
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        for b in self.canonical().bytes() {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
        format!("{}-{:08x}", self.name, (h ^ (h >> 32)) as u32)
    }
}

const fn id(name: &'static str, raw: &'static str) -> Entry {
    Entry::new(name, raw, Scale::Identity)
}
const fn div(name: &'static str, raw: &'static str, d: f64) -> Entry {
    Entry::new(name, raw, Scale::Div(d))
}

const TIP_REL: &str = "tip position minus the insertion point, mm, world";
const TIP_DIR: &str = "unit tip direction, world";
const BEND_DIR: &str = "unit bend direction orthogonalised to the tip direction, world";
const AHEAD: &str = "target-path centreline point this far ahead of the tip's projection minus the tip, mm, tip frame";
const RADIUS: &str = "lumen radius on the target path this far ahead of the tip's projection, mm";
const BIF_DIR: &str =
    "direction of the target child after the next bifurcation, unit, tip frame (0 if none)";
const GOAL: &str = "target point minus the tip, mm, tip frame";

/// s_pose: tip position, direction and bend direction (world), inserted length, last action.
pub static S_POSE: Block = Block {
    name: "s_pose",
    entries: &[
        div("tip_x", TIP_REL, 100.0),
        div("tip_y", TIP_REL, 100.0),
        div("tip_z", TIP_REL, 100.0),
        id("dir_x", TIP_DIR),
        id("dir_y", TIP_DIR),
        id("dir_z", TIP_DIR),
        id("bend_x", BEND_DIR),
        id("bend_y", BEND_DIR),
        id("bend_z", BEND_DIR),
        div("inserted", "inserted wire length, mm", 100.0),
        id("last_a0", "last action, translation, in [-1, 1]"),
        id("last_a1", "last action, rotation, in [-1, 1]"),
    ],
};

/// s_env of the `route` mode: the target path ahead in the tip frame, radii there, the next
/// bifurcation on it, the remaining path, the deviation.
pub static S_ENV_ROUTE: Block = Block {
    name: "s_env",
    entries: &[
        div("ahead2_x", AHEAD, 10.0),
        div("ahead2_y", AHEAD, 10.0),
        div("ahead2_z", AHEAD, 10.0),
        div("ahead4_x", AHEAD, 10.0),
        div("ahead4_y", AHEAD, 10.0),
        div("ahead4_z", AHEAD, 10.0),
        div("ahead6_x", AHEAD, 10.0),
        div("ahead6_y", AHEAD, 10.0),
        div("ahead6_z", AHEAD, 10.0),
        div("ahead8_x", AHEAD, 10.0),
        div("ahead8_y", AHEAD, 10.0),
        div("ahead8_z", AHEAD, 10.0),
        div("ahead12_x", AHEAD, 10.0),
        div("ahead12_y", AHEAD, 10.0),
        div("ahead12_z", AHEAD, 10.0),
        div("ahead16_x", AHEAD, 10.0),
        div("ahead16_y", AHEAD, 10.0),
        div("ahead16_z", AHEAD, 10.0),
        div("ahead24_x", AHEAD, 10.0),
        div("ahead24_y", AHEAD, 10.0),
        div("ahead24_z", AHEAD, 10.0),
        div("ahead32_x", AHEAD, 10.0),
        div("ahead32_y", AHEAD, 10.0),
        div("ahead32_z", AHEAD, 10.0),
        div("radius2", RADIUS, 5.0),
        div("radius4", RADIUS, 5.0),
        div("radius6", RADIUS, 5.0),
        div("radius8", RADIUS, 5.0),
        div("radius12", RADIUS, 5.0),
        div("radius16", RADIUS, 5.0),
        div("radius24", RADIUS, 5.0),
        div("radius32", RADIUS, 5.0),
        div(
            "next_bif",
            "arc from the tip's projection to the next bifurcation on the target path, mm",
            20.0,
        )
        .clamped(5.0)
        .or_absent(5.0),
        id("bif_dir_x", BIF_DIR),
        id("bif_dir_y", BIF_DIR),
        id("bif_dir_z", BIF_DIR),
        div(
            "remaining",
            "target-path length beyond the tip's projection, mm",
            100.0,
        ),
        id(
            "deviation_ratio",
            "distance from the target-path centreline over the local lumen radius",
        )
        .clamped(10.0),
    ],
};

/// g_goal: the target relative to the tip.
pub static G_GOAL: Block = Block {
    name: "g_goal",
    entries: &[
        div("goal_x", GOAL, 50.0),
        div("goal_y", GOAL, 50.0),
        div("goal_z", GOAL, 50.0),
        div(
            "goal_dist",
            "distance from the tip to the target point, mm",
            100.0,
        ),
    ],
};

/// s_geo: the classifier's geometric cues. The distances are scaled so that 1.0 falls on the phase
/// boundaries of the default oracle (10 mm before a bifurcation, 5 mm after it, 15 mm before the
/// target), where a classifier needs its resolution.
pub static S_GEO: Block = Block {
    name: "s_geo",
    entries: &[
        Entry::new(
            "geo_curvature",
            "target-path turning angle between the tangents 2 mm behind and ahead over 4 mm, rad/mm",
            Scale::Mul(10.0),
        ),
        div(
            "geo_radius",
            "lumen radius at the tip's projection, mm",
            5.0,
        ),
        div(
            "geo_next_bif",
            "arc to the next bifurcation on the target path, mm",
            10.0,
        )
        .clamped(3.0)
        .or_absent(3.0),
        div(
            "geo_since_bif",
            "arc since the last bifurcation on the target path, mm",
            5.0,
        )
        .clamped(3.0)
        .or_absent(3.0),
        div(
            "geo_remaining",
            "target-path length beyond the tip's projection, mm",
            15.0,
        )
        .clamped(20.0),
        div(
            "geo_tip_angle",
            "angle between the tip direction and the path tangent, rad",
            std::f64::consts::PI,
        ),
        div(
            "geo_branches",
            "children at the next bifurcation (0 if none), count",
            4.0,
        ),
        id(
            "geo_deviation_ratio",
            "distance from the target-path centreline over the local lumen radius",
        )
        .clamped(10.0),
    ],
};

const BIF_SLOT_DIR: &str = "unit direction of a branch at the nearest bifurcation ahead in the host vessel (slot 0 the vessel continuing, then its side branches by take-off), over its first 8 mm, tip frame (0 if no such slot)";
const BIF_SLOT_RADIUS: &str =
    "lumen radius of that branch 4 mm past the bifurcation, mm (0 if no such slot)";

/// s_env of the `local` mode (s_local): the vessel geometry around the tip from the vessel map alone,
/// nothing of the target path.
pub static S_ENV_LOCAL: Block = Block {
    name: "s_local",
    entries: &[
        div(
            "vessel_radius",
            "lumen radius of the host vessel at the tip's nearest centreline point, mm",
            5.0,
        ),
        id(
            "vessel_dir_x",
            "unit centreline tangent of the host vessel there (distal), tip frame",
        ),
        id(
            "vessel_dir_y",
            "unit centreline tangent of the host vessel there (distal), tip frame",
        ),
        id(
            "vessel_dir_z",
            "unit centreline tangent of the host vessel there (distal), tip frame",
        ),
        id(
            "vessel_ahead_dir_x",
            "unit centreline tangent of the host vessel 8 mm further, tip frame",
        ),
        id(
            "vessel_ahead_dir_y",
            "unit centreline tangent of the host vessel 8 mm further, tip frame",
        ),
        id(
            "vessel_ahead_dir_z",
            "unit centreline tangent of the host vessel 8 mm further, tip frame",
        ),
        Entry::new(
            "vessel_curvature",
            "host-vessel turning angle between the tangents 2 mm behind and ahead over 4 mm, rad/mm",
            Scale::Mul(10.0),
        ),
        id(
            "vessel_deviation_ratio",
            "distance from the host-vessel centreline over its radius",
        )
        .clamped(10.0),
        div(
            "vessel_ahead_radius",
            "lumen radius of the host vessel 8 mm further, mm",
            5.0,
        ),
        div("vessel_end", "arc to the end of the host vessel, mm", 100.0).clamped(3.0),
        div(
            "bif_dist",
            "arc to the nearest bifurcation ahead in the host vessel, mm",
            20.0,
        )
        .clamped(5.0)
        .or_absent(5.0),
        div(
            "bif_count",
            "branches at that bifurcation (the vessel continuing and its side branches), count",
            4.0,
        ),
        id("bif0_dir_x", BIF_SLOT_DIR),
        id("bif0_dir_y", BIF_SLOT_DIR),
        id("bif0_dir_z", BIF_SLOT_DIR),
        div("bif0_radius", BIF_SLOT_RADIUS, 5.0),
        id("bif1_dir_x", BIF_SLOT_DIR),
        id("bif1_dir_y", BIF_SLOT_DIR),
        id("bif1_dir_z", BIF_SLOT_DIR),
        div("bif1_radius", BIF_SLOT_RADIUS, 5.0),
        id("bif2_dir_x", BIF_SLOT_DIR),
        id("bif2_dir_y", BIF_SLOT_DIR),
        id("bif2_dir_z", BIF_SLOT_DIR),
        div("bif2_radius", BIF_SLOT_RADIUS, 5.0),
    ],
};

/// The policy observation of the `local` mode (the paper's state): `s_pose ‖ s_local ‖ g_goal`.
pub static LOCAL: Layout = Layout {
    name: "local",
    blocks: &[&S_POSE, &S_ENV_LOCAL, &G_GOAL],
};

/// The policy observation of the `route` mode: `s_pose ‖ s_env ‖ g_goal`.
pub static ROUTE: Layout = Layout {
    name: "route",
    blocks: &[&S_POSE, &S_ENV_ROUTE, &G_GOAL],
};

/// s_map: the classifier's vessel-map cues, from the tip's position and direction, the anatomy and
/// the target alone (so a deployed loop computes them from the lifted tip exactly as the simulator
/// does). In mm, unscaled: the oracle's retraction rules turn on sub-millimetre margins.
pub static S_MAP: Block = Block {
    name: "s_map",
    entries: &[
        id(
            "map_clearance",
            "least clearance of the tip and of the points one and two distal segments behind it along the tip direction, in the union of the anatomy's tubes (radius at the nearest centreline point minus the distance to it, the largest over branches), less the wire's radius, mm",
        )
        .clamped(10.0),
        id(
            "map_off_path",
            "the tip's clearance in the union of all tubes minus its clearance in the target path's tubes, mm (0 inside the path's lumen)",
        )
        .clamped(10.0),
        id(
            "map_overshoot",
            "in a target-path vessel (host by the vessel map) that is not the last: the tip's arc along it past the take-off of the next path vessel, floored at -10 mm; -10 elsewhere",
        )
        .clamped(10.0)
        .or_absent(-10.0),
    ],
};

/// The classifier's vessel-map cues on their own (a separate layout, so that models and datasets
/// without them keep their `classifier` version): `s_map`.
pub static CLASSIFIER_MAP: Layout = Layout {
    name: "classifier_map",
    blocks: &[&S_MAP],
};

/// The classifier's vector input: `s_pose ‖ g_goal ‖ s_geo`.
pub static CLASSIFIER: Layout = Layout {
    name: "classifier",
    blocks: &[&S_POSE, &G_GOAL, &S_GEO],
};

/// Every layout, by name.
pub static LAYOUTS: [&Layout; 4] = [&ROUTE, &LOCAL, &CLASSIFIER, &CLASSIFIER_MAP];

/// The layout called `name`.
pub fn layout(name: &str) -> Option<&'static Layout> {
    LAYOUTS.iter().copied().find(|l| l.name == name)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::features::{CLASSIFIER_VEC_DIM, ENV_DIM, GEO_DIM, GOAL_DIM, OBS_DIM, POSE_DIM};

    #[test]
    fn block_sizes_match_the_dimensions() {
        assert_eq!(S_POSE.entries.len(), POSE_DIM);
        assert_eq!(S_ENV_ROUTE.entries.len(), ENV_DIM);
        assert_eq!(G_GOAL.entries.len(), GOAL_DIM);
        assert_eq!(S_GEO.entries.len(), GEO_DIM);
        assert_eq!(ROUTE.dim(), OBS_DIM);
        assert_eq!(S_ENV_LOCAL.entries.len(), crate::features::LOCAL_ENV_DIM);
        assert_eq!(LOCAL.dim(), crate::features::LOCAL_OBS_DIM);
        assert_eq!(CLASSIFIER.dim(), CLASSIFIER_VEC_DIM);
    }

    #[test]
    fn names_are_unique_across_all_blocks() {
        let mut all: Vec<&str> = [&S_POSE, &S_ENV_ROUTE, &S_ENV_LOCAL, &G_GOAL, &S_GEO]
            .iter()
            .flat_map(|b| b.entries.iter().map(|e| e.name))
            .collect();
        let n = all.len();
        all.sort_unstable();
        all.dedup();
        assert_eq!(all.len(), n);
    }

    /// The shipped layouts' versions. A failure here means the layout changed: files written with
    /// the old version (policies/, models/, datasets) no longer load. Retrain or re-export them,
    /// write the change into docs/RESULTS.md, then update the pinned value.
    #[test]
    fn shipped_versions_are_pinned() {
        assert_eq!(ROUTE.version(), "route-83ef7ed6");
        assert_eq!(LOCAL.version(), "local-8715e31f");
        assert_eq!(CLASSIFIER.version(), "classifier-78caf17b");
    }

    #[test]
    fn any_change_of_name_scale_or_clamp_changes_the_version() {
        static RENAMED: Block = Block {
            name: "g_goal",
            entries: &[
                div("goal_x", GOAL, 50.0),
                div("goal_y", GOAL, 50.0),
                div("goal_z", GOAL, 50.0),
                div(
                    "goal_distance",
                    "distance from the tip to the target point, mm",
                    100.0,
                ),
            ],
        };
        static RESCALED: Block = Block {
            name: "g_goal",
            entries: &[
                div("goal_x", GOAL, 50.0),
                div("goal_y", GOAL, 50.0),
                div("goal_z", GOAL, 50.0),
                div(
                    "goal_dist",
                    "distance from the tip to the target point, mm",
                    99.0,
                ),
            ],
        };
        static CLAMPED: Block = Block {
            name: "g_goal",
            entries: &[
                div("goal_x", GOAL, 50.0),
                div("goal_y", GOAL, 50.0),
                div("goal_z", GOAL, 50.0),
                div(
                    "goal_dist",
                    "distance from the tip to the target point, mm",
                    100.0,
                )
                .clamped(5.0),
            ],
        };
        static BASE: Layout = Layout {
            name: "route",
            blocks: &[&S_POSE, &S_ENV_ROUTE, &G_GOAL],
        };
        static L_RENAMED: Layout = Layout {
            name: "route",
            blocks: &[&S_POSE, &S_ENV_ROUTE, &RENAMED],
        };
        static L_RESCALED: Layout = Layout {
            name: "route",
            blocks: &[&S_POSE, &S_ENV_ROUTE, &RESCALED],
        };
        static L_CLAMPED: Layout = Layout {
            name: "route",
            blocks: &[&S_POSE, &S_ENV_ROUTE, &CLAMPED],
        };
        static REORDERED: Layout = Layout {
            name: "route",
            blocks: &[&S_POSE, &G_GOAL, &S_ENV_ROUTE],
        };
        static RENAMED_LAYOUT: Layout = Layout {
            name: "local",
            blocks: &[&S_POSE, &S_ENV_ROUTE, &G_GOAL],
        };
        assert_eq!(BASE.version(), ROUTE.version());
        for l in [
            &L_RENAMED,
            &L_RESCALED,
            &L_CLAMPED,
            &REORDERED,
            &RENAMED_LAYOUT,
        ] {
            assert_ne!(l.version(), ROUTE.version());
        }
    }

    #[test]
    fn encode_applies_scale_clamp_and_absent() {
        let e = div("x", "", 20.0).clamped(5.0).or_absent(5.0);
        assert_eq!(e.encode(Some(40.0)), 2.0);
        assert_eq!(e.encode(Some(400.0)), 5.0);
        assert_eq!(e.encode(None), 5.0);
        assert_eq!(id("y", "").encode(None), 0.0);
        assert_eq!(
            Entry::new("z", "", Scale::Mul(10.0)).encode(Some(0.25)),
            2.5
        );
        assert_eq!(layout("route"), Some(&ROUTE));
        assert_eq!(ROUTE.index_of("goal_dist"), Some(OBS_DIM - 1));
        assert_eq!(
            CLASSIFIER.index_of("geo_remaining"),
            Some(POSE_DIM + GOAL_DIM + 4)
        );
    }
}
