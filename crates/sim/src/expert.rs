//! A scripted expert on privileged state: the reference where the paper has manual operation.
//!
//! Before each bifurcation on the target path it turns the pre-bent tip toward the path's branch,
//! in small rotation steps while it is close to the carina, then advances; elsewhere it keeps the tip
//! bent along the path's curve. It backs off when the tip enters a wrong branch (withdrawing to
//! before the bifurcation) or when tip contact persists while progress stalls; a stall repeated at
//! one place backs off farther and varies the roll. Each failed pass of a bifurcation (a wrong branch,
//! or a hooked ostium lost again) makes the next approach faster and changes its roll. At a take-off it aims at the path inside the
//! child past the parent's wall and away from siblings leaving at the same point (see
//! `take_off_dir`), which tells a straight-on child from a lateral sibling and a common origin's two
//! branches apart.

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
    /// Translation command near a bifurcation on the first attempt (fraction of the maximum); each
    /// failed attempt raises it by half of this, up to the maximum.
    pub slow_translate: f64,
    /// Steps of stalled progress with tip contact before backing off.
    pub stall_steps: u32,
    /// Retract this far behind the bifurcation after entering a wrong branch, mm.
    pub backoff_mm: f64,
    /// Most consecutive steps spent rotating in place before advancing anyway.
    pub max_hold_steps: u32,
    /// Withdrawal command while hooking an ostium (fraction of the maximum).
    pub hook_translate: f64,
    /// Keep steering into a child branch for this far past its take-off, mm.
    pub follow_through_mm: f64,
    /// Lumen radius above which the expert steers along the path's curvature instead of at the
    /// centreline ahead, mm.
    pub wide_lumen_mm: f64,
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
            hook_translate: 0.3,
            follow_through_mm: 15.0,
            wide_lumen_mm: 4.5,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Mode {
    Advance,
    /// Past a take-off in the parent: withdraw slowly with the bend toward `child` until the tip
    /// drops into it.
    Hook {
        child: usize,
        attach_arc_mm: f64,
        steps_left: u32,
    },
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
    retries: u32,
    last_deviation_mm: f64,
    /// Sign of the last rotation command (for the hysteresis at ±180°).
    last_turn: f64,
    /// Consecutive steps a wrong-branch flag was overridden (see [`heading_down_path`]).
    grace: u32,
    /// Stalls in a row at about the same path arc (a tip caught on the wall while the shaft takes
    /// up the push): each one backs off farther and turns the bend to another roll.
    jams: u32,
    /// Path arc of the first of those stalls, mm.
    jam_arc_mm: f64,
    /// The child branch the last hook got the tip into. Losing it again to the parent counts as a
    /// failed attempt, so the next one varies the roll instead of repeating the same cycle.
    hooked: Option<usize>,
}

/// Stalls within this path arc of each other count as one jam, mm.
const JAM_RADIUS_MM: f64 = 5.0;

/// Most consecutive steps a wrong-branch flag is overridden for a tip heading down the path.
const GRACE_STEPS: u32 = 4;

/// The unit shaft direction from node `k + 1` to node `k`; `None` past the wire's end or for a
/// zero-length segment.
fn shaft_dir(nodes: &[Vector3<f64>], k: usize) -> Option<Vector3<f64>> {
    match nodes.get(k..k + 2) {
        Some(&[a, b]) => (a - b).try_normalize(1e-12),
        _ => None,
    }
}

/// Whether the tip, just past a bifurcation the path turns at, points down the path branch rather
/// than down any of the wrong ones.
fn heading_down_path(env: &Env, info: &StepInfo, s: f64) -> bool {
    let Some(world) = env.world() else {
        return false;
    };
    let Some(b) = world.path.prev_bifurcation(s + 2.0) else {
        return false;
    };
    if s - b.arc_mm > 8.0 || b.other_branches.is_empty() {
        return false;
    }
    let t = Vector3::from(info.tip_dir);
    let best_wrong = b
        .other_branches
        .iter()
        .filter_map(|&c| world.anatomy.branches.get(c))
        .map(|br| t.dot(&br.tangent_at_arc(2.0)))
        .fold(f64::NEG_INFINITY, f64::max);
    t.dot(&b.path_dir) > best_wrong + 0.2
}

/// At a take-off the path turns into, the bend aims at the path this far past the parent's wall, mm.
const AIM_INTO_CHILD_MM: f64 = 4.0;

/// Steering offsets tried on successive attempts at a bifurcation, rad.
/// The last ones, tried after seven failed passes, turn the bend to the far side of the aim.
const RETRY_OFFSETS_RAD: [f64; 10] = [
    0.0,
    0.5,
    -0.5,
    1.0,
    -1.0,
    1.5,
    -1.5,
    std::f64::consts::PI,
    2.2,
    -2.2,
];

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

/// Index of the first node proximal of the pre-shaped tip: the shaft axis is measured there.
fn shaft_node(env: &Env, n_nodes: usize) -> usize {
    let cfg = env.config();
    let k = env
        .world()
        .and_then(|w| cfg.wire_preset_for(&w.anatomy).ok())
        .map_or(4, |p| {
            let wc = cfg.wire_config(p);
            (wc.preshape_length_mm / wc.segment_mm).ceil() as usize + 1
        });
    k.min(n_nodes.saturating_sub(2))
}

/// Arc length of the tip's projection on the branch that hosts it, mm.
fn tip_branch_arc(env: &Env) -> f64 {
    let (Some(world), Some(wire)) = (env.world(), env.wire()) else {
        return 0.0;
    };
    let Some(seg) = world.lumen.segments().get(wire.tip_host() as usize) else {
        return 0.0;
    };
    let d = seg.b_mm - seg.a_mm;
    let len = d.norm().max(1e-12);
    let Some(tip) = wire.tip_mm() else {
        return 0.0;
    };
    seg.arc_a_mm + ((tip - seg.a_mm).dot(&d) / len).clamp(0.0, len)
}

/// If the tip is still in an ancestor of the target branch but past the take-off of the next path
/// branch, that branch and its attach arc.
fn overshoot(env: &Env) -> Option<(usize, f64)> {
    let world = env.world()?;
    let wire = env.wire()?;
    let anatomy = &world.anatomy;
    let tgt = anatomy.targets.get(world.path.target)?;
    let lineage = anatomy.lineage(tgt.branch);
    let tip_branch = world.lumen.branch_of(wire.tip_host());
    let k = lineage.iter().position(|&b| b == tip_branch)?;
    let next = *lineage.get(k + 1)?;
    let att = anatomy.branches.get(next)?.attach.as_ref()?;
    let inside_next = world.lumen.inside_branch(next, &wire.tip_mm()?, 0.0);
    (tip_branch_arc(env) > att.arc_mm && !inside_next).then_some((next, att.arc_mm))
}

/// The direction to turn the bend at a take-off the path turns into: toward the path a little past
/// the parent's wall (and past where a sibling sharing the origin still overlaps the path branch, a
/// common origin's first centimetre), and away from the wrong ways leaving at the same point, both
/// measured across the shaft. Where the path's child runs nearly straight on (a brachiocephalic
/// trunk's RCCA beside its lateral RSA) or shares its origin with a sibling (a common origin of the
/// BCT and the LCCA), the path branch's own direction across the shaft is small or close to the
/// sibling's, and only aiming past the overlap and away from the sibling separates them.
fn take_off_dir(
    world: &crate::env::World,
    b: &crate::anatomy::Bifurcation,
    tip: &Vector3<f64>,
    shaft: &Vector3<f64>,
) -> Vector3<f64> {
    let path = &world.path;
    let across = |v: Vector3<f64>| v - shaft * shaft.dot(&v);
    let (_, r_parent, _) = path.at_arc(b.arc_mm - 1.0);
    let start = b.arc_mm + r_parent + AIM_INTO_CHILD_MM;
    let aim = (0..16)
        .map(|i| path.at_arc(start + 2.0 * i as f64).0)
        .find(|p| {
            b.other_branches
                .iter()
                .all(|&c| !world.lumen.inside_branch(c, p, 0.0))
        })
        .unwrap_or_else(|| path.at_arc(start).0);
    let mut d = across((aim - tip).try_normalize(1e-9).unwrap_or(b.path_dir));
    for br in b
        .other_branches
        .iter()
        .filter_map(|&c| world.anatomy.branches.get(c))
    {
        d -= 0.5 * across(br.tangent_at_arc(2.0));
    }
    d.try_normalize(1e-6).unwrap_or(b.path_dir)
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
            retries: 0,
            last_deviation_mm: f64::INFINITY,
            last_turn: 0.0,
            grace: 0,
            jams: 0,
            jam_arc_mm: f64::NEG_INFINITY,
            hooked: None,
        }
    }

    /// Forget the episode's history (call after reset).
    pub fn reset(&mut self) {
        self.mode = Mode::Advance;
        self.stall = 0;
        self.held = 0;
        self.retries = 0;
        self.last_deviation_mm = f64::INFINITY;
        self.last_turn = 0.0;
        self.grace = 0;
        self.jams = 0;
        self.jam_arc_mm = f64::NEG_INFINITY;
        self.hooked = None;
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
        // A tip that is flagged in a sibling's tube just past a bifurcation but heads down the
        // path branch (its ostium's mouth overlaps the sibling's at a terminal split) is given a few
        // more pushes before it counts as wrong.
        let wrong =
            info.wrong_branch && !(self.grace < GRACE_STEPS && heading_down_path(env, info, s));
        if info.wrong_branch && !wrong {
            self.grace += 1;
        } else if !info.wrong_branch {
            self.grace = 0;
        }
        // Well past the place of the last jam: it is cleared.
        if s > self.jam_arc_mm + 2.0 * JAM_RADIUS_MM {
            self.jams = 0;
        }
        // Wrong branch: withdraw behind the bifurcation we passed.
        if let Mode::Advance = self.mode {
            if wrong && let Some((child, attach)) = overshoot(env) {
                // Past the take-off but still in the parent: hook the ostium on withdrawal.
                if self.hooked == Some(child) {
                    self.retries += 1;
                }
                self.mode = Mode::Hook {
                    child,
                    attach_arc_mm: attach,
                    steps_left: 30,
                };
            } else if wrong {
                self.retries += 1;
                let bif = path.prev_bifurcation(s + 2.0).map_or(s, |b| b.arc_mm);
                self.mode = Mode::Backoff {
                    until_arc_mm: bif - self.cfg.backoff_mm,
                    steps_left: 40,
                };
            } else if self.stalled(info) {
                // Jammed at a take-off the path turns into: the next attempt varies the approach.
                let at_turn = path
                    .next_bifurcation(s)
                    .filter(|b| b.arc_mm - s <= self.cfg.steer_window_mm)
                    .or_else(|| {
                        path.prev_bifurcation(s)
                            .filter(|b| s - b.arc_mm <= self.cfg.follow_through_mm)
                    })
                    .is_some_and(|b| turns_into_child(path, b));
                if at_turn {
                    self.retries += 1;
                }
                // A repeated stall at the same place: the tip did not come free; withdraw farther
                // (the shaft's slack must be taken up before the tip moves) and change the roll.
                if (s - self.jam_arc_mm).abs() < JAM_RADIUS_MM {
                    self.jams += 1;
                } else {
                    self.jams = 1;
                    self.jam_arc_mm = s;
                }
                let extra = self.jams.saturating_sub(1).min(3);
                self.mode = Mode::Backoff {
                    until_arc_mm: s - 3.0 - 2.0 * extra as f64,
                    steps_left: 3 + 3 * extra,
                };
            }
        }
        if let Mode::Hook {
            child,
            attach_arc_mm,
            steps_left,
        } = self.mode
        {
            let tip_branch = world.lumen.branch_of(wire.tip_host());
            let tip_arc = tip_branch_arc(env);
            let Some(tip) = wire.tip_mm() else {
                return [0.0, 0.0];
            };
            let parent = world
                .anatomy
                .branches
                .get(child)
                .and_then(|b| b.attach.as_ref())
                .map_or(tip_branch, |a| a.parent);
            // Hooked once the tip is in the child's lumen and out of the parent's.
            if tip_branch == child
                || (world.lumen.inside_branch(child, &tip, 0.0)
                    && !world.lumen.inside_branch(parent, &tip, 0.0))
            {
                self.hooked = Some(child);
                self.mode = Mode::Advance;
            } else if steps_left == 0 || tip_arc < attach_arc_mm - self.cfg.backoff_mm {
                self.retries += 1;
                self.mode = Mode::Advance;
            } else {
                self.mode = Mode::Hook {
                    child,
                    attach_arc_mm,
                    steps_left: steps_left - 1,
                };
                let nodes = wire.nodes_mm();
                let k = shaft_node(env, nodes.len());
                let shaft = shaft_dir(nodes, k).unwrap_or(Vector3::from(info.tip_dir));
                let want = world
                    .path
                    .bifurcations
                    .iter()
                    .find(|b| b.path_branch == child)
                    .map_or_else(
                        || {
                            let child = world.anatomy.branches.get(child);
                            child.map_or_else(Vector3::zeros, |br| br.tangent_at_arc(2.0))
                        },
                        |b| take_off_dir(world, b, &tip, &shaft),
                    );
                let a1 = signed_angle(&Vector3::from(info.bend_dir), &want, &shaft)
                    .map_or(0.0, |a| (a / max_rot).clamp(-1.0, 1.0));
                return [-self.cfg.hook_translate, a1];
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
        let Some(&tip) = nodes.first() else {
            return [1.0, 0.0];
        };
        let k = shaft_node(env, nodes.len());
        let shaft = shaft_dir(nodes, k).unwrap_or(Vector3::from(info.tip_dir));
        let bend = Vector3::from(info.bend_dir);
        // The bifurcation ahead within the steering window, or one just passed into a child branch
        // (keep steering into the child until the tip is well inside it).
        let near_bif = path
            .next_bifurcation(s)
            .filter(|b| b.arc_mm - s <= self.cfg.steer_window_mm)
            .or_else(|| {
                // Only until the tip is in the child: from there on it follows the child's lumen
                // (steering on into the take-off direction digs the tip into the child's wall).
                path.prev_bifurcation(s).filter(|b| {
                    info.tip_branch != b.path_branch
                        && s - b.arc_mm <= self.cfg.follow_through_mm
                        && turns_into_child(path, b)
                })
            });
        // Just inside a child the path turned into (the tip holds the ostium by a few mm only): a
        // retry there varies the roll too.
        let just_entered = near_bif.is_none()
            && path.prev_bifurcation(s).is_some_and(|b| {
                info.tip_branch == b.path_branch
                    && s - b.arc_mm <= self.cfg.follow_through_mm
                    && turns_into_child(path, b)
            });
        // A bifurcation where the path turns into a child: point the bend into it. One where the path
        // stays in the parent: point the bend away from the side branch(es).
        let (desired, turning) = match near_bif {
            Some(b) if turns_into_child(path, b) => (take_off_dir(world, b, &tip, &shaft), true),
            Some(b) => {
                let mut away = Vector3::zeros();
                for br in b
                    .other_branches
                    .iter()
                    .filter_map(|&c| world.anatomy.branches.get(c))
                {
                    away -= br.tangent_at_arc(2.0);
                }
                (away.try_normalize(1e-9).unwrap_or(b.path_dir), false)
            }
            None => {
                // Where the path bends ahead: the change of its tangent. In a straight wide vessel
                // this vanishes and the bend is left alone (aiming at the centreline there only
                // chases the tip round the wall it leans on).
                let (p, r, t_ahead) = path.at_arc(s + self.cfg.lookahead_mm);
                if r > self.cfg.wide_lumen_mm {
                    let (_, _, t_here) = path.at_arc(s);
                    ((t_ahead - t_here) * 10.0 + t_here, false)
                } else {
                    ((p - tip).try_normalize(1e-9).unwrap_or(shaft), false)
                }
            }
        };
        // After a failed attempt, aim off by a growing offset on alternating sides (an expert varies
        // the approach instead of repeating it) and approach faster: a tip that slid past the ostium
        // or folded back out of it at half speed is carried through by a longer stroke (measured on
        // held-out episodes: slower retries did worse; docs/RESULTS.md, session 13).
        // That includes a bifurcation the path passes by: a pre-bent tip that keeps dropping into the
        // side branch with its bend turned away needs another roll angle, not the same one again.
        // Away from a bifurcation a tip that keeps jamming at one place gets the same treatment.
        let vary = turning || near_bif.is_some() || just_entered;
        let tries = if vary {
            self.retries
        } else {
            self.jams.saturating_sub(1)
        };
        let offset = RETRY_OFFSETS_RAD
            .get((tries as usize) % RETRY_OFFSETS_RAD.len())
            .copied()
            .unwrap_or(0.0);
        let angle = signed_angle(&bend, &desired, &shaft).map(|a| a + offset);
        let slow = (self.cfg.slow_translate * (1.0 + 0.5 * self.retries.min(4) as f64)).min(1.0);
        // Near ±180° the sign of the error flips from one step to the next; keep turning the way we
        // were turning, or the tip only rocks in place.
        let angle = angle.map(|a| {
            if a.abs() > 150f64.to_radians()
                && a.signum() != self.last_turn
                && self.last_turn != 0.0
            {
                a.abs() * self.last_turn
            } else {
                a
            }
        });
        let a1 = angle.map_or(0.0, |a| (a / max_rot).clamp(-1.0, 1.0));
        if a1.abs() > 0.05 {
            self.last_turn = a1.signum();
        }
        let err_deg = angle.map_or(0.0, |a| a.abs().to_degrees());
        let a0 = if turning {
            if err_deg > self.cfg.hold_angle_deg && self.held < self.cfg.max_hold_steps {
                self.held += 1;
                0.0
            } else {
                self.held = 0;
                slow
            }
        } else if near_bif.is_some() {
            slow
        } else if info.remaining_mm < 6.0 {
            0.5
        } else {
            1.0
        };
        [a0, a1]
    }

    fn stalled(&mut self, info: &StepInfo) -> bool {
        // Stalled: the wire goes in, the tip neither advances along the path nor closes in on its
        // centreline (closing in is what a tip entering an ostium does).
        let closing_in = info.deviation_mm < self.last_deviation_mm - 0.3;
        self.last_deviation_mm = info.deviation_mm;
        if info.tip_contact
            && info.inserted_delta_mm > 0.5
            && info.progress_delta_mm < 0.3 * info.inserted_delta_mm
            && !closing_in
        {
            self.stall += 1;
        } else {
            self.stall = 0;
        }
        self.stall >= self.cfg.stall_steps
    }
}
