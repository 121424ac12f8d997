//! Episodes: `Env::reset(seed)` / `Env::step(action)` with a ∈ [-1, 1]² (translation, rotation).

use crate::anatomy::{Anatomy, AnatomyKind, Difficulty, TargetPath};
use crate::config::{EpisodeConfig, SimConfig};
use crate::features::{self, Observation, TipState};
use crate::lumen::Lumen;
use crate::rng::SplitMix64;
use crate::wire::{self, WireModel};
use crate::{EndReason, SimError, StepInfo};
use nalgebra::Vector3;
use std::sync::Arc;

/// Which target an episode navigates to.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum TargetChoice {
    /// A fixed target index.
    Index(usize),
    /// A target drawn uniformly per episode from the seed.
    Random,
}

/// Where episodes take place.
#[derive(Debug, Clone)]
pub enum Scenario {
    /// One anatomy for every episode.
    Fixed {
        /// The anatomy.
        anatomy: Arc<Anatomy>,
        /// The target.
        target: TargetChoice,
    },
    /// A randomised anatomy of one of `kinds` per episode (drawn from the seed).
    Randomized {
        /// Kinds to draw from.
        kinds: Vec<AnatomyKind>,
        /// The target within the drawn anatomy.
        target: TargetChoice,
        /// The generators' difficulty tier.
        difficulty: Difficulty,
    },
}

impl Scenario {
    /// A fixed scenario from an anatomy.
    pub fn fixed(anatomy: Anatomy, target: TargetChoice) -> Self {
        Self::Fixed {
            anatomy: Arc::new(anatomy),
            target,
        }
    }
}

/// The world an episode runs in: anatomy, lumen and target path (shared, immutable).
#[derive(Debug, Clone)]
pub struct World {
    /// The vessel tree.
    pub anatomy: Arc<Anatomy>,
    /// Lumen queries.
    pub lumen: Arc<Lumen>,
    /// Path to the target.
    pub path: Arc<TargetPath>,
}

impl World {
    /// Builds the world for an anatomy and target index.
    pub fn new(anatomy: Arc<Anatomy>, target: usize) -> Result<Self, SimError> {
        let lumen = Arc::new(Lumen::new(&anatomy));
        let path = anatomy.target_path(target).ok_or_else(|| {
            SimError::InvalidConfig(format!(
                "target index {target} out of range ({} targets)",
                anatomy.targets.len()
            ))
        })?;
        Ok(Self {
            anatomy,
            lumen,
            path: Arc::new(path),
        })
    }

    /// Index of the target.
    pub fn target(&self) -> usize {
        self.path.target
    }
}

/// The dynamic state of an environment (what a snapshot holds).
#[derive(Clone)]
struct State {
    world: World,
    wire: Box<dyn WireModel>,
    info: StepInfo,
    tip_history: [Vector3<f64>; 3],
    tip_history_len: usize,
    last_action: [f64; 2],
    episode_seed: u64,
    unsafe_force_n: f64,
    limits: crate::config::EpisodeLimits,
}

/// A snapshot of an environment; restoring it and stepping equals an uninterrupted run.
#[derive(Clone)]
pub struct Snapshot(State);

/// One guidewire navigation environment.
pub struct Env {
    cfg: SimConfig,
    scenario: Scenario,
    /// Worlds built for fixed scenarios, by target index (built on first use).
    fixed_worlds: Vec<Option<World>>,
    state: Option<State>,
}

impl Env {
    /// New environment; call [`Env::reset`] before stepping.
    pub fn new(cfg: SimConfig, scenario: Scenario) -> Result<Self, SimError> {
        cfg.validate()?;
        if let Scenario::Fixed { anatomy, target } = &scenario {
            anatomy.validate()?;
            if let TargetChoice::Index(i) = target
                && *i >= anatomy.targets.len()
            {
                return Err(SimError::InvalidConfig(format!(
                    "target index {i} out of range: anatomy {:?} has {} targets",
                    anatomy.name,
                    anatomy.targets.len()
                )));
            }
        }
        if let Scenario::Randomized { kinds, .. } = &scenario
            && kinds.is_empty()
        {
            return Err(SimError::InvalidConfig(
                "randomized scenario needs at least one anatomy kind".into(),
            ));
        }
        let n = match &scenario {
            Scenario::Fixed { anatomy, .. } => anatomy.targets.len(),
            Scenario::Randomized { .. } => 0,
        };
        Ok(Self {
            cfg,
            scenario,
            fixed_worlds: vec![None; n],
            state: None,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &SimConfig {
        &self.cfg
    }

    /// Starts an episode. Same seed, same episode (anatomy draw, target, initial insertion and rotation).
    pub fn reset(&mut self, seed: u64) -> Result<&StepInfo, SimError> {
        let mut rng = SplitMix64::new(seed);
        let world = match &self.scenario {
            Scenario::Fixed { anatomy, target } => {
                let t = match target {
                    TargetChoice::Index(i) => *i,
                    TargetChoice::Random => rng.index(anatomy.targets.len()),
                };
                match self.fixed_worlds.get(t).cloned().flatten() {
                    Some(w) => w,
                    None => {
                        let w = World::new(anatomy.clone(), t)?;
                        if let Some(slot) = self.fixed_worlds.get_mut(t) {
                            *slot = Some(w.clone());
                        }
                        w
                    }
                }
            }
            Scenario::Randomized {
                kinds,
                target,
                difficulty,
            } => {
                let (kind, anatomy_seed) = randomized_draw(kinds, &mut rng)?;
                let anatomy = crate::anatomy::generate_tier(kind, anatomy_seed, *difficulty);
                let t = match target {
                    TargetChoice::Index(i) => (*i).min(anatomy.targets.len().saturating_sub(1)),
                    TargetChoice::Random => rng.index(anatomy.targets.len()),
                };
                World::new(Arc::new(anatomy), t)?
            }
        };
        self.reset_in(world, &mut rng, seed)
    }

    /// Starts an episode in a given world (used by batch envs that share worlds).
    pub fn reset_with_world(&mut self, world: World, seed: u64) -> Result<&StepInfo, SimError> {
        let mut rng = SplitMix64::new(seed);
        self.reset_in(world, &mut rng, seed)
    }

    fn reset_in(
        &mut self,
        world: World,
        rng: &mut SplitMix64,
        seed: u64,
    ) -> Result<&StepInfo, SimError> {
        let ep = &self.cfg.episode;
        let preset = self.cfg.wire_preset_for(&world.anatomy)?;
        let wire_cfg = self
            .cfg
            .wire_config(preset)
            .for_path(world.path.length_mm());
        let mut wire = wire::build(self.cfg.model, &wire_cfg, &self.cfg.solver)?;
        let inserted =
            ep.initial_inserted_mm + rng.range(-1.0, 1.0) * ep.initial_inserted_jitter_mm;
        let rotation = if ep.random_initial_rotation {
            rng.range(-std::f64::consts::PI, std::f64::consts::PI)
        } else {
            0.0
        };
        wire.reset(
            &world.lumen,
            world.anatomy.insertion_mm,
            world.anatomy.insertion_dir,
            inserted.max(wire_cfg.segment_mm),
            rotation,
        )?;
        let tip = wire
            .tip_mm()
            .ok_or_else(|| SimError::Diverged("the wire has no nodes after reset".into()))?;
        let limits = ep.limits_for(world.path.length_mm(), wire_cfg.length_mm);
        let mut state = State {
            world,
            wire,
            info: StepInfo::default(),
            tip_history: [tip; 3],
            tip_history_len: 1,
            last_action: [0.0, 0.0],
            episode_seed: seed,
            unsafe_force_n: wire_cfg.unsafe_force_n,
            limits,
        };
        let info = measure(&state, ep, None, 0, 0.0, 0.0, 0)?;
        state.info = info;
        self.state = Some(state);
        self.info()
    }

    /// Applies an action a ∈ [-1, 1]² (values outside are clipped; non-finite ones are an error).
    pub fn step(&mut self, action: [f64; 2]) -> Result<&StepInfo, SimError> {
        let ep = self.cfg.episode.clone();
        let Some(state) = self.state.as_mut() else {
            return Err(SimError::InvalidConfig("step called before reset".into()));
        };
        if !action.iter().all(|a| a.is_finite()) {
            return Err(SimError::InvalidAction(format!(
                "action {action:?} is not finite"
            )));
        }
        if state.info.end != EndReason::Running {
            return Err(SimError::InvalidAction(
                "step called after the episode ended; call reset".into(),
            ));
        }
        let a = [action[0].clamp(-1.0, 1.0), action[1].clamp(-1.0, 1.0)];
        let before = state.wire.inserted_mm();
        let max_ins = state.limits.max_inserted_mm;
        let d_ins =
            (a[0] * ep.max_translate_mm).clamp(ep.min_inserted_mm - before, max_ins - before);
        let d_rot = a[1] * ep.max_rotate_deg.to_radians();
        state.wire.actuate(&state.world.lumen, d_ins, d_rot)?;
        let tip = state
            .wire
            .tip_mm()
            .ok_or_else(|| SimError::Diverged("the wire has no nodes".into()))?;
        state.tip_history = [state.tip_history[1], state.tip_history[2], tip];
        state.tip_history_len = (state.tip_history_len + 1).min(3);
        state.last_action = a;
        let prev = state.info.clone();
        let inserted_delta = state.wire.inserted_mm() - before;
        let info = measure(
            state,
            &ep,
            Some(&prev),
            prev.step + 1,
            inserted_delta,
            d_rot,
            prev.contact_steps,
        )?;
        state.info = info;
        Ok(&state.info)
    }

    /// The last step's info.
    pub fn info(&self) -> Result<&StepInfo, SimError> {
        self.state
            .as_ref()
            .map(|s| &s.info)
            .ok_or_else(|| SimError::InvalidConfig("env used before reset".into()))
    }

    /// The current world (anatomy, lumen, path).
    pub fn world(&self) -> Option<&World> {
        self.state.as_ref().map(|s| &s.world)
    }

    /// The wire.
    pub fn wire(&self) -> Option<&dyn WireModel> {
        self.state.as_ref().map(|s| s.wire.as_ref())
    }

    /// The insertion and step limits of the running episode (they follow its target path; see
    /// [`crate::EpisodeConfig::limits_for`]).
    pub fn limits(&self) -> Option<crate::config::EpisodeLimits> {
        self.state.as_ref().map(|s| s.limits)
    }

    /// The seed of the running episode.
    pub fn episode_seed(&self) -> Option<u64> {
        self.state.as_ref().map(|s| s.episode_seed)
    }

    /// The policy/classifier observation of the current state.
    pub fn observation(&self) -> Result<Observation, SimError> {
        let s = self
            .state
            .as_ref()
            .ok_or_else(|| SimError::InvalidConfig("env used before reset".into()))?;
        let tip = tip_state(s);
        Ok(features::features_at(
            &tip,
            &s.world.anatomy,
            &s.world.path,
            s.info.progress_mm,
            s.info.deviation_mm,
            self.cfg.observation,
        ))
    }

    /// The classifier's vessel-map cues (s_map, [`features::map_cues`]) of the current tip, with the
    /// episode's wire preset.
    pub fn map_cues(&self) -> Result<[f32; features::MAP_DIM], SimError> {
        let s = self
            .state
            .as_ref()
            .ok_or_else(|| SimError::InvalidConfig("env used before reset".into()))?;
        self.cfg
            .map_cues(&tip_state(s), &s.world.anatomy, s.world.path.target)
    }

    /// Length of the flat observation (of the configured [`features::ObsMode`]).
    pub fn obs_dim(&self) -> usize {
        self.cfg.observation.dim()
    }

    /// Writes the flat observation vector into `out` (length [`Env::obs_dim`]).
    pub fn observation_into(&self, out: &mut [f32]) -> Result<(), SimError> {
        let o = self.observation()?;
        o.write_flat(out)
    }

    /// The tip state the feature function sees.
    pub fn tip_state(&self) -> Option<TipState> {
        self.state.as_ref().map(tip_state)
    }

    /// Takes a snapshot of the dynamic state.
    pub fn snapshot(&self) -> Option<Snapshot> {
        self.state.clone().map(Snapshot)
    }

    /// Restores a snapshot taken from an environment with the same config.
    pub fn restore(&mut self, snap: &Snapshot) {
        self.state = Some(snap.0.clone());
    }
}

/// The anatomy kind and generator seed a randomised scenario draws first from an episode's RNG.
fn randomized_draw(
    kinds: &[crate::anatomy::AnatomyKind],
    rng: &mut SplitMix64,
) -> Result<(crate::anatomy::AnatomyKind, u64), SimError> {
    let kind = kinds.get(rng.index(kinds.len())).copied().ok_or_else(|| {
        SimError::InvalidConfig("a randomised scenario needs at least one kind".into())
    })?;
    Ok((kind, rng.next_u64()))
}

/// The anatomy (kind, generator seed) that episode seed `seed` of `Scenario::Randomized { kinds, .. }`
/// generates: the same draw as [`Env::reset`]. Evaluation uses it to prove that its anatomies are
/// disjoint from a training run's.
pub fn randomized_anatomy_of(
    kinds: &[crate::anatomy::AnatomyKind],
    seed: u64,
) -> Result<(crate::anatomy::AnatomyKind, u64), SimError> {
    randomized_draw(kinds, &mut SplitMix64::new(seed))
}

/// The deepest penetration of the wire's surface beyond the lumen wall over all nodes, mm (≤ 0
/// when the whole wire is inside).
fn max_penetration_mm(s: &State) -> f64 {
    let r = s.wire.radius_mm();
    s.wire
        .nodes_mm()
        .iter()
        .zip(s.wire.hosts())
        .map(|(p, &h)| s.world.lumen.query_local(h, p, r).clearance_mm)
        .fold(f64::NEG_INFINITY, f64::max)
}

fn tip_state(s: &State) -> TipState {
    let nodes = s.wire.nodes_mm();
    let tip = nodes
        .first()
        .copied()
        .unwrap_or(s.world.anatomy.insertion_mm);
    let dir = nodes.get(1).map_or(s.world.anatomy.insertion_dir, |p| {
        (tip - p)
            .try_normalize(1e-12)
            .unwrap_or(s.world.anatomy.insertion_dir)
    });
    TipState {
        tip_mm: tip,
        tip_dir: dir,
        bend_dir: s.wire.bend_dir(),
        inserted_mm: s.wire.inserted_mm(),
        last_action: s.last_action,
    }
}

/// Menger curvature of three points (0 when two coincide within 0.05 mm).
fn menger_curvature(a: &Vector3<f64>, b: &Vector3<f64>, c: &Vector3<f64>) -> f64 {
    let ab = (b - a).norm();
    let bc = (c - b).norm();
    let ca = (a - c).norm();
    if ab < 0.05 || bc < 0.05 || ca < 0.05 {
        return 0.0;
    }
    let area2 = (b - a).cross(&(c - a)).norm();
    2.0 * area2 / (ab * bc * ca)
}

/// How far a wire `inserted_mm` long can reach along the path beyond its own length: the widest
/// lumen it has passed through (a wire riding the wall of a vessel meets the centreline of a branch
/// leaving it up to one radius early).
fn corner_slack_mm(path: &TargetPath, inserted_mm: f64) -> f64 {
    path.widest_radius_upto(inserted_mm)
        .max(path.at_arc(inserted_mm).1)
}

/// Progress s and deviation e of the tip on the target path. The projection is searched within 12
/// mm of the previous one (so a tip in a branch beside the path does not jump along it); where that
/// local answer lies farther from the path than its lumen radius and the tip is outside every path
/// branch's lumen (`in_path_lumen`: a tip that left the path), the whole reachable path is searched
/// too and the nearer answer kept. A tip inside a path vessel keeps the local answer: in a wide
/// aorta at a side branch's ostium the local and the global projections differ by millimetres, and
/// jumping between them scrambles the route the policy sees. Either way s never exceeds the
/// inserted length plus the widest lumen radius passed (`corner_slack_mm`) (the wire cannot be
/// further along the centreline than it is long, measured from the insertion where the path starts,
/// except that a wire riding the wall reaches a side branch's centreline, which leaves from the
/// parent's axis, up to one parent radius early; with the bare inserted length as the bound, a tip
/// at a renal ostium of a 10 mm aorta read as still in the aorta), and e is the distance from the
/// tip to the path point at s.
fn bounded_progress(
    path: &TargetPath,
    tip: &Vector3<f64>,
    inserted_mm: f64,
    prev: Option<&StepInfo>,
    in_path_lumen: impl Fn(&Vector3<f64>) -> bool,
) -> (f64, f64) {
    let inserted = inserted_mm.max(0.0);
    let reach = inserted + corner_slack_mm(path, inserted);
    let hint = prev.map(|p| (p.progress_mm.min(reach), 12.0));
    let (mut s, mut e) = path.project(tip, hint);
    let (_, r, _) = path.at_arc(s);
    if hint.is_some() && e > r + 1.0 && !in_path_lumen(tip) {
        let window = (0.5 * reach, 0.5 * reach + 1.0);
        let (gs, ge) = path.project(tip, Some(window));
        if ge < e {
            (s, e) = (gs, ge);
        }
    }
    if s > reach {
        s = reach;
        e = (path.at_arc(s).0 - tip).norm();
    }
    (s, e)
}

fn measure(
    s: &State,
    ep: &EpisodeConfig,
    prev: Option<&StepInfo>,
    step: u32,
    inserted_delta: f64,
    d_rot: f64,
    tau_prev: u32,
) -> Result<StepInfo, SimError> {
    let tip = tip_state(s);
    let path = &s.world.path;
    let anatomy = &s.world.anatomy;
    let tgt = anatomy.targets.get(path.target).ok_or_else(|| {
        SimError::InvalidConfig(format!(
            "target {} out of range for anatomy {:?}",
            path.target, anatomy.name
        ))
    })?;
    let lineage = anatomy.lineage(tgt.branch);
    let in_path_lumen = |p: &Vector3<f64>| {
        lineage
            .iter()
            .any(|&b| s.world.lumen.inside_branch(b, p, 0.0))
    };
    let (progress, deviation) =
        bounded_progress(path, &tip.tip_mm, tip.inserted_mm, prev, in_path_lumen);
    let forces = s.wire.contact_forces_n();
    let hosts = s.wire.hosts();
    let contact = forces.iter().any(|&f| f > 0.0);
    let tip_contact = forces.iter().take(3).any(|&f| f > 0.0);
    let max_f = s.wire.max_contact_force_n();
    let total_f: f64 = forces.iter().sum();
    let tip_branch = s.world.lumen.branch_of(hosts.first().copied().unwrap_or(0));
    let tip_arc = s
        .world
        .lumen
        .segments()
        .get(hosts.first().copied().unwrap_or(0) as usize)
        .map_or(0.0, |seg| {
            seg.arc_a_mm
                + (tip.tip_mm - seg.a_mm)
                    .dot(&(seg.b_mm - seg.a_mm).normalize())
                    .max(0.0)
        });
    let wrong_branch = match lineage.iter().position(|&b| b == tip_branch) {
        // Hosted by a side branch's tube but still inside the lumen of the path branch it leaves
        // (a tip riding the wall past an ostium, where both tubes overlap): not yet off the path.
        None => !anatomy
            .branches
            .get(tip_branch)
            .and_then(|b| b.attach.as_ref())
            .is_some_and(|a| {
                lineage.contains(&a.parent)
                    && s.world.lumen.inside_branch(a.parent, &tip.tip_mm, 0.0)
            }),
        Some(k) if k + 1 < lineage.len() => {
            // Overshoot: still in an ancestor but past the take-off of the next path branch.
            let next = lineage.get(k + 1).copied().unwrap_or(tip_branch);
            anatomy
                .branches
                .get(next)
                .and_then(|b| b.attach.as_ref())
                .is_some_and(|a| tip_arc > a.arc_mm + ep.overshoot_margin_mm)
                // A tip already inside the next branch's tube (near its ostium) is not overshooting.
                && !s.world.lumen.inside_branch(next, &tip.tip_mm, 0.0)
        }
        Some(_) => false,
    };
    let kappa = if s.tip_history_len >= 3 {
        menger_curvature(&s.tip_history[0], &s.tip_history[1], &s.tip_history[2])
    } else {
        0.0
    };
    let (target_pt, target_radius) = anatomy
        .branches
        .get(tgt.branch)
        .map(|b| b.at_arc(tgt.arc_mm))
        .ok_or_else(|| {
            SimError::InvalidConfig(format!("target branch {} out of range", tgt.branch))
        })?;
    let target_distance = (tip.tip_mm - target_pt).norm();
    let contact_steps = tau_prev + u32::from(contact && step > 0);
    // Within the success radius, or within the target's lumen radius where the vessel is wider (a
    // tip on the wall of a 4 mm carotid beside the target has reached it).
    let success =
        target_distance <= ep.success_radius_mm.max(target_radius) && tip_branch == tgt.branch;
    let end = if step == 0 {
        EndReason::Running
    } else if success {
        EndReason::Success
    } else if max_f > s.unsafe_force_n {
        EndReason::UnsafeForce
    } else if max_penetration_mm(s) > ep.unsafe_penetration_radii * s.wire.radius_mm() {
        EndReason::UnsafePenetration
    } else if step >= s.limits.max_steps {
        EndReason::StepLimit
    } else {
        EndReason::Running
    };
    Ok(StepInfo {
        step,
        tip_mm: tip.tip_mm.into(),
        tip_dir: tip.tip_dir.into(),
        bend_dir: tip.bend_dir.into(),
        progress_mm: progress,
        progress_delta_mm: prev.map_or(0.0, |p| progress - p.progress_mm),
        deviation_mm: deviation,
        curvature_per_mm: kappa,
        contact,
        tip_contact,
        contact_steps,
        max_contact_force_n: max_f,
        total_contact_force_n: total_f,
        inserted_mm: s.wire.inserted_mm(),
        inserted_delta_mm: inserted_delta,
        rotate_delta_rad: d_rot,
        on_target_path: !wrong_branch,
        wrong_branch,
        tip_branch,
        next_bifurcation_mm: path.next_bifurcation(progress).map(|b| b.arc_mm - progress),
        since_bifurcation_mm: path.prev_bifurcation(progress).map(|b| progress - b.arc_mm),
        remaining_mm: (path.length_mm() - progress).max(0.0),
        target_distance_mm: target_distance,
        end,
    })
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    fn prev_at(progress_mm: f64) -> StepInfo {
        StepInfo {
            progress_mm,
            ..StepInfo::default()
        }
    }

    #[test]
    fn progress_is_clamped_to_the_inserted_length_and_recovers_from_a_lost_window() {
        let a = Anatomy::straight_tube(120.0, 2.0, "0.035");
        let path = a.target_path(0).unwrap();
        // A tip 60 mm along the tube (radius 2) with only 40 mm inserted (a bad projection):
        // progress stops at 40 + 2, the deviation is measured to that point.
        let tip = Vector3::new(60.0, 0.5, 0.0);
        let (s, e) = bounded_progress(&path, &tip, 40.0, Some(&prev_at(38.0)), |_| false);
        assert!((s - 42.0).abs() < 1e-9, "{s}");
        assert!((e - (tip - Vector3::new(42.0, 0.0, 0.0)).norm()).abs() < 1e-9);
        // Within one radius of the inserted length the projection stands (a wall-riding wire).
        let tip = Vector3::new(41.5, 1.0, 0.0);
        let (s, _) = bounded_progress(&path, &tip, 40.0, Some(&prev_at(38.0)), |_| false);
        assert!((s - 41.5).abs() < 1e-6, "{s}");
        // The previous projection 30 mm behind the tip (outside the 12 mm window): the local answer
        // is outside the lumen, so the reachable path is searched again.
        let tip = Vector3::new(70.0, 0.3, 0.0);
        let (s, e) = bounded_progress(&path, &tip, 90.0, Some(&prev_at(40.0)), |_| false);
        assert!((s - 70.0).abs() < 1e-6 && (e - 0.3).abs() < 1e-6, "{s} {e}");
        // The same tip reported inside a path vessel keeps the local answer (no jump).
        let (s, _) = bounded_progress(&path, &tip, 90.0, Some(&prev_at(40.0)), |_| true);
        assert!(s <= 52.0 + 1e-9, "{s}");
    }
}
