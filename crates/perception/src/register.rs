//! Registration: lifting a 2D detection onto the vessel map, as a `vlpr_sim::features::TipState`.
//!
//! # Method
//! The centrelines of every branch are sampled every `sample_spacing_mm` and projected with the
//! renderer's camera model ([`CameraModel`], orthographic). The samples form a graph along the tree
//! (consecutive samples of a branch; a child's first sample to its parent's sample at the take-off),
//! with each sample's distance along the tree from the insertion point.
//!
//! **Topology tracking.** The tip is searched only among samples within `|Δ inserted| +
//! search_slack_mm` *along the tree* of the previous estimate (a bounded Dijkstra on the graph), so
//! two vessels that overlap in projection but are far apart along the tree never swap. Without a
//! previous estimate (the first frame, or after [`Registration::reset`]), the candidates are the
//! samples no farther along the tree from the insertion than the robot's inserted length plus the
//! slack, and a candidate lying more than the slack short of the inserted length pays for it (where
//! two vessels overlap in projection, the one at the inserted length along the tree wins). Among the
//! candidates, the lowest cost wins: the distance from the 2D tip to the projected centreline over the
//! projected lumen radius, plus the misalignment of the imaged tip direction with the projected
//! centreline (refined on the adjacent projected segments). When the best tracked candidate lies
//! more than 1.5 radii from the tip (the image contradicts the track), the search is redone over the
//! whole map as without a track.
//!
//! **Confidence.** The detection's, lowered where the tip lies outside the projected lumen (beyond
//! the radius plus 2 px) and, times 0.3, where the robot has inserted more than `max_slack_mm` (15)
//! beyond the tip's distance along the tree: that wire is unaccounted for (buckling, a loop, or a tip
//! folded back and hidden on its shaft, where the tip found is the fold).
//!
//! **Lift.** The 3D tip is that centreline point moved in the image plane by the 2D residual
//! (clamped to the lumen radius); its depth is the centreline's, since one view cannot see more. The
//! tip direction keeps the image's in-plane direction and takes its depth component from the
//! centreline tangent there.
//!
//! **What comes from the robot.** A `TipState` also needs the inserted length, the last action and
//! the bend direction. The inserted length and the last action are the robot's own
//! ([`RobotState`]); they are what the robot commanded and measured, not estimated from the image.
//! The bend direction is the imaged one when the distal wire visibly turns in the image
//! ([`crate::TipPx::bend_px`], lifted into the plane perpendicular to the tip direction); when it does not
//! (a straight tip, or the bend plane seen edge-on), the previous bend direction is turned about the
//! tip direction by the robot's rotation since the last frame, as the torque carries the pre-shaped
//! tip round with the proximal end.

use crate::{Detection, PerceptionError, VesselPrior};
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use std::cmp::Ordering;
use std::collections::BinaryHeap;
use vlpr_sim::anatomy::{Anatomy, TargetPath};
use vlpr_sim::features::{ObsMode, Observation, TipState, features_at};
use vlpr_sim::render::Renderer;

/// A vessel whose projected tangent is shorter than this fraction of its length is seen end-on.
const END_ON_FRACTION: f64 = 0.3;

/// Scale of the cost of a candidate lying short of the inserted length along the tree, mm.
const SHORT_SCALE_MM: f64 = 20.0;

/// An orthographic camera: world mm to frame pixels (`x` right, `y` down, pixel centres at
/// `i + 0.5`), the renderer's model.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraModel {
    /// World point seen at pixel coordinates (0, 0), on the reference plane, mm.
    pub origin_mm_world: Vector3<f64>,
    /// Unit world direction of image +x.
    pub right: Vector3<f64>,
    /// Unit world direction of image +y.
    pub down: Vector3<f64>,
    /// Pixel spacing, mm per px.
    pub mm_per_px: f64,
    /// Image width, px.
    pub width_px: usize,
    /// Image height, px.
    pub height_px: usize,
}

impl CameraModel {
    /// Checks the model: finite, positive spacing, orthonormal axes, non-empty image.
    pub fn new(
        origin_mm_world: Vector3<f64>,
        right: Vector3<f64>,
        down: Vector3<f64>,
        mm_per_px: f64,
        width_px: usize,
        height_px: usize,
    ) -> Result<Self, PerceptionError> {
        let finite = |v: &Vector3<f64>| v.iter().all(|c| c.is_finite());
        if !(finite(&origin_mm_world) && finite(&right) && finite(&down)) {
            return Err(PerceptionError::InvalidCamera(
                "non-finite axis or origin".into(),
            ));
        }
        if !(mm_per_px.is_finite() && mm_per_px > 0.0) {
            return Err(PerceptionError::InvalidCamera(format!(
                "mm_per_px must be finite and > 0, got {mm_per_px}"
            )));
        }
        if (right.norm() - 1.0).abs() > 1e-6
            || (down.norm() - 1.0).abs() > 1e-6
            || right.dot(&down).abs() > 1e-6
        {
            return Err(PerceptionError::InvalidCamera(
                "right and down must be orthonormal".into(),
            ));
        }
        if width_px == 0 || height_px == 0 {
            return Err(PerceptionError::InvalidCamera(format!(
                "image is {width_px}x{height_px} px"
            )));
        }
        Ok(Self {
            origin_mm_world,
            right,
            down,
            mm_per_px,
            width_px,
            height_px,
        })
    }

    /// The camera model of a renderer (read through its public projection functions).
    pub fn from_renderer(r: &Renderer) -> Result<Self, PerceptionError> {
        let o = r.pixel_to_world_plane([0.0, 0.0]);
        let mm = r.mm_per_px();
        let right = (r.pixel_to_world_plane([1.0, 0.0]) - o) / mm;
        let down = (r.pixel_to_world_plane([0.0, 1.0]) - o) / mm;
        let n = r.image_size_px();
        Self::new(o, right, down, mm, n, n)
    }

    /// Unit view direction (`right x down`).
    pub fn view_dir(&self) -> Vector3<f64> {
        self.right.cross(&self.down)
    }

    /// Projects a world point (mm) to pixel coordinates.
    pub fn world_to_pixel(&self, p: &Vector3<f64>) -> [f64; 2] {
        let d = p - self.origin_mm_world;
        [
            d.dot(&self.right) / self.mm_per_px,
            d.dot(&self.down) / self.mm_per_px,
        ]
    }

    /// The world point at pixel coordinates `px` on the reference plane (through `origin_mm_world`).
    pub fn pixel_to_world_plane(&self, px: [f64; 2]) -> Vector3<f64> {
        self.origin_mm_world + (self.right * px[0] + self.down * px[1]) * self.mm_per_px
    }

    /// An image-plane vector in pixels as a world vector in mm.
    pub fn image_vec_to_world(&self, v_px: [f64; 2]) -> Vector3<f64> {
        (self.right * v_px[0] + self.down * v_px[1]) * self.mm_per_px
    }
}

/// What the robot reports with each frame.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct RobotState {
    /// Inserted wire length, mm.
    pub inserted_mm: f64,
    /// Accumulated proximal rotation, degrees.
    pub rotation_deg: f64,
    /// The last action a ∈ [-1, 1]² sent to the robot.
    pub last_action: [f64; 2],
}

impl RobotState {
    fn check(&self) -> Result<(), PerceptionError> {
        for (field, value) in [
            ("inserted_mm", self.inserted_mm),
            ("rotation_deg", self.rotation_deg),
            ("last_action[0]", self.last_action[0]),
            ("last_action[1]", self.last_action[1]),
        ] {
            if !value.is_finite() {
                return Err(PerceptionError::NonFiniteRobotState { field, value });
            }
        }
        Ok(())
    }
}

/// Tuning of the registration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RegistrationConfig {
    /// Centreline sample spacing, mm. Default 0.5.
    pub sample_spacing_mm: f64,
    /// Search window along the tree beyond the robot's insertion change since the last frame, mm.
    /// Default 8.
    pub search_slack_mm: f64,
    /// Vessel prior: lumen radius plus this margin, mm. Default 1.
    pub prior_margin_mm: f64,
    /// Vessel prior: plus this margin, px. Default 3.
    pub prior_margin_px: f64,
    /// Inserted length beyond the tip's distance along the tree from the insertion that still counts
    /// as ordinary slack, mm; beyond it the lift's confidence is lowered (a fold may hide the tip).
    /// Default 15.
    pub max_slack_mm: f64,
    /// Where the tip lies across the lumen: its distance from the centreline as a fraction of the
    /// lumen radius (a pre-shaped tip rests on the wall on the side it bends toward). Default 0.9.
    pub wall_offset_fraction: f64,
    /// Angle between the tip's direction and the vessel axis, toward its bend, in a wide lumen,
    /// degrees (the pre-shaped tip nearly at its rest shape). Default 55.
    pub tip_angle_deg: f64,
    /// The same angle in a narrow lumen (the tip straightened by the wall), degrees. Default 27.
    pub tip_angle_narrow_deg: f64,
    /// Lumen radii over which the tip angle goes from `tip_angle_narrow_deg` (at or below the first)
    /// to `tip_angle_deg` (at or above the second), mm. Default [2, 6].
    pub tip_angle_radii_mm: [f64; 2],
    /// Roll filter: spread of the tip's roll added per frame, degrees, plus `roll_noise_per_rotation`
    /// times the robot's rotation since the last frame. Default 4.
    pub roll_noise_deg: f64,
    /// Roll filter: spread added per degree of robot rotation (the tip lags and whips). Default 0.25.
    pub roll_noise_per_rotation: f64,
    /// Roll filter: spread of the imaged in-plane offset about the model's, as a fraction of the
    /// lumen radius (plus 1.5 px). Default 0.7: the tip does not always rest on the wall toward its
    /// bend (in a wide aorta, at an ostium), and a tighter spread lets the offset turn the roll
    /// against what the rotation and the tip direction say (session 14, docs/RESULTS.md).
    pub roll_offset_sigma: f64,
    /// Roll filter: spread of the imaged tip direction about the model's, degrees. Default 25.
    pub roll_direction_sigma_deg: f64,
    /// Roll filter: log-likelihood cost of a roll whose bend lies on the other side of the tip from
    /// the bend the image shows (when the distal wire visibly turns). Default 1.
    pub roll_bend_side_cost: f64,
    /// Tracked candidates: cost per lumen radius of depth (along the view) between a candidate's
    /// centreline and the last lifted tip. Vessels that overlap in the one view (a renal artery's
    /// anterior and posterior branches) cost the same in the image; the roll filter's depth of the
    /// last tip tells which the wire entered. Default 0.5 (session 15: renal deployments on
    /// perceived state 62/72 at 0, 72/72 at 0.5 over six seeds, docs/RESULTS.md).
    pub depth_continuity_weight: f64,
}

impl Default for RegistrationConfig {
    fn default() -> Self {
        Self {
            sample_spacing_mm: 0.5,
            search_slack_mm: 8.0,
            prior_margin_mm: 1.0,
            prior_margin_px: 3.0,
            max_slack_mm: 15.0,
            wall_offset_fraction: 0.9,
            tip_angle_deg: 55.0,
            tip_angle_narrow_deg: 27.0,
            tip_angle_radii_mm: [2.0, 6.0],
            roll_noise_deg: 4.0,
            roll_noise_per_rotation: 0.25,
            roll_offset_sigma: 0.7,
            roll_direction_sigma_deg: 25.0,
            roll_bend_side_cost: 1.0,
            depth_continuity_weight: 0.5,
        }
    }
}

impl RegistrationConfig {
    /// Any subset of the fields from TOML text (unknown keys rejected), then validated: the error
    /// names the bad key or field. `origin` names the text in the error (a path, `"--registration"`).
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, PerceptionError> {
        let cfg: Self = toml::from_str(text).map_err(|e| PerceptionError::ConfigFile {
            path: origin.to_string(),
            reason: e.to_string(),
        })?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// [`Self::from_toml_str`] of a file.
    pub fn from_file(path: &std::path::Path) -> Result<Self, PerceptionError> {
        let text = std::fs::read_to_string(path).map_err(|e| PerceptionError::ConfigFile {
            path: path.display().to_string(),
            reason: e.to_string(),
        })?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), PerceptionError> {
        for (field, v, lo) in [
            ("sample_spacing_mm", self.sample_spacing_mm, 1e-3),
            ("search_slack_mm", self.search_slack_mm, 0.0),
            ("prior_margin_mm", self.prior_margin_mm, 0.0),
            ("prior_margin_px", self.prior_margin_px, 0.0),
            ("max_slack_mm", self.max_slack_mm, 0.0),
            ("roll_noise_deg", self.roll_noise_deg, 0.0),
            ("roll_noise_per_rotation", self.roll_noise_per_rotation, 0.0),
            ("roll_offset_sigma", self.roll_offset_sigma, 1e-3),
            (
                "roll_direction_sigma_deg",
                self.roll_direction_sigma_deg,
                1e-3,
            ),
            ("roll_bend_side_cost", self.roll_bend_side_cost, 0.0),
            ("depth_continuity_weight", self.depth_continuity_weight, 0.0),
        ] {
            if !(v.is_finite() && v >= lo) {
                return Err(PerceptionError::InvalidConfig {
                    field,
                    reason: format!("must be finite and >= {lo}, got {v}"),
                });
            }
        }
        for (field, v, lo, hi) in [
            ("wall_offset_fraction", self.wall_offset_fraction, 0.0, 1.0),
            ("tip_angle_deg", self.tip_angle_deg, 0.0, 90.0),
            ("tip_angle_narrow_deg", self.tip_angle_narrow_deg, 0.0, 90.0),
        ] {
            if !(v.is_finite() && (lo..=hi).contains(&v)) {
                return Err(PerceptionError::InvalidConfig {
                    field,
                    reason: format!("must be in [{lo}, {hi}], got {v}"),
                });
            }
        }
        let [a, b] = self.tip_angle_radii_mm;
        if !(a.is_finite() && b.is_finite() && a >= 0.0 && b >= a) {
            return Err(PerceptionError::InvalidConfig {
                field: "tip_angle_radii_mm",
                reason: format!("must be finite with 0 <= first <= second, got [{a}, {b}]"),
            });
        }
        Ok(())
    }

    /// The tip angle in a lumen of radius `r_mm`, radians.
    fn tip_angle_rad(&self, r_mm: f64) -> f64 {
        let [a, b] = self.tip_angle_radii_mm;
        let f = if b > a {
            ((r_mm - a) / (b - a)).clamp(0.0, 1.0)
        } else if r_mm >= b {
            1.0
        } else {
            0.0
        };
        (self.tip_angle_narrow_deg + f * (self.tip_angle_deg - self.tip_angle_narrow_deg))
            .to_radians()
    }
}

/// A detection lifted onto the vessel map.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Lifted {
    /// The state for `vlpr_sim::features::features_at`.
    pub tip: TipState,
    /// Branch holding the tip.
    pub branch: usize,
    /// Arc length on that branch, mm.
    pub arc_mm: f64,
    /// Arc length of the tip's projection on the target path, mm.
    pub progress_mm: f64,
    /// Distance from the tip to the target path's centreline, mm.
    pub deviation_mm: f64,
    /// In-plane distance from the 2D tip to the projected centreline, mm.
    pub residual_mm: f64,
    /// Confidence in [0, 1]: the detection's, lowered when the tip lies outside the projected lumen;
    /// 0 when the state is held or predicted rather than measured.
    pub confidence: f64,
    /// Whether this frame measured the tip (false: the last state held, or the insertion-length
    /// prediction before any measurement).
    pub measured: bool,
    /// Whether the bend direction was seen in this frame (false: carried by the robot's rotation).
    pub bend_observed: bool,
}

#[derive(Debug, Clone, Copy)]
struct Sample {
    branch: usize,
    arc_mm: f64,
    p_mm: Vector3<f64>,
    px: [f64; 2],
    radius_mm: f64,
    from_insertion_mm: f64,
}

#[derive(Debug, Clone, Copy)]
struct LiftState {
    sample: usize,
    inserted_mm: f64,
    rotation_deg: f64,
    lifted: Lifted,
}

/// Lifts detections onto one anatomy seen by one camera, toward one target; holds the topology
/// track (the branch and arc of the last estimate).
#[derive(Debug, Clone)]
pub struct Registration {
    anatomy: Anatomy,
    camera: CameraModel,
    path: TargetPath,
    cfg: RegistrationConfig,
    samples: Vec<Sample>,
    adj: Vec<Vec<(u32, f64)>>,
    state: Option<LiftState>,
    roll: RollFilter,
    // Dijkstra scratch.
    dist: Vec<f64>,
    touched: Vec<u32>,
}

#[derive(PartialEq)]
struct Node(f64, u32);
impl Eq for Node {}
impl PartialOrd for Node {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for Node {
    fn cmp(&self, o: &Self) -> Ordering {
        o.0.total_cmp(&self.0).then(o.1.cmp(&self.1))
    }
}

impl Registration {
    /// Builds the projected, sampled vessel map. Errors: [`PerceptionError::NoAnatomy`] (no branch
    /// with centreline points, or non-finite points), [`PerceptionError::TargetOutOfRange`].
    pub fn new(
        anatomy: &Anatomy,
        camera: CameraModel,
        target: usize,
        cfg: RegistrationConfig,
    ) -> Result<Self, PerceptionError> {
        cfg.validate()?;
        if anatomy.branches.iter().all(|b| b.points_mm.is_empty()) {
            return Err(PerceptionError::NoAnatomy(format!(
                "anatomy {:?} has no centreline points",
                anatomy.name
            )));
        }
        for b in &anatomy.branches {
            if b.points_mm.iter().any(|p| !p.iter().all(|c| c.is_finite()))
                || b.radii_mm.len() != b.points_mm.len()
            {
                return Err(PerceptionError::NoAnatomy(format!(
                    "branch {:?} has non-finite points or a radius count that differs from its points",
                    b.name
                )));
            }
        }
        let path = anatomy
            .target_path(target)
            .ok_or(PerceptionError::TargetOutOfRange {
                index: target,
                count: anatomy.targets.len(),
            })?;
        let mut samples = Vec::new();
        let mut first_of = Vec::with_capacity(anatomy.branches.len());
        for (bi, b) in anatomy.branches.iter().enumerate() {
            first_of.push(samples.len());
            let len = b.length_mm();
            let n = ((len / cfg.sample_spacing_mm).ceil() as usize).max(1);
            for k in 0..=n {
                let arc = len * k as f64 / n as f64;
                let (p, r) = b.at_arc(arc);
                samples.push(Sample {
                    branch: bi,
                    arc_mm: arc,
                    p_mm: p,
                    px: camera.world_to_pixel(&p),
                    radius_mm: r,
                    from_insertion_mm: f64::INFINITY,
                });
            }
        }
        first_of.push(samples.len());
        let mut adj = vec![Vec::new(); samples.len()];
        // `first_of` holds each branch's first sample and, last, `samples.len()`.
        let mut link = |a: usize, b: usize, samples: &[Sample]| {
            if let (Some(sa), Some(sb)) = (samples.get(a), samples.get(b)) {
                let d = (sa.p_mm - sb.p_mm).norm();
                if let Some(v) = adj.get_mut(a) {
                    v.push((b as u32, d));
                }
                if let Some(v) = adj.get_mut(b) {
                    v.push((a as u32, d));
                }
            }
        };
        let spans = first_of.iter().zip(first_of.iter().skip(1));
        for (branch, (&lo, &hi)) in anatomy.branches.iter().zip(spans) {
            for k in lo..hi.saturating_sub(1) {
                link(k, k + 1, &samples);
            }
            if let Some(att) = &branch.attach
                && att.parent < anatomy.branches.len()
                && lo < hi
                && let (Some(&ps), Some(&pe)) =
                    (first_of.get(att.parent), first_of.get(att.parent + 1))
            {
                let nearest = samples.get(ps..pe).and_then(|parent| {
                    parent
                        .iter()
                        .enumerate()
                        .min_by(|(_, a), (_, b)| {
                            (a.arc_mm - att.arc_mm)
                                .abs()
                                .total_cmp(&(b.arc_mm - att.arc_mm).abs())
                        })
                        .map(|(i, _)| ps + i)
                });
                if let Some(j) = nearest {
                    link(lo, j, &samples);
                }
            }
        }
        let mut reg = Self {
            anatomy: anatomy.clone(),
            camera,
            path,
            cfg,
            dist: vec![f64::INFINITY; samples.len()],
            samples,
            adj,
            state: None,
            roll: RollFilter::new(),
            touched: Vec::new(),
        };
        // Distance along the tree from the insertion (nearest sample of the root).
        let root_end = first_of.get(1).copied().unwrap_or(reg.samples.len());
        let ins = anatomy.insertion_mm;
        let start = reg
            .samples
            .get(..root_end.max(1).min(reg.samples.len()))
            .unwrap_or_default()
            .iter()
            .enumerate()
            .min_by(|(_, a), (_, b)| (a.p_mm - ins).norm().total_cmp(&(b.p_mm - ins).norm()))
            .map_or(0, |(k, _)| k);
        reg.dijkstra(start, f64::INFINITY);
        for (s, &d) in reg.samples.iter_mut().zip(&reg.dist) {
            s.from_insertion_mm = d;
        }
        reg.clear_dist();
        Ok(reg)
    }

    /// The camera model.
    pub fn camera(&self) -> &CameraModel {
        &self.camera
    }

    /// The target path.
    pub fn path(&self) -> &TargetPath {
        &self.path
    }

    /// The anatomy.
    pub fn anatomy(&self) -> &Anatomy {
        &self.anatomy
    }

    /// Forgets the topology track.
    pub fn reset(&mut self) {
        self.state = None;
        self.roll.reset();
    }

    /// The projected lumen (dilated by the config's margins) and the projected insertion point,
    /// for [`crate::Pipeline::set_prior`].
    pub fn vessel_prior(&self) -> VesselPrior {
        let (w, h) = (self.camera.width_px, self.camera.height_px);
        let mut mask = vec![0u8; w * h];
        let mm = self.camera.mm_per_px;
        for s in &self.samples {
            let r = (s.radius_mm + self.cfg.prior_margin_mm) / mm + self.cfg.prior_margin_px;
            let (cx, cy) = (s.px[0], s.px[1]);
            let x0 = (cx - r).floor().max(0.0) as usize;
            let y0 = (cy - r).floor().max(0.0) as usize;
            let x1 = ((cx + r).ceil().max(0.0) as usize).min(w);
            let y1 = ((cy + r).ceil().max(0.0) as usize).min(h);
            for y in y0..y1 {
                let dy = y as f64 + 0.5 - cy;
                for x in x0..x1 {
                    let dx = x as f64 + 0.5 - cx;
                    if dx * dx + dy * dy <= r * r
                        && let Some(m) = mask.get_mut(y * w + x)
                    {
                        *m = 1;
                    }
                }
            }
        }
        VesselPrior {
            width: w,
            height: h,
            mask,
            entry_px: Some(self.camera.world_to_pixel(&self.anatomy.insertion_mm)),
        }
    }

    fn clear_dist(&mut self) {
        for &k in &self.touched {
            if let Some(d) = self.dist.get_mut(k as usize) {
                *d = f64::INFINITY;
            }
        }
        self.touched.clear();
    }

    /// Bounded Dijkstra from `start`; reached samples are in `touched` with `dist`.
    fn dijkstra(&mut self, start: usize, limit_mm: f64) {
        self.clear_dist();
        let mut heap = BinaryHeap::new();
        let Some(d0) = self.dist.get_mut(start) else {
            return;
        };
        *d0 = 0.0;
        self.touched.push(start as u32);
        heap.push(Node(0.0, start as u32));
        while let Some(Node(d, k)) = heap.pop() {
            // Every pushed node is a sample: `dist` and `adj` have one entry per sample.
            let (Some(&dk), Some(adj)) = (self.dist.get(k as usize), self.adj.get(k as usize))
            else {
                continue;
            };
            if d > dk {
                continue;
            }
            for &(j, l) in adj {
                let Some(dj) = self.dist.get_mut(j as usize) else {
                    continue;
                };
                let nd = d + l;
                if nd <= limit_mm && nd < *dj {
                    if dj.is_infinite() {
                        self.touched.push(j);
                    }
                    *dj = nd;
                    heap.push(Node(nd, j));
                }
            }
        }
    }

    /// The tip state before any measurement: on the target path at the inserted length.
    fn predicted(&self, robot: &RobotState) -> (usize, Lifted) {
        let (p, _, tan) = self.path.at_arc(robot.inserted_mm);
        let k = self.nearest_sample_3d(&p);
        let bend = any_perpendicular(&tan, &self.camera.view_dir());
        let (progress, deviation) = self.path.project(&p, None);
        // `k` is a sample (the map has at least one: `new` refuses an anatomy without points).
        let (branch, arc_mm) = self
            .samples
            .get(k)
            .map_or((0, 0.0), |s| (s.branch, s.arc_mm));
        (
            k,
            Lifted {
                tip: TipState {
                    tip_mm: p,
                    tip_dir: tan,
                    bend_dir: bend,
                    inserted_mm: robot.inserted_mm,
                    last_action: robot.last_action,
                },
                branch,
                arc_mm,
                progress_mm: progress,
                deviation_mm: deviation,
                residual_mm: 0.0,
                confidence: 0.0,
                measured: false,
                bend_observed: false,
            },
        )
    }

    fn nearest_sample_3d(&self, p: &Vector3<f64>) -> usize {
        self.samples
            .iter()
            .enumerate()
            .min_by(|(_, a), (_, b)| {
                (a.p_mm - p)
                    .norm_squared()
                    .total_cmp(&(b.p_mm - p).norm_squared())
            })
            .map_or(0, |(k, _)| k)
    }

    /// Lifts a detection to a tip state on the vessel map, tracking the branch. Errors:
    /// [`PerceptionError::FrameSizeMismatch`] when the detection's frame differs from the camera's
    /// image, [`PerceptionError::NonFiniteRobotState`].
    ///
    /// A detection without a tip (confidence 0) returns the last state (or, before any, the
    /// insertion-length prediction) with `measured = false` and confidence 0, updated with the
    /// robot's inserted length, last action and rotation.
    pub fn lift(&mut self, det: &Detection, robot: &RobotState) -> Result<Lifted, PerceptionError> {
        if det.width != self.camera.width_px || det.height != self.camera.height_px {
            return Err(PerceptionError::FrameSizeMismatch {
                got_width: det.width,
                got_height: det.height,
                view_width: self.camera.width_px,
                view_height: self.camera.height_px,
            });
        }
        robot.check()?;
        let prev = self.state;
        let d_rot_rad = prev.map_or(0.0, |s| (robot.rotation_deg - s.rotation_deg).to_radians());
        // The roll filter moves with the robot's rotation, and spreads (the tip lags and whips).
        let spread = (self.cfg.roll_noise_deg
            + self.cfg.roll_noise_per_rotation * d_rot_rad.to_degrees().abs())
        .to_radians();
        self.roll.predict(d_rot_rad, spread);
        let tip2 = match det.tip {
            Some(t) if det.confidence > 0.0 => t,
            _ => {
                let (k, mut l) = match prev {
                    Some(s) => (s.sample, s.lifted),
                    None => self.predicted(robot),
                };
                l.tip.inserted_mm = robot.inserted_mm;
                l.tip.last_action = robot.last_action;
                l.tip.bend_dir = rotate_about(&l.tip.bend_dir, &l.tip.tip_dir, d_rot_rad);
                l.confidence = 0.0;
                l.measured = false;
                l.bend_observed = false;
                self.state = Some(LiftState {
                    sample: k,
                    inserted_mm: robot.inserted_mm,
                    rotation_deg: robot.rotation_deg,
                    lifted: l,
                });
                return Ok(l);
            }
        };
        // Candidates: along the tree near the last estimate, or within the inserted length. Cost:
        // distance to the projected centreline over the projected lumen radius, plus the misalignment
        // of the imaged tip direction with the projected centreline (at a take-off on the outer wall
        // of a bend, the wire lies along the parent, not across into the child's ostium).
        let q = tip2.tip_px;
        let mm = self.camera.mm_per_px;
        let dir = tip2.dir_px;
        // Distance from the 2D tip to a sample over its projected lumen radius.
        let dist_term = |sk: &Sample| -> f64 {
            let d = ((sk.px[0] - q[0]).powi(2) + (sk.px[1] - q[1]).powi(2)).sqrt();
            d / (sk.radius_mm / mm).max(1.0)
        };
        let cost = |reg: &Self, k: usize| -> (f64, f64) {
            // Candidates are samples; a non-sample costs infinitely much.
            let Some(sk) = reg.samples.get(k) else {
                return (f64::INFINITY, f64::INFINITY);
            };
            let dr = dist_term(sk);
            let (tan, t3_px) = reg
                .adj
                .get(k)
                .and_then(|a| a.first())
                .and_then(|&(j, _)| reg.samples.get(j as usize))
                .map(|o| {
                    (
                        [o.px[0] - sk.px[0], o.px[1] - sk.px[1]],
                        (o.p_mm - sk.p_mm).norm() / mm,
                    )
                })
                .unwrap_or(([0.0, 0.0], 0.0));
            let tn = (tan[0] * tan[0] + tan[1] * tan[1]).sqrt();
            // A vessel seen end-on (its projected tangent under 30% of its length) cannot show the
            // wire's imaged direction: the image does not confirm it (with the depth term below,
            // such a vessel's samples at a take-off would otherwise match any depth for free).
            let mis = if t3_px > 1e-9 && tn < END_ON_FRACTION * t3_px {
                1.0
            } else if tn > 1e-9 {
                1.0 - ((tan[0] * dir[0] + tan[1] * dir[1]) / tn).abs()
            } else {
                0.0
            };
            (dr + mis, dr)
        };
        // Without a track, the inserted length also speaks: the tip lies no farther along the tree
        // than the inserted length (plus the slack), and rarely much nearer (the wire's slack in the
        // lumen); a candidate far short of it pays for the difference.
        let ins = robot.inserted_mm.max(0.0);
        let global = |reg: &Self| {
            let lim = ins + reg.cfg.search_slack_mm;
            let short = |s: &Sample| {
                ((ins - s.from_insertion_mm - reg.cfg.search_slack_mm).max(0.0)) / SHORT_SCALE_MM
            };
            // The first sample of least cost. The distance term alone (the misalignment is >= 0,
            // and rounding is monotonic) bounds a sample's cost from below: one whose bound exceeds
            // the best so far cannot replace it, and its full cost is not computed.
            let mut best: Option<(usize, f64)> = None;
            for (k, sk) in reg.samples.iter().enumerate() {
                if sk.from_insertion_mm > lim {
                    continue;
                }
                let sh = short(sk);
                // (A margin for the misalignment's rounding just below 0.)
                if best.is_some_and(|(_, b)| dist_term(sk) + sh > b + 1e-9) {
                    continue;
                }
                let c = cost(reg, k).0 + sh;
                if best.is_none_or(|(_, b)| b.total_cmp(&c) == Ordering::Greater) {
                    best = Some((k, c));
                }
            }
            best.map(|(k, _)| k)
        };
        let best = match prev {
            Some(s) => {
                let win = (robot.inserted_mm - s.inserted_mm).abs() + self.cfg.search_slack_mm;
                self.dijkstra(s.sample, win);
                let view = self.camera.view_dir();
                let z_last = s.lifted.tip.tip_mm.dot(&view);
                let wz = self.cfg.depth_continuity_weight;
                let tracked_cost = |reg: &Self, k: usize| -> f64 {
                    let c = cost(reg, k).0;
                    match reg.samples.get(k) {
                        Some(sk) if wz > 0.0 => {
                            c + wz * (sk.p_mm.dot(&view) - z_last).abs() / sk.radius_mm.max(0.5)
                        }
                        _ => c,
                    }
                };
                let b = self
                    .touched
                    .iter()
                    .map(|&k| k as usize)
                    .min_by(|&a, &b| tracked_cost(self, a).total_cmp(&tracked_cost(self, b)));
                self.clear_dist();
                // The image contradicts the track (the tip is well outside every reachable lumen):
                // re-acquire over the whole map within the inserted length.
                match b {
                    Some(k) if cost(self, k).1 <= 1.5 => Some(k),
                    _ => global(self),
                }
            }
            None => global(self),
        };
        let Some((k, sk)) = best.and_then(|k| self.samples.get(k).map(|&s| (k, s))) else {
            // No sample reachable (cannot happen with a connected map; keep the last state).
            let (k, l) = match prev {
                Some(s) => (s.sample, s.lifted),
                None => self.predicted(robot),
            };
            self.state = Some(LiftState {
                sample: k,
                inserted_mm: robot.inserted_mm,
                rotation_deg: robot.rotation_deg,
                lifted: l,
            });
            return Ok(Lifted {
                confidence: 0.0,
                measured: false,
                ..l
            });
        };
        // Refine on the projected segments adjacent to the sample (same branch only, for the arc).
        let d2 = |a: [f64; 2]| (a[0] - q[0]).powi(2) + (a[1] - q[1]).powi(2);
        let mut p3 = sk.p_mm;
        let mut r_mm = sk.radius_mm;
        let mut arc = sk.arc_mm;
        let mut foot = sk.px;
        let mut tangent = Vector3::zeros();
        let mut best_d2 = d2(sk.px);
        for &(j, _) in self.adj.get(k).map_or(&[][..], Vec::as_slice) {
            let Some(&sj) = self.samples.get(j as usize) else {
                continue;
            };
            let (a, b) = (sk.px, sj.px);
            let ab = [b[0] - a[0], b[1] - a[1]];
            let l2 = ab[0] * ab[0] + ab[1] * ab[1];
            let t = if l2 > 1e-12 {
                (((q[0] - a[0]) * ab[0] + (q[1] - a[1]) * ab[1]) / l2).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let f = [a[0] + ab[0] * t, a[1] + ab[1] * t];
            let dd = d2(f);
            let seg = sj.p_mm - sk.p_mm;
            let along = if sj.branch == sk.branch && sj.arc_mm < sk.arc_mm {
                -seg
            } else {
                seg
            };
            if tangent.norm_squared() == 0.0 {
                tangent = along;
            }
            if dd < best_d2 {
                best_d2 = dd;
                foot = f;
                p3 = sk.p_mm + seg * t;
                r_mm = sk.radius_mm + (sj.radius_mm - sk.radius_mm) * t;
                if sj.branch == sk.branch {
                    arc = sk.arc_mm + (sj.arc_mm - sk.arc_mm) * t;
                }
                tangent = along;
            }
        }
        let cam = self.camera.clone();
        let view = cam.view_dir();
        let resid_px = [q[0] - foot[0], q[1] - foot[1]];
        let mut resid = cam.image_vec_to_world(resid_px);
        let residual_mm = resid.norm();
        if residual_mm > r_mm && residual_mm > 0.0 {
            resid *= r_mm / residual_mm;
        }
        // The tip across the lumen and its direction: a roll filter over the tip's position round
        // the vessel axis (see `lift_model`).
        let dir_img = cam.image_vec_to_world(tip2.dir_px) / cam.mm_per_px;
        let measured_resid = cam.image_vec_to_world(resid_px);
        let bend_img = tip2
            .bend_px
            .map(|b| cam.image_vec_to_world(b) / cam.mm_per_px)
            .and_then(|b| b.try_normalize(1e-9));
        let (tip_mm, tip_dir, bend_dir, bend_observed) =
            match (tangent.try_normalize(1e-12), dir_img.try_normalize(1e-12)) {
                (Some(s_dist), Some(u_w)) => {
                    let m = self.lift_model(&s_dist, &u_w, &p3, r_mm, &measured_resid, bend_img);
                    // In the image plane the tip is where it was imaged; across it, the model's depth.
                    let depth = (m.0 - cam.origin_mm_world).dot(&view);
                    let tip = cam.pixel_to_world_plane(q) + view * depth;
                    (tip, m.1, m.2, bend_img.is_some())
                }
                _ => {
                    let tip_dir = dir_img.try_normalize(1e-12).unwrap_or(view);
                    let bend = any_perpendicular(&tip_dir, &view);
                    (p3 + resid, tip_dir, bend, false)
                }
            };
        let hint = prev.map(|s| (s.lifted.progress_mm, 12.0));
        let (progress_mm, deviation_mm) = self.path.project(&tip_mm, hint);
        // Outside the projected lumen: the lift is doubtful.
        let r_img = r_mm + 2.0 * cam.mm_per_px;
        let lumen_term = if residual_mm <= r_img {
            1.0
        } else {
            (2.0 - residual_mm / r_img).clamp(0.0, 1.0)
        };
        // Wire unaccounted for: the robot has inserted much more than the tip's distance along the
        // tree. Either slack (buckling, a loop) or a tip folded back and hidden on the shaft, where the
        // tip found is the fold: not trusted.
        let shortfall = robot.inserted_mm - sk.from_insertion_mm;
        let slack_term = if shortfall > self.cfg.max_slack_mm {
            0.3
        } else {
            1.0
        };
        let lifted = Lifted {
            tip: TipState {
                tip_mm,
                tip_dir,
                bend_dir,
                inserted_mm: robot.inserted_mm,
                last_action: robot.last_action,
            },
            branch: sk.branch,
            arc_mm: arc,
            progress_mm,
            deviation_mm,
            residual_mm,
            confidence: (det.confidence * lumen_term * slack_term).clamp(0.0, 1.0),
            measured: true,
            bend_observed,
        };
        self.state = Some(LiftState {
            sample: k,
            inserted_mm: robot.inserted_mm,
            rotation_deg: robot.rotation_deg,
            lifted,
        });
        Ok(lifted)
    }

    /// The tip's place across the lumen, its direction and its bend, from the roll filter.
    ///
    /// A pre-shaped tip rests on the wall on the side it bends toward, its direction turned from the
    /// vessel axis toward that side. With `s` the distal axis at the foot of the tip, `n1 = s x view`
    /// (in the image plane) and `n2 = s x n1` (mostly along the view), a roll `a` puts the tip at
    /// `c + f R (cos a n1 + sin a n2)` with direction `cos b s + sin b (cos a n1 + sin a n2)`
    /// (`f` = `wall_offset_fraction`, `b` = `tip_angle_deg`). The image measures the in-plane
    /// offset from the projected centreline, the in-plane tip direction and, when the distal wire
    /// visibly turns, the side of its bend: these fix `cos a` (the side in the image) and leave the
    /// sign of the depth; the robot's rotation (the filter's motion) tells the two apart, as the
    /// in-plane offset grows or shrinks under a known turn. Returns the model's 3D tip (its depth is
    /// used), the tip direction (in-plane direction from the image, elevation from the model) and
    /// the bend direction (perpendicular to the tip direction).
    fn lift_model(
        &mut self,
        s_dist: &Vector3<f64>,
        u_w: &Vector3<f64>,
        centre: &Vector3<f64>,
        r_mm: f64,
        resid: &Vector3<f64>,
        bend_img: Option<Vector3<f64>>,
    ) -> (Vector3<f64>, Vector3<f64>, Vector3<f64>) {
        let view = self.camera.view_dir();
        let s = *s_dist;
        let n1 = s
            .cross(&view)
            .try_normalize(1e-9)
            .unwrap_or_else(|| any_perpendicular(&s, &view));
        let n2 = s.cross(&n1);
        // The roll is measured from `n1`; where the axis turns (along the tree, or into another
        // branch), the last frame's `n1` carried over by the smallest rotation that takes the last
        // axis onto this one, as the wire carries its own frame, gives the roll's offset.
        if let Some(sp) = self.roll.axis {
            let n1p = sp
                .cross(&view)
                .try_normalize(1e-9)
                .unwrap_or_else(|| any_perpendicular(&sp, &view));
            let carried = transport(&n1p, &sp, &s);
            let delta = carried.dot(&n2).atan2(carried.dot(&n1));
            if delta.is_finite() {
                self.roll.turn(delta);
            }
        }
        self.roll.axis = Some(s);
        let rho = r_mm * self.cfg.wall_offset_fraction;
        let b_tip = self.cfg.tip_angle_rad(r_mm);
        // The tip points along the axis or back along it (a folded wire): the side the image shows.
        let s_in = s - view * s.dot(&view);
        let sgn = if s_in.dot(u_w) >= 0.0 { 1.0 } else { -1.0 };
        let sig_o = self.cfg.roll_offset_sigma * r_mm + 1.5 * self.camera.mm_per_px;
        let sig_d = self.cfg.roll_direction_sigma_deg.to_radians();
        // The imaged direction: mostly the model's tip angle, but the wall can straighten the tip
        // (after a sharp turn it lies along the axis), so a share of the likelihood lets any angle
        // from none up to the model's fit.
        let tip_at = |b: &Vector3<f64>, beta: f64| s * (sgn * beta.cos()) + b * beta.sin();
        let misfit = |b: &Vector3<f64>, beta: f64| -> f64 {
            let t = tip_at(b, beta);
            let pt = t - view * t.dot(&view);
            match pt.try_normalize(1e-9) {
                Some(p) if pt.norm() > 0.2 => p.dot(u_w).clamp(-1.0, 1.0).acos(),
                _ => f64::NAN,
            }
        };
        let best_beta = |b: &Vector3<f64>| -> (f64, f64) {
            let mut best = (f64::INFINITY, b_tip);
            for k in 0..=DIR_STEPS {
                let beta = b_tip * k as f64 / DIR_STEPS as f64;
                let e = misfit(b, beta);
                if e < best.0 {
                    best = (e, beta);
                }
            }
            best
        };
        let side_cost = self.cfg.roll_bend_side_cost;
        let like = |a: f64| {
            let (sa, ca) = a.sin_cos();
            let b = n1 * ca + n2 * sa;
            let o = b * rho;
            let po = o - view * o.dot(&view);
            let eo = (po - resid).norm() / sig_o;
            let em = misfit(&b, b_tip);
            let dir_like = if em.is_finite() {
                let ei = best_beta(&b).0;
                (1.0 - STRAIGHT_SHARE) * (-0.5 * (em / sig_d).powi(2)).exp()
                    + STRAIGHT_SHARE * (-0.5 * (ei / sig_d).powi(2)).exp()
            } else {
                1.0
            };
            let eb = match bend_img {
                Some(bi) if b.dot(&bi) < 0.0 => side_cost,
                _ => 0.0,
            };
            (-0.5 * eo * eo - eb).exp() * dir_like
        };
        self.roll.update(like);
        let a = self.roll.estimate();
        let (sa, ca) = a.sin_cos();
        let b = n1 * ca + n2 * sa;
        let tip = centre + b * rho;
        // The tip angle: the model's, unless the image fits a straightened tip far better.
        let em = misfit(&b, b_tip);
        let (ei, bi) = best_beta(&b);
        let beta = if em.is_finite() && ei.is_finite() && em > 2.0 * sig_d && ei < 0.5 * em {
            bi
        } else {
            b_tip
        };
        let t_model = tip_at(&b, beta);
        let z = t_model.dot(&view).clamp(-1.0, 1.0);
        let u_in = (u_w - view * u_w.dot(&view))
            .try_normalize(1e-9)
            .unwrap_or(*u_w);
        let tip_dir = (u_in * (1.0 - z * z).max(0.0).sqrt() + view * z)
            .try_normalize(1e-9)
            .unwrap_or(t_model);
        let bend = (b - tip_dir * tip_dir.dot(&b))
            .try_normalize(1e-9)
            .unwrap_or_else(|| any_perpendicular(&tip_dir, &view));
        (tip, tip_dir, bend)
    }

    /// The policy observation of a lifted state (`features_at` with its path projection) in the
    /// observation mode `mode` the policy was trained on.
    pub fn observation(&self, lifted: &Lifted, mode: ObsMode) -> Observation {
        features_at(
            &lifted.tip,
            &self.anatomy,
            &self.path,
            lifted.progress_mm,
            lifted.deviation_mm,
            mode,
        )
    }

    /// The policy observation of any tip state on this map (its path projection computed here,
    /// near `progress_hint_mm` when given): what a policy would see if the estimate were `tip`.
    /// Diagnostics use it to swap parts of an estimate (the depth, the direction) one at a time.
    /// The directions are normalised and the bend made perpendicular to the tip direction. A
    /// non-finite value, a zero-length direction or a bend along the tip direction is
    /// [`PerceptionError::InvalidTipState`].
    pub fn observation_for(
        &self,
        tip: &TipState,
        progress_hint_mm: Option<f64>,
        mode: ObsMode,
    ) -> Result<Observation, PerceptionError> {
        let bad = |field: &'static str, reason: &'static str| {
            Err(PerceptionError::InvalidTipState { field, reason })
        };
        let finite = |v: &Vector3<f64>| v.iter().all(|x| x.is_finite());
        for (field, v, unit) in [
            ("tip_mm", &tip.tip_mm, false),
            ("tip_dir", &tip.tip_dir, true),
            ("bend_dir", &tip.bend_dir, true),
        ] {
            if !finite(v) {
                return bad(field, "is not finite");
            }
            if unit && v.norm() < 1e-9 {
                return bad(field, "has zero length");
            }
        }
        if !tip.inserted_mm.is_finite() {
            return bad("inserted_mm", "is not finite");
        }
        if tip.last_action.iter().any(|x| !x.is_finite()) {
            return bad("last_action", "is not finite");
        }
        if progress_hint_mm.is_some_and(|h| !h.is_finite()) {
            return bad("progress_hint_mm", "is not finite");
        }
        // Unit directions, the bend perpendicular to the tip direction (as an estimate has them).
        let tip_dir = tip.tip_dir.normalize();
        let Some(bend_dir) =
            (tip.bend_dir - tip_dir * tip_dir.dot(&tip.bend_dir)).try_normalize(1e-9)
        else {
            return bad("bend_dir", "is parallel to tip_dir");
        };
        let tip = TipState {
            tip_dir,
            bend_dir,
            ..*tip
        };
        let (progress_mm, deviation_mm) = self
            .path
            .project(&tip.tip_mm, progress_hint_mm.map(|h| (h, 12.0)));
        Ok(features_at(
            &tip,
            &self.anatomy,
            &self.path,
            progress_mm,
            deviation_mm,
            mode,
        ))
    }
}

/// A unit vector perpendicular to `dir`, in the image plane when possible.
fn any_perpendicular(dir: &Vector3<f64>, view: &Vector3<f64>) -> Vector3<f64> {
    let c = dir.cross(view);
    c.try_normalize(1e-9).unwrap_or_else(|| {
        let a = if dir.x.abs() < 0.9 {
            Vector3::x()
        } else {
            Vector3::y()
        };
        (a - dir * dir.dot(&a))
            .try_normalize(1e-9)
            .unwrap_or_else(Vector3::y)
    })
}

/// Rodrigues rotation of `v` about the unit axis `k` by `angle` rad (right-hand rule).
fn rotate_about(v: &Vector3<f64>, k: &Vector3<f64>, angle: f64) -> Vector3<f64> {
    if angle == 0.0 {
        return *v;
    }
    let Some(k) = k.try_normalize(1e-12) else {
        return *v;
    };
    let (s, c) = angle.sin_cos();
    v * c + k.cross(v) * s + k * (k.dot(v) * (1.0 - c))
}

/// Tip angles tried between none and the model's when fitting a straightened tip.
const DIR_STEPS: usize = 8;
/// Share of the direction likelihood that lets the tip be straightened by the wall.
const STRAIGHT_SHARE: f64 = 0.3;

/// Bins of the roll filter (5 degrees each).
const ROLL_BINS: usize = 72;
/// Share of the roll filter's mass spread uniformly each frame (recovers from a lost roll: whip).
const ROLL_MIX: f64 = 0.01;

/// A histogram filter over the tip's roll round the vessel axis, in [0, 2 pi).
#[derive(Debug, Clone)]
struct RollFilter {
    p: Vec<f64>,
    scratch: Vec<f64>,
    /// The vessel axis of the last update (the roll's reference).
    axis: Option<Vector3<f64>>,
}

fn wrap_pi(a: f64) -> f64 {
    let t = std::f64::consts::TAU;
    let r = a.rem_euclid(t);
    if r >= std::f64::consts::PI { r - t } else { r }
}

impl RollFilter {
    fn new() -> Self {
        Self {
            p: vec![1.0 / ROLL_BINS as f64; ROLL_BINS],
            scratch: vec![0.0; ROLL_BINS],
            axis: None,
        }
    }

    fn angle(k: usize) -> f64 {
        std::f64::consts::TAU * k as f64 / ROLL_BINS as f64
    }

    fn reset(&mut self) {
        self.p.fill(1.0 / ROLL_BINS as f64);
        self.axis = None;
    }

    /// Turns the distribution by `delta` rad (linear interpolation between bins, no spread).
    fn turn(&mut self, delta: f64) {
        let h = std::f64::consts::TAU / ROLL_BINS as f64;
        let x = delta.rem_euclid(std::f64::consts::TAU) / h;
        let whole = x.floor();
        let frac = x - whole;
        let j = whole as usize % ROLL_BINS;
        // `p` has ROLL_BINS entries, so the wrapped indices are in range.
        let at = |p: &[f64], i: usize| p.get(i % ROLL_BINS).copied().unwrap_or(0.0);
        for (k, out) in self.scratch.iter_mut().enumerate() {
            let a = at(&self.p, k + 2 * ROLL_BINS - j);
            let b = at(&self.p, k + 2 * ROLL_BINS - j - 1);
            *out = a * (1.0 - frac) + b * frac;
        }
        std::mem::swap(&mut self.p, &mut self.scratch);
    }

    /// Turns the distribution by `shift` rad and spreads it by a wrapped Gaussian of `sigma` rad.
    fn predict(&mut self, shift: f64, sigma: f64) {
        let h = std::f64::consts::TAU / ROLL_BINS as f64;
        let sigma = sigma.max(0.5 * h);
        let kernel: Vec<f64> = (0..ROLL_BINS)
            .map(|j| {
                let d = wrap_pi(j as f64 * h - shift) / sigma;
                (-0.5 * d * d).exp()
            })
            .collect();
        for (k, out) in self.scratch.iter_mut().enumerate() {
            let mut acc = 0.0;
            for (j, w) in kernel.iter().enumerate() {
                // `p` has ROLL_BINS entries, so the wrapped index is in range.
                acc += self
                    .p
                    .get((k + ROLL_BINS - j) % ROLL_BINS)
                    .copied()
                    .unwrap_or(0.0)
                    * w;
            }
            *out = acc;
        }
        std::mem::swap(&mut self.p, &mut self.scratch);
        self.normalise();
    }

    fn normalise(&mut self) {
        let sum: f64 = self.p.iter().sum();
        if !(sum.is_finite() && sum > 1e-300) {
            self.p.fill(1.0 / ROLL_BINS as f64);
            return;
        }
        let u = ROLL_MIX / ROLL_BINS as f64;
        for v in &mut self.p {
            *v = *v / sum * (1.0 - ROLL_MIX) + u;
        }
    }

    fn update(&mut self, like: impl Fn(f64) -> f64) {
        for (k, p) in self.p.iter_mut().enumerate() {
            *p *= like(Self::angle(k)).max(1e-12);
        }
        self.normalise();
    }

    /// The circular mean of the mode's half of the circle.
    fn estimate(&self) -> f64 {
        let kmax = self
            .p
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1))
            .map_or(0, |(k, _)| k);
        let am = Self::angle(kmax);
        let (mut sx, mut sy) = (0.0, 0.0);
        for (k, &pk) in self.p.iter().enumerate() {
            let a = Self::angle(k);
            if wrap_pi(a - am).abs() <= std::f64::consts::FRAC_PI_2 {
                sx += pk * a.cos();
                sy += pk * a.sin();
            }
        }
        if sx * sx + sy * sy > 1e-24 {
            sy.atan2(sx)
        } else {
            am
        }
    }
}

/// `v` carried from the unit direction `a` to the unit direction `b` by the smallest rotation
/// (parallel transport along one step).
fn transport(v: &Vector3<f64>, a: &Vector3<f64>, b: &Vector3<f64>) -> Vector3<f64> {
    let axis = a.cross(b);
    let s = axis.norm();
    let c = a.dot(b);
    if s < 1e-12 {
        return if c >= 0.0 { *v } else { -v };
    }
    rotate_about(v, &(axis / s), s.atan2(c))
}
