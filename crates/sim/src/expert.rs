//! A scripted expert on privileged state: the reference where the paper has manual operation.
//!
//! Before each bifurcation on the target path it turns the pre-bent tip toward the path's branch,
//! in small rotation steps while it is close to the carina, then advances; elsewhere it keeps the tip
//! bent along the path's curve. It backs off when the tip enters a wrong branch (withdrawing to
//! before the bifurcation) or when tip contact persists while progress stalls.

use crate::StepInfo;
use crate::env::Env;
use nalgebra::Vector3;

/// Expert tuning.
#[derive(Debug, Clone, PartialEq)]
pub struct ExpertConfig {
    /// Steer toward the next bifurcation's path branch when it is this close ahead, mm.
    pub steer_window_mm: f64,
    /// Otherwise aim at the path this far ahead, mm.
    pub lookahead_mm: f64,
    /// Hold translation while the steering error exceeds this near a bifurcation, degrees.
    pub hold_angle_deg: f64,
    /// Translation command near a bifurcation (fraction of the maximum).
    pub slow_translate: f64,
    /// Steps of stalled progress with tip contact before backing off.
    pub stall_steps: u32,
    /// Retract this far behind the bifurcation after entering a wrong branch, mm.
    pub backoff_mm: f64,
    /// Most consecutive steps spent rotating in place before advancing anyway.
    pub max_hold_steps: u32,
}

impl Default for ExpertConfig {
    fn default() -> Self {
        Self {
            steer_window_mm: 10.0,
            lookahead_mm: 6.0,
            hold_angle_deg: 35.0,
            slow_translate: 0.5,
            stall_steps: 3,
            backoff_mm: 6.0,
            max_hold_steps: 4,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Mode {
    Advance,
    /// Withdraw until the tip's path arc is below this value.
    Backoff {
        until_arc_mm: f64,
        steps_left: u32,
    },
}

/// The scripted expert.
#[derive(Debug, Clone)]
pub struct Expert {
    cfg: ExpertConfig,
    mode: Mode,
    stall: u32,
    held: u32,
}

impl Default for Expert {
    fn default() -> Self {
        Self::new(ExpertConfig::default())
    }
}

/// Signed angle from `a` to `b` about `axis`, both projected on the plane normal to `axis`.
fn signed_angle(a: &Vector3<f64>, b: &Vector3<f64>, axis: &Vector3<f64>) -> Option<f64> {
    let pa = a - axis * axis.dot(a);
    let pb = b - axis * axis.dot(b);
    if pa.norm() < 1e-6 || pb.norm() < 0.05 {
        return None;
    }
    Some(pa.cross(&pb).dot(axis).atan2(pa.dot(&pb)))
}

/// Whether the path leaves its current branch for a child at this bifurcation.
fn turns_into_child(path: &crate::anatomy::TargetPath, b: &crate::anatomy::Bifurcation) -> bool {
    let idx = ((b.arc_mm - 1.0).max(0.0) / crate::anatomy::path::PATH_SPACING_MM) as usize;
    path.branch_of
        .get(idx)
        .is_some_and(|&before| before != b.path_branch)
}

impl Expert {
    /// New expert.
    pub fn new(cfg: ExpertConfig) -> Self {
        Self {
            cfg,
            mode: Mode::Advance,
            stall: 0,
            held: 0,
        }
    }

    /// Forget the episode's history (call after reset).
    pub fn reset(&mut self) {
        self.mode = Mode::Advance;
        self.stall = 0;
        self.held = 0;
    }

    /// The action for the env's current state; [0, 0] if the env has not been reset.
    pub fn act(&mut self, env: &Env) -> [f64; 2] {
        let (Some(world), Some(wire), Ok(info)) = (env.world(), env.wire(), env.info()) else {
            return [0.0, 0.0];
        };
        let path = &world.path;
        let ep = &env.config().episode;
        let max_rot = ep.max_rotate_deg.to_radians();
        let s = info.progress_mm;
        // Wrong branch: withdraw behind the bifurcation we passed.
        if let Mode::Advance = self.mode {
            if info.wrong_branch {
                let bif = path.prev_bifurcation(s + 2.0).map_or(s, |b| b.arc_mm);
                self.mode = Mode::Backoff {
                    until_arc_mm: bif - self.cfg.backoff_mm,
                    steps_left: 40,
                };
            } else if self.stalled(info) {
                self.mode = Mode::Backoff {
                    until_arc_mm: s - 3.0,
                    steps_left: 3,
                };
            }
        }
        if let Mode::Backoff {
            until_arc_mm,
            steps_left,
        } = self.mode
        {
            if (s <= until_arc_mm && !info.wrong_branch) || steps_left == 0 {
                self.mode = Mode::Advance;
                self.stall = 0;
            } else {
                self.mode = Mode::Backoff {
                    until_arc_mm,
                    steps_left: steps_left - 1,
                };
                return [-1.0, 0.0];
            }
        }
        let nodes = wire.nodes_mm();
        if nodes.len() < 3 {
            return [1.0, 0.0];
        }
        // Shaft axis just proximal of the pre-shaped tip.
        let tip = nodes[0];
        let k = nodes.len().saturating_sub(2).min(4);
        let shaft = (nodes[k] - nodes[k + 1])
            .try_normalize(1e-12)
            .unwrap_or(Vector3::from(info.tip_dir));
        let bend = Vector3::from(info.bend_dir);
        let near_bif = path
            .next_bifurcation(s)
            .filter(|b| b.arc_mm - s <= self.cfg.steer_window_mm);
        // A bifurcation where the path turns into a child: point the bend into it. One where the path
        // stays in the parent: point the bend away from the side branch(es).
        let (desired, turning) = match near_bif {
            Some(b) if turns_into_child(path, b) => (b.path_dir, true),
            Some(b) => {
                let mut away = Vector3::zeros();
                for &c in &b.other_branches {
                    away -= world.anatomy.branches[c].tangent_at_arc(2.0);
                }
                (away.try_normalize(1e-9).unwrap_or(b.path_dir), false)
            }
            None => {
                let (p, _, _) = path.at_arc(s + self.cfg.lookahead_mm);
                ((p - tip).try_normalize(1e-9).unwrap_or(shaft), false)
            }
        };
        let angle = signed_angle(&bend, &desired, &shaft);
        let a1 = angle.map_or(0.0, |a| (a / max_rot).clamp(-1.0, 1.0));
        let err_deg = angle.map_or(0.0, |a| a.abs().to_degrees());
        let a0 = if turning {
            if err_deg > self.cfg.hold_angle_deg && self.held < self.cfg.max_hold_steps {
                self.held += 1;
                0.0
            } else {
                self.held = 0;
                self.cfg.slow_translate
            }
        } else if near_bif.is_some() {
            self.cfg.slow_translate
        } else if info.remaining_mm < 6.0 {
            0.5
        } else {
            1.0
        };
        [a0, a1]
    }

    fn stalled(&mut self, info: &StepInfo) -> bool {
        if info.tip_contact
            && info.inserted_delta_mm > 0.5
            && info.progress_delta_mm < 0.3 * info.inserted_delta_mm
        {
            self.stall += 1;
        } else {
            self.stall = 0;
        }
        self.stall >= self.cfg.stall_steps
    }
}
