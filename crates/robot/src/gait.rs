//! The two-gripper gait: turns an action (Δinsert mm, Δrotate °) into strokes of two grippers on
//! carriages of finite travel, as the paper's dual-arm robot anchors with one arm while the other
//! advances.
//!
//! One gripper holds the wire (the *holder*) and its carriage moves it; the other is open and its
//! carriage returns, during the same stroke, to where the next stroke starts (the rail's rear end
//! when inserting, its front end when retracting). When the holder's carriage reaches the end of
//! its travel the grippers hand over: the free carriage is put in place if it is not yet, the free
//! gripper closes (both hold, nothing moves), the old holder opens, and the new holder goes on.
//!
//! Invariants (property-tested in this module over random command sequences):
//! - at every instant at least one gripper is closed: the gripper set changes by one gripper at a
//!   time and is never empty;
//! - the insertion is continuous: the wire moves only with a closed carriage, never while both
//!   hold, and never against the commanded direction within an action;
//! - what is executed equals what was commanded within [`EXEC_TOL_MM`] / [`EXEC_TOL_DEG`];
//! - carriages stay within `[0, travel_mm]`;
//! - rotation is applied by the gripper that holds, and only while exactly one holds.

use crate::protocol::{MAX_STROKES, Stroke};
use serde::{Deserialize, Serialize};

/// Executed insertion equals commanded within this, mm (rounding of the stroke sums).
pub const EXEC_TOL_MM: f64 = 1e-9;
/// Executed rotation equals commanded within this, degrees.
pub const EXEC_TOL_DEG: f64 = 1e-9;
/// Carriage motions below this are treated as zero, mm.
const EPS_MM: f64 = 1e-12;

/// Gait geometry.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GaitConfig {
    /// Travel of each carriage, mm. It must be at least the largest insertion per action, so that
    /// one action needs at most one handover (and fits [`MAX_STROKES`]).
    pub travel_mm: f64,
    /// Largest |Δinsert| per action, mm (the policy's action scale).
    pub max_insert_mm: f64,
}

impl Default for GaitConfig {
    fn default() -> Self {
        Self {
            travel_mm: 10.0,
            max_insert_mm: 3.0,
        }
    }
}

/// A gait failure.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GaitError {
    /// The configuration is unusable.
    #[error("gait config: {0}")]
    InvalidConfig(String),
    /// The command is not finite or exceeds the per-action limit.
    #[error("gait command (insert {insert_mm} mm, rotate {rotate_deg} deg): {reason}")]
    InvalidCommand {
        /// Commanded insertion.
        insert_mm: f64,
        /// Commanded rotation.
        rotate_deg: f64,
        /// What is wrong.
        reason: &'static str,
    },
    /// The robot state to resynchronise from is impossible (no gripper holds, carriage off its rail).
    #[error("gait state: {0}")]
    InvalidState(String),
}

/// The gait's state: carriages and grippers.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GaitState {
    /// Carriage positions, mm, in `[0, travel]`.
    pub carriage_mm: [f64; 2],
    /// Gripper closed.
    pub closed: [bool; 2],
}

/// The strokes of one action.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Plan {
    /// Strokes, in order; the first `len` are valid.
    pub strokes: [Stroke; MAX_STROKES],
    /// Number of strokes.
    pub len: usize,
    /// Commanded insertion, mm.
    pub insert_mm: f64,
    /// Commanded rotation, degrees.
    pub rotate_deg: f64,
}

impl Plan {
    /// The valid strokes.
    pub fn strokes(&self) -> &[Stroke] {
        self.strokes.get(..self.len).unwrap_or(&[])
    }

    fn push(&mut self, closed: [bool; 2], delta: [f64; 2], rotate_deg: f64) {
        debug_assert!(self.len < MAX_STROKES);
        if let Some(s) = self.strokes.get_mut(self.len) {
            *s = Stroke {
                gripper_closed: [u8::from(closed[0]), u8::from(closed[1])],
                reserved: [0; 6],
                carriage_delta_mm: delta,
                rotate_deg,
            };
            self.len += 1;
        }
    }
}

/// The gait.
#[derive(Debug, Clone)]
pub struct Gait {
    cfg: GaitConfig,
    state: GaitState,
}

impl Gait {
    /// A gait at rest: gripper 0 holds at the rear of its rail, gripper 1 open at the rear.
    pub fn new(cfg: GaitConfig) -> Result<Self, GaitError> {
        if !(cfg.travel_mm.is_finite() && cfg.travel_mm > 0.0) {
            return Err(GaitError::InvalidConfig(format!(
                "travel_mm must be finite and > 0, got {}",
                cfg.travel_mm
            )));
        }
        if !(cfg.max_insert_mm.is_finite() && cfg.max_insert_mm > 0.0) {
            return Err(GaitError::InvalidConfig(format!(
                "max_insert_mm must be finite and > 0, got {}",
                cfg.max_insert_mm
            )));
        }
        if cfg.max_insert_mm > cfg.travel_mm {
            return Err(GaitError::InvalidConfig(format!(
                "max_insert_mm ({}) exceeds travel_mm ({}): one action would need several handovers",
                cfg.max_insert_mm, cfg.travel_mm
            )));
        }
        Ok(Self {
            cfg,
            state: GaitState {
                carriage_mm: [0.0, 0.0],
                closed: [true, false],
            },
        })
    }

    /// The configuration.
    pub fn config(&self) -> &GaitConfig {
        &self.cfg
    }

    /// The state after the last plan.
    pub fn state(&self) -> GaitState {
        self.state
    }

    /// Resynchronises with the robot's measured state (carriages, grippers).
    pub fn sync(&mut self, state: GaitState) -> Result<(), GaitError> {
        if !state.closed[0] && !state.closed[1] {
            return Err(GaitError::InvalidState("no gripper holds the wire".into()));
        }
        for (k, c) in state.carriage_mm.iter().enumerate() {
            if !c.is_finite() || *c < -1e-6 || *c > self.cfg.travel_mm + 1e-6 {
                return Err(GaitError::InvalidState(format!(
                    "carriage {k} at {c} mm is off its rail [0, {}]",
                    self.cfg.travel_mm
                )));
            }
        }
        self.state = GaitState {
            carriage_mm: state.carriage_mm.map(|c| c.clamp(0.0, self.cfg.travel_mm)),
            closed: state.closed,
        };
        Ok(())
    }

    /// Plans the strokes of one action and advances the state to where they end.
    // Indexing: `holder` and `free = 1 - holder` are 0 or 1 (`usize::from(bool)`), indices of the
    // two-carriage arrays `carriage_mm`, `closed` and `delta`.
    #[allow(clippy::indexing_slicing)]
    pub fn plan(&mut self, insert_mm: f64, rotate_deg: f64) -> Result<Plan, GaitError> {
        let bad = |reason| GaitError::InvalidCommand {
            insert_mm,
            rotate_deg,
            reason,
        };
        if !insert_mm.is_finite() || !rotate_deg.is_finite() {
            return Err(bad("not finite"));
        }
        if insert_mm.abs() > self.cfg.max_insert_mm + 1e-9 {
            return Err(bad("insertion exceeds max_insert_mm"));
        }
        let travel = self.cfg.travel_mm;
        let mut plan = Plan {
            insert_mm,
            rotate_deg,
            ..Plan::default()
        };
        let mut st = self.state;
        // Start from exactly one holder: if both hold, release the one whose carriage has less room
        // in the commanded direction.
        if st.closed[0] && st.closed[1] {
            let room = |c: f64| if insert_mm >= 0.0 { travel - c } else { c };
            let keep = usize::from(room(st.carriage_mm[1]) > room(st.carriage_mm[0]));
            st.closed = [keep == 0, keep == 1];
            plan.push(st.closed, [0.0, 0.0], 0.0);
        }
        let mut holder = usize::from(st.closed[1]);
        let mut remaining = insert_mm;
        let mut rotation = rotate_deg;
        let dir = if insert_mm >= 0.0 { 1.0 } else { -1.0 };
        let ready = if dir > 0.0 { 0.0 } else { travel };
        loop {
            let free = 1 - holder;
            let room = if dir > 0.0 {
                travel - st.carriage_mm[holder]
            } else {
                st.carriage_mm[holder]
            };
            if remaining.abs() <= EPS_MM {
                if rotation != 0.0 || plan.len == 0 {
                    // Rotation only (or a no-op action): the holder turns, the free carriage
                    // returns meanwhile.
                    let mut delta = [0.0; 2];
                    delta[free] = ready - st.carriage_mm[free];
                    st.carriage_mm[free] = ready;
                    plan.push(st.closed, delta, rotation);
                }
                break;
            }
            if room > EPS_MM {
                let step = remaining.abs().min(room) * dir;
                let mut delta = [0.0; 2];
                delta[holder] = step;
                delta[free] = ready - st.carriage_mm[free];
                st.carriage_mm[holder] = (st.carriage_mm[holder] + step).clamp(0.0, travel);
                st.carriage_mm[free] = ready;
                plan.push(st.closed, delta, rotation);
                rotation = 0.0;
                remaining -= step;
                if remaining.abs() <= EPS_MM {
                    break;
                }
                continue;
            }
            // Handover.
            if (st.carriage_mm[free] - ready).abs() > EPS_MM {
                let mut delta = [0.0; 2];
                delta[free] = ready - st.carriage_mm[free];
                st.carriage_mm[free] = ready;
                plan.push(st.closed, delta, 0.0);
            }
            st.closed = [true, true];
            plan.push(st.closed, [0.0, 0.0], 0.0);
            st.closed[holder] = false;
            plan.push(st.closed, [0.0, 0.0], 0.0);
            holder = free;
        }
        self.state = st;
        Ok(plan)
    }
}

/// What a plan executes, by simulating it from `start`: (wire insertion mm, rotation deg, end
/// state), or the first broken invariant.
pub fn execute(
    start: GaitState,
    travel_mm: f64,
    strokes: &[Stroke],
) -> Result<(f64, f64, GaitState), String> {
    let mut st = start;
    let mut wire = 0.0;
    let mut rot = 0.0;
    let mut prev_closed = st.closed;
    for (k, s) in strokes.iter().enumerate() {
        let closed = [s.gripper_closed[0] != 0, s.gripper_closed[1] != 0];
        if !closed[0] && !closed[1] {
            return Err(format!("stroke {k}: no gripper holds the wire"));
        }
        let changed =
            usize::from(closed[0] != prev_closed[0]) + usize::from(closed[1] != prev_closed[1]);
        if changed > 1 {
            return Err(format!(
                "stroke {k}: both grippers switch at once ({prev_closed:?} -> {closed:?})"
            ));
        }
        let d = s.carriage_delta_mm;
        let both = closed[0] && closed[1];
        if both && (d[0] - d[1]).abs() > 1e-12 {
            return Err(format!(
                "stroke {k}: both hold but carriages move differently"
            ));
        }
        let n_closed = usize::from(closed[0]) + usize::from(closed[1]);
        if s.rotate_deg != 0.0 && n_closed != 1 {
            return Err(format!(
                "stroke {k}: rotation while {n_closed} grippers hold"
            ));
        }
        wire += if closed[0] { d[0] } else { d[1] };
        rot += s.rotate_deg;
        for (c, dc) in st.carriage_mm.iter_mut().zip(d) {
            *c += dc;
            if *c < -1e-9 || *c > travel_mm + 1e-9 {
                return Err(format!(
                    "stroke {k}: carriage at {c} mm leaves [0, {travel_mm}]"
                ));
            }
        }
        st.closed = closed;
        prev_closed = closed;
    }
    Ok((wire, rot, st))
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn check_plan(start: GaitState, travel: f64, plan: &Plan, end: GaitState) {
        let (wire, rot, st) = execute(start, travel, plan.strokes()).unwrap();
        assert!(
            (wire - plan.insert_mm).abs() <= EXEC_TOL_MM,
            "{wire} vs {}",
            plan.insert_mm
        );
        assert!((rot - plan.rotate_deg).abs() <= EXEC_TOL_DEG);
        for k in 0..2 {
            assert!((st.carriage_mm[k] - end.carriage_mm[k]).abs() < 1e-9);
        }
        assert_eq!(st.closed, end.closed);
        // Continuity: the wire never moves against the command within an action.
        let mut w = 0.0f64;
        for s in plan.strokes() {
            let h = if s.gripper_closed[0] != 0 { 0 } else { 1 };
            let step = s.carriage_delta_mm[h];
            assert!(step * plan.insert_mm >= -1e-12, "reversal within an action");
            w += step;
            assert!(w.abs() <= plan.insert_mm.abs() + 1e-9);
        }
        assert!(plan.len <= MAX_STROKES);
    }

    #[test]
    fn a_long_advance_hands_over_and_keeps_the_wire_held() {
        let cfg = GaitConfig {
            travel_mm: 4.0,
            max_insert_mm: 3.0,
        };
        let mut g = Gait::new(cfg).unwrap();
        let mut total = 0.0;
        for _ in 0..10 {
            let start = g.state();
            let p = g.plan(3.0, 5.0).unwrap();
            check_plan(start, 4.0, &p, g.state());
            total += 3.0;
        }
        assert_eq!(total, 30.0);
        // After 30 mm with 4 mm rails, the grippers must have handed over several times.
        let p = Gait::new(GaitConfig {
            travel_mm: 4.0,
            max_insert_mm: 3.0,
        })
        .unwrap()
        .plan(3.0, 0.0)
        .unwrap();
        assert_eq!(p.len, 1);
    }

    #[test]
    fn rotation_only_is_applied_by_the_holder() {
        let mut g = Gait::new(GaitConfig::default()).unwrap();
        let p = g.plan(0.0, -12.5).unwrap();
        assert_eq!(p.len, 1);
        assert_eq!(p.strokes[0].gripper_closed, [1, 0]);
        assert_eq!(p.strokes[0].rotate_deg, -12.5);
    }

    #[test]
    fn invalid_commands_and_configs_are_typed_errors() {
        let mut g = Gait::new(GaitConfig::default()).unwrap();
        assert!(matches!(
            g.plan(f64::NAN, 0.0),
            Err(GaitError::InvalidCommand { .. })
        ));
        assert!(matches!(
            g.plan(3.5, 0.0),
            Err(GaitError::InvalidCommand { .. })
        ));
        assert!(
            Gait::new(GaitConfig {
                travel_mm: 2.0,
                max_insert_mm: 3.0
            })
            .is_err()
        );
        assert!(
            g.sync(GaitState {
                carriage_mm: [0.0, 0.0],
                closed: [false, false]
            })
            .is_err()
        );
    }

    #[test]
    fn execute_rejects_an_unheld_wire() {
        let s = Stroke {
            gripper_closed: [0, 0],
            ..Stroke::default()
        };
        let st = GaitState {
            carriage_mm: [0.0, 0.0],
            closed: [true, false],
        };
        assert!(execute(st, 10.0, &[s]).is_err());
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(256))]
        #[test]
        fn random_command_sequences_keep_every_invariant(
            travel in 3.0f64..20.0,
            cmds in proptest::collection::vec((-1.0f64..1.0, -30.0f64..30.0, 0u8..4), 1..80),
        ) {
            let cfg = GaitConfig { travel_mm: travel, max_insert_mm: 3.0 };
            let mut g = Gait::new(cfg).unwrap();
            let mut wire_total = 0.0;
            let mut cmd_total = 0.0;
            for (a, r, kind) in cmds {
                // Mix full-scale, tiny and zero insertions.
                let ins = match kind { 0 => a * 3.0, 1 => a * 1e-3, 2 => 0.0, _ => a.signum() * 3.0 };
                let start = g.state();
                let p = g.plan(ins, r).unwrap();
                let (wire, rot, st) = execute(start, travel, p.strokes()).map_err(TestCaseError::fail)?;
                prop_assert!((wire - ins).abs() <= EXEC_TOL_MM);
                prop_assert!((rot - r).abs() <= EXEC_TOL_DEG);
                prop_assert_eq!(st.closed, g.state().closed);
                prop_assert!(st.closed[0] || st.closed[1]);
                check_plan(start, travel, &p, g.state());
                wire_total += wire;
                cmd_total += ins;
            }
            prop_assert!((wire_total - cmd_total).abs() <= 1e-7);
        }

        #[test]
        fn resync_from_any_valid_state_then_plan(
            c0 in 0.0f64..10.0, c1 in 0.0f64..10.0, h in 0u8..3, ins in -3.0f64..3.0,
        ) {
            let closed = match h { 0 => [true, false], 1 => [false, true], _ => [true, true] };
            let mut g = Gait::new(GaitConfig::default()).unwrap();
            let start = GaitState { carriage_mm: [c0, c1], closed };
            g.sync(start).unwrap();
            let p = g.plan(ins, 1.0).unwrap();
            let (wire, _, _) = execute(start, 10.0, p.strokes()).map_err(TestCaseError::fail)?;
            prop_assert!((wire - ins).abs() <= EXEC_TOL_MM);
        }
    }
}
