//! The safety filter: the action nearest the policy's that satisfies every motion constraint, as a
//! quadratic program solved by clarabel.
//!
//! Decision variable: the normalised action `a = (a0, a1)` (the policy's own units, `a0 ×
//! max_translate_mm` = Δinsert mm, `a1 × max_rotate_deg` = Δrotate °). Objective: `½‖a − a_policy‖²`.
//! Constraints (`A a ≤ b`, one row per physical source, so the active set names its source):
//!
//! | row | constraint |
//! |---|---|
//! | `insert_speed_max` / `retract_speed_max` | `|Δinsert| ≤ insert_speed_max_mm_s · period` |
//! | `stroke_advance` / `stroke_retract` | what the gait can stroke this period (carriage travel, regrips) |
//! | `insertion_max` / `insertion_min` | `min_inserted_mm ≤ inserted + Δinsert ≤ max_inserted_mm` |
//! | `risk_advance` | `Δinsert ≤ lerp(full, advance_at_high_risk_mm, r)`: advancing limited or forbidden at high risk |
//! | `rotate_speed_pos` / `rotate_speed_neg` | `|Δrotate| ≤ rotate_speed_max_deg_s · period` |
//! | `combined_*` (4 rows) | `±a0 ± a1 ≤ lerp(2, combined_at_high_risk, r)`: no simultaneous push and twist under risk |
//!
//! The risk level `r ∈ [0, 1]` comes from ξ and/or from the contact estimate and the classifier's
//! retraction probability (see [`RiskSignals`]). A feasible policy action is returned unchanged
//! without a solve (the nearest feasible point to a feasible point is itself). An infeasible set,
//! a solver failure, or a solver answer that does not satisfy the constraints on an independent
//! check gives [`FilterDecision::Hold`]: no motion.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus,
};
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// Number of constraint rows.
pub const N_ROWS: usize = 13;

/// Constraint rows, in matrix order. `name()` is what the log shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Constraint {
    /// Δinsert ≤ insertion speed limit × period.
    InsertSpeedMax,
    /// −Δinsert ≤ insertion speed limit × period.
    RetractSpeedMax,
    /// Δinsert ≤ the gait's feasible advance this period.
    StrokeAdvance,
    /// −Δinsert ≤ the gait's feasible retraction this period.
    StrokeRetract,
    /// inserted + Δinsert ≤ max_inserted_mm.
    InsertionMax,
    /// inserted + Δinsert ≥ min_inserted_mm.
    InsertionMin,
    /// Δinsert ≤ the risk-dependent advance limit.
    RiskAdvance,
    /// Δrotate ≤ rotation speed limit × period.
    RotateSpeedPos,
    /// −Δrotate ≤ rotation speed limit × period.
    RotateSpeedNeg,
    /// a0 + a1 ≤ combined limit.
    CombinedPP,
    /// a0 − a1 ≤ combined limit.
    CombinedPN,
    /// −a0 + a1 ≤ combined limit.
    CombinedNP,
    /// −a0 − a1 ≤ combined limit.
    CombinedNN,
}

impl Constraint {
    /// All rows in matrix order.
    pub const ALL: [Constraint; N_ROWS] = [
        Constraint::InsertSpeedMax,
        Constraint::RetractSpeedMax,
        Constraint::StrokeAdvance,
        Constraint::StrokeRetract,
        Constraint::InsertionMax,
        Constraint::InsertionMin,
        Constraint::RiskAdvance,
        Constraint::RotateSpeedPos,
        Constraint::RotateSpeedNeg,
        Constraint::CombinedPP,
        Constraint::CombinedPN,
        Constraint::CombinedNP,
        Constraint::CombinedNN,
    ];

    /// The row's coefficients `(c0, c1)` in `c0 a0 + c1 a1 ≤ b`.
    pub const fn row(self) -> [f64; 2] {
        match self {
            Constraint::InsertSpeedMax
            | Constraint::StrokeAdvance
            | Constraint::InsertionMax
            | Constraint::RiskAdvance => [1.0, 0.0],
            Constraint::RetractSpeedMax | Constraint::StrokeRetract | Constraint::InsertionMin => {
                [-1.0, 0.0]
            }
            Constraint::RotateSpeedPos => [0.0, 1.0],
            Constraint::RotateSpeedNeg => [0.0, -1.0],
            Constraint::CombinedPP => [1.0, 1.0],
            Constraint::CombinedPN => [1.0, -1.0],
            Constraint::CombinedNP => [-1.0, 1.0],
            Constraint::CombinedNN => [-1.0, -1.0],
        }
    }

    /// The snake_case name used in logs.
    pub const fn name(self) -> &'static str {
        match self {
            Constraint::InsertSpeedMax => "insert_speed_max",
            Constraint::RetractSpeedMax => "retract_speed_max",
            Constraint::StrokeAdvance => "stroke_advance",
            Constraint::StrokeRetract => "stroke_retract",
            Constraint::InsertionMax => "insertion_max",
            Constraint::InsertionMin => "insertion_min",
            Constraint::RiskAdvance => "risk_advance",
            Constraint::RotateSpeedPos => "rotate_speed_pos",
            Constraint::RotateSpeedNeg => "rotate_speed_neg",
            Constraint::CombinedPP => "combined_pp",
            Constraint::CombinedPN => "combined_pn",
            Constraint::CombinedNP => "combined_np",
            Constraint::CombinedNN => "combined_nn",
        }
    }
}

/// A set of constraint rows (bit i = row i of [`Constraint::ALL`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ActiveSet(pub u16);

impl ActiveSet {
    /// Whether `c` is in the set.
    pub fn contains(self, c: Constraint) -> bool {
        self.0 & (1 << (c as u16)) != 0
    }
    /// Adds `c`.
    pub fn insert(&mut self, c: Constraint) {
        self.0 |= 1 << (c as u16);
    }
    /// Whether the set is empty.
    pub fn is_empty(self) -> bool {
        self.0 == 0
    }
    /// The rows in the set, in matrix order.
    pub fn iter(self) -> impl Iterator<Item = Constraint> {
        Constraint::ALL
            .into_iter()
            .filter(move |c| self.contains(*c))
    }
    /// The names of the rows in the set, comma-separated (empty string for none).
    pub fn names(self) -> String {
        self.iter()
            .map(Constraint::name)
            .collect::<Vec<_>>()
            .join(",")
    }
}

/// Filter configuration (`[safety.filter]` in the daemon's TOML). Every field is in physical units.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FilterConfig {
    /// Insertion speed limit (both directions), mm/s.
    pub insert_speed_max_mm_s: f64,
    /// Rotation speed limit, deg/s.
    pub rotate_speed_max_deg_s: f64,
    /// The wire is never inserted beyond this length, mm.
    pub max_inserted_mm: f64,
    /// The wire is never withdrawn below this length, mm.
    pub min_inserted_mm: f64,
    /// ξ at and below which the risk level is 0.
    pub xi_low: f64,
    /// ξ at and above which the risk level is 1.
    pub xi_high: f64,
    /// Combined classifier risk `1 − (1 − contact)(1 − p_retraction)` at and below which the level is 0.
    pub class_low: f64,
    /// Combined classifier risk at and above which the level is 1.
    pub class_high: f64,
    /// Largest advance per step at risk level 1, mm (0 forbids advancing; retraction stays allowed).
    pub advance_at_high_risk_mm: f64,
    /// `|a0| + |a1|` limit at risk level 1 (normalised units; 2 disables the coupling).
    pub combined_at_high_risk: f64,
    /// Feasibility tolerance of the independent check of the solver's answer (normalised units).
    pub check_tol: f64,
}

impl Default for FilterConfig {
    fn default() -> Self {
        Self {
            // The policy's training envelope: one full step (3 mm, 30°) per command, one command
            // per frame of the deployed camera (15 fps). The limits were 30 mm/s and 300°/s (a full
            // step per 100 ms), which cut every 15-fps command to two thirds of the policy's step,
            // a gap from training that cost perceived-state deployments a third of their successes
            // (session 14, docs/RESULTS.md).
            insert_speed_max_mm_s: 45.0,
            rotate_speed_max_deg_s: 450.0,
            max_inserted_mm: 500.0,
            min_inserted_mm: 4.0,
            xi_low: 0.5,
            xi_high: 0.9,
            class_low: 0.5,
            class_high: 0.9,
            advance_at_high_risk_mm: 0.0,
            combined_at_high_risk: 1.0,
            check_tol: 1e-6,
        }
    }
}

/// What the gait can execute this period (from its carriage positions, travel and regrip time).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StrokeLimits {
    /// Largest feasible advance, mm (≥ 0).
    pub advance_max_mm: f64,
    /// Largest feasible retraction, mm (≥ 0).
    pub retract_max_mm: f64,
}

impl StrokeLimits {
    /// No limit from the gait (a gait that can always regrip within the period).
    pub const UNLIMITED: StrokeLimits = StrokeLimits {
        advance_max_mm: f64::MAX / 4.0,
        retract_max_mm: f64::MAX / 4.0,
    };
}

/// The risk inputs available this step; any may be absent.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RiskSignals {
    /// ξ_t ∈ [0, 1] (the paper's risk indicator).
    pub xi: Option<f64>,
    /// Probability that the tip is in wall contact, [0, 1].
    pub contact: Option<f64>,
    /// The procedural classifier's p(retraction | o_t), [0, 1] (where the classifier runs).
    pub p_retraction: Option<f64>,
}

/// One step's filter input.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FilterInput {
    /// The policy's normalised action.
    pub action: [f64; 2],
    /// The current inserted length, mm.
    pub inserted_mm: f64,
    /// What the gait can stroke this period.
    pub stroke: StrokeLimits,
    /// Risk signals.
    pub risk: RiskSignals,
}

/// Why the filter holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum HoldCause {
    /// The constraint set is empty (e.g. outside the insertion bounds with no stroke to correct it).
    Infeasible,
    /// The solver did not converge or reported a numerical error.
    SolverFailed,
    /// The solver's answer failed the independent constraint check.
    CheckFailed,
}

/// The filter's decision for one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FilterDecision {
    /// Execute `action` (normalised; `modified` when it differs from the policy's).
    Act {
        /// The filtered normalised action.
        action: [f64; 2],
        /// Whether the QP moved the action.
        modified: bool,
    },
    /// Command no motion.
    Hold(HoldCause),
}

/// One step's filter output: the decision, the active constraints and the cost.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FilterOutput {
    /// Act or hold.
    pub decision: FilterDecision,
    /// Rows active at the answer (violated by the policy's action, for a hold).
    pub active: ActiveSet,
    /// The risk level r ∈ [0, 1] used for the risk rows.
    pub risk_level: f64,
    /// Interior-point iterations (0 when the policy's action was feasible).
    pub iterations: u32,
    /// Wall time of the filter call, µs.
    pub solve_us: f64,
}

impl FilterOutput {
    /// The commanded normalised action: the filtered one, or zero for a hold.
    pub fn action(&self) -> [f64; 2] {
        match self.decision {
            FilterDecision::Act { action, .. } => action,
            FilterDecision::Hold(_) => [0.0, 0.0],
        }
    }
}

/// A typed filter error (bad configuration or bad input; the caller holds).
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum FilterError {
    /// A configuration or input value is not finite.
    #[error("safety filter: {field} is not finite ({value})")]
    NonFinite {
        /// The field.
        field: &'static str,
        /// The value.
        value: f64,
    },
    /// A configuration or input value is out of its range.
    #[error("safety filter: {field} = {value} is out of range (expected {expected})")]
    OutOfRange {
        /// The field.
        field: &'static str,
        /// The value.
        value: f64,
        /// The allowed range.
        expected: &'static str,
    },
    /// clarabel refused the problem set-up.
    #[error("safety filter: solver set-up failed: {0}")]
    Solver(String),
}

fn finite(field: &'static str, v: f64) -> Result<f64, FilterError> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(FilterError::NonFinite { field, value: v })
    }
}

fn in_range(
    field: &'static str,
    v: f64,
    lo: f64,
    hi: f64,
    expected: &'static str,
) -> Result<f64, FilterError> {
    finite(field, v)?;
    if v < lo || v > hi {
        return Err(FilterError::OutOfRange {
            field,
            value: v,
            expected,
        });
    }
    Ok(v)
}

/// Linear ramp: 0 at or below `lo`, 1 at or above `hi`.
fn ramp(v: f64, lo: f64, hi: f64) -> f64 {
    ((v - lo) / (hi - lo)).clamp(0.0, 1.0)
}

/// The QP safety filter. Built once; each [`SafetyFilter::filter`] call updates `q` and `b` in the
/// solver and re-solves (no new solver set-up per step).
pub struct SafetyFilter {
    cfg: FilterConfig,
    max_translate_mm: f64,
    max_rotate_deg: f64,
    period_s: f64,
    solver: DefaultSolver<f64>,
    b: [f64; N_ROWS],
    q_buf: Vec<f64>,
    b_buf: Vec<f64>,
}

impl std::fmt::Debug for SafetyFilter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SafetyFilter")
            .field("cfg", &self.cfg)
            .field("max_translate_mm", &self.max_translate_mm)
            .field("max_rotate_deg", &self.max_rotate_deg)
            .field("period_s", &self.period_s)
            .finish_non_exhaustive()
    }
}

/// A bound standing for "no limit" in normalised units (clarabel needs finite `b` without presolve).
const FREE: f64 = 1e6;

impl SafetyFilter {
    /// A filter for a policy with the given action scale, run at `period_s` per control step.
    pub fn new(
        cfg: FilterConfig,
        max_translate_mm: f64,
        max_rotate_deg: f64,
        period_s: f64,
    ) -> Result<Self, FilterError> {
        in_range(
            "max_translate_mm",
            max_translate_mm,
            f64::MIN_POSITIVE,
            1e6,
            "(0, 1e6]",
        )?;
        in_range(
            "max_rotate_deg",
            max_rotate_deg,
            f64::MIN_POSITIVE,
            1e6,
            "(0, 1e6]",
        )?;
        in_range("period_s", period_s, f64::MIN_POSITIVE, 60.0, "(0, 60]")?;
        in_range(
            "insert_speed_max_mm_s",
            cfg.insert_speed_max_mm_s,
            0.0,
            1e6,
            "[0, 1e6]",
        )?;
        in_range(
            "rotate_speed_max_deg_s",
            cfg.rotate_speed_max_deg_s,
            0.0,
            1e7,
            "[0, 1e7]",
        )?;
        finite("max_inserted_mm", cfg.max_inserted_mm)?;
        finite("min_inserted_mm", cfg.min_inserted_mm)?;
        if cfg.min_inserted_mm > cfg.max_inserted_mm {
            return Err(FilterError::OutOfRange {
                field: "min_inserted_mm",
                value: cfg.min_inserted_mm,
                expected: "<= max_inserted_mm",
            });
        }
        in_range("xi_low", cfg.xi_low, 0.0, 1.0, "[0, 1]")?;
        in_range("xi_high", cfg.xi_high, 0.0, 1.0, "[0, 1]")?;
        in_range("class_low", cfg.class_low, 0.0, 1.0, "[0, 1]")?;
        in_range("class_high", cfg.class_high, 0.0, 1.0, "[0, 1]")?;
        if cfg.xi_high <= cfg.xi_low {
            return Err(FilterError::OutOfRange {
                field: "xi_high",
                value: cfg.xi_high,
                expected: "> xi_low",
            });
        }
        if cfg.class_high <= cfg.class_low {
            return Err(FilterError::OutOfRange {
                field: "class_high",
                value: cfg.class_high,
                expected: "> class_low",
            });
        }
        in_range(
            "advance_at_high_risk_mm",
            cfg.advance_at_high_risk_mm,
            0.0,
            1e6,
            "[0, 1e6]",
        )?;
        in_range(
            "combined_at_high_risk",
            cfg.combined_at_high_risk,
            0.0,
            2.0,
            "[0, 2]",
        )?;
        in_range("check_tol", cfg.check_tol, 0.0, 1e-2, "[0, 1e-2]")?;

        let p = CscMatrix::<f64>::identity(2);
        let mut rows = Vec::with_capacity(N_ROWS);
        for c in Constraint::ALL {
            rows.push(c.row());
        }
        // Column-major CSC with every ±1 and every structural zero kept, so that data updates stay allowed.
        let mut colptr = vec![0usize];
        let mut rowval = Vec::new();
        let mut nzval = Vec::new();
        for col in 0..2 {
            for (i, r) in rows.iter().enumerate() {
                let v = r.get(col).copied().unwrap_or(0.0);
                if v != 0.0 {
                    rowval.push(i);
                    nzval.push(v);
                }
            }
            colptr.push(rowval.len());
        }
        let a = CscMatrix::new(N_ROWS, 2, colptr, rowval, nzval);
        let b = [FREE; N_ROWS];
        let q = [0.0; 2];
        let settings = DefaultSettingsBuilder::default()
            .verbose(false)
            .presolve_enable(false)
            .input_sparse_dropzeros(false)
            .max_iter(50)
            .tol_gap_abs(1e-10)
            .tol_gap_rel(1e-10)
            .tol_feas(1e-10)
            .build()
            .map_err(|e| FilterError::Solver(e.to_string()))?;
        let cones = [NonnegativeConeT(N_ROWS)];
        let solver = DefaultSolver::new(&p, &q, &a, &b, &cones, settings)
            .map_err(|e| FilterError::Solver(e.to_string()))?;
        Ok(Self {
            cfg,
            max_translate_mm,
            max_rotate_deg,
            period_s,
            solver,
            b,
            q_buf: q.to_vec(),
            b_buf: b.to_vec(),
        })
    }

    /// The configuration.
    pub fn config(&self) -> &FilterConfig {
        &self.cfg
    }

    /// The risk level r ∈ [0, 1] from the available signals (0 when none is given): the larger of
    /// the ξ ramp and the ramp of `1 − (1 − contact)(1 − p_retraction)`.
    pub fn risk_level(&self, risk: &RiskSignals) -> Result<f64, FilterError> {
        let mut r: f64 = 0.0;
        if let Some(xi) = risk.xi {
            in_range("risk.xi", xi, 0.0, 1.0, "[0, 1]")?;
            r = r.max(ramp(xi, self.cfg.xi_low, self.cfg.xi_high));
        }
        let contact = match risk.contact {
            Some(c) => Some(in_range("risk.contact", c, 0.0, 1.0, "[0, 1]")?),
            None => None,
        };
        let p_ret = match risk.p_retraction {
            Some(p) => Some(in_range("risk.p_retraction", p, 0.0, 1.0, "[0, 1]")?),
            None => None,
        };
        if contact.is_some() || p_ret.is_some() {
            let c = contact.unwrap_or(0.0);
            let p = p_ret.unwrap_or(0.0);
            let combined = 1.0 - (1.0 - c) * (1.0 - p);
            r = r.max(ramp(combined, self.cfg.class_low, self.cfg.class_high));
        }
        Ok(r)
    }

    /// The right-hand sides `b` (normalised units) for this step.
    fn bounds(&self, input: &FilterInput, r: f64) -> [f64; N_ROWS] {
        let t = self.max_translate_mm;
        let rot = self.max_rotate_deg;
        let cap = |v: f64| v.min(FREE);
        let ins_speed = cap(self.cfg.insert_speed_max_mm_s * self.period_s / t);
        let rot_speed = cap(self.cfg.rotate_speed_max_deg_s * self.period_s / rot);
        let full_advance = ins_speed;
        let high_risk_advance = self.cfg.advance_at_high_risk_mm / t;
        let risk_advance = cap(full_advance + (high_risk_advance - full_advance) * r);
        let combined = 2.0 + (self.cfg.combined_at_high_risk - 2.0) * r;
        let mut b = [0.0; N_ROWS];
        for (bi, c) in b.iter_mut().zip(Constraint::ALL) {
            *bi = match c {
                Constraint::InsertSpeedMax | Constraint::RetractSpeedMax => ins_speed,
                Constraint::StrokeAdvance => cap(input.stroke.advance_max_mm / t),
                Constraint::StrokeRetract => cap(input.stroke.retract_max_mm / t),
                Constraint::InsertionMax => {
                    cap((self.cfg.max_inserted_mm - input.inserted_mm) / t).max(-FREE)
                }
                Constraint::InsertionMin => {
                    cap((input.inserted_mm - self.cfg.min_inserted_mm) / t).max(-FREE)
                }
                Constraint::RiskAdvance => risk_advance,
                Constraint::RotateSpeedPos | Constraint::RotateSpeedNeg => rot_speed,
                Constraint::CombinedPP
                | Constraint::CombinedPN
                | Constraint::CombinedNP
                | Constraint::CombinedNN => combined,
            };
        }
        b
    }

    fn violated(b: &[f64; N_ROWS], x: [f64; 2], tol: f64) -> ActiveSet {
        let mut set = ActiveSet::default();
        for (c, &bi) in Constraint::ALL.into_iter().zip(b) {
            let row = c.row();
            if row[0] * x[0] + row[1] * x[1] > bi + tol {
                set.insert(c);
            }
        }
        set
    }

    /// Filters one step's action. Errors only on non-finite or out-of-range input (the caller holds
    /// and logs the typed reason); every other failure is a [`FilterDecision::Hold`].
    pub fn filter(&mut self, input: &FilterInput) -> Result<FilterOutput, FilterError> {
        let started = Instant::now();
        let a_pol = [
            finite("action[0]", input.action[0])?,
            finite("action[1]", input.action[1])?,
        ];
        finite("inserted_mm", input.inserted_mm)?;
        in_range(
            "stroke.advance_max_mm",
            input.stroke.advance_max_mm,
            0.0,
            f64::MAX,
            ">= 0",
        )?;
        in_range(
            "stroke.retract_max_mm",
            input.stroke.retract_max_mm,
            0.0,
            f64::MAX,
            ">= 0",
        )?;
        let r = self.risk_level(&input.risk)?;
        self.b = self.bounds(input, r);
        let tol = self.cfg.check_tol;
        let elapsed_us = |s: Instant| s.elapsed().as_secs_f64() * 1e6;

        // The nearest feasible point to a feasible point is itself: no solve needed.
        if Self::violated(&self.b, a_pol, 0.0).is_empty() {
            return Ok(FilterOutput {
                decision: FilterDecision::Act {
                    action: a_pol,
                    modified: false,
                },
                active: ActiveSet::default(),
                risk_level: r,
                iterations: 0,
                solve_us: elapsed_us(started),
            });
        }
        let policy_violates = Self::violated(&self.b, a_pol, 0.0);

        // clarabel's update takes a Vec: the two are allocated once and overwritten here.
        self.q_buf.clear();
        self.q_buf.extend_from_slice(&[-a_pol[0], -a_pol[1]]);
        self.b_buf.clear();
        self.b_buf.extend_from_slice(&self.b);
        if self.solver.update_q(&self.q_buf).is_err() || self.solver.update_b(&self.b_buf).is_err()
        {
            return Ok(self.hold(HoldCause::SolverFailed, policy_violates, r, 0, started));
        }
        self.solver.solve();
        let sol = &self.solver.solution;
        let iterations = sol.iterations;
        match sol.status {
            SolverStatus::Solved | SolverStatus::AlmostSolved => {}
            SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
                return Ok(self.hold(
                    HoldCause::Infeasible,
                    policy_violates,
                    r,
                    iterations,
                    started,
                ));
            }
            _ => {
                return Ok(self.hold(
                    HoldCause::SolverFailed,
                    policy_violates,
                    r,
                    iterations,
                    started,
                ));
            }
        }
        let (Some(&x0), Some(&x1)) = (sol.x.first(), sol.x.get(1)) else {
            return Ok(self.hold(
                HoldCause::SolverFailed,
                policy_violates,
                r,
                iterations,
                started,
            ));
        };
        let x = [x0, x1];
        if !x0.is_finite() || !x1.is_finite() || !Self::violated(&self.b, x, tol).is_empty() {
            return Ok(self.hold(
                HoldCause::CheckFailed,
                policy_violates,
                r,
                iterations,
                started,
            ));
        }
        // Active rows: tight at the answer (slack within the check tolerance, scaled by |b|).
        let mut active = ActiveSet::default();
        for (c, &bi) in Constraint::ALL.into_iter().zip(&self.b) {
            let row = c.row();
            let slack = bi - (row[0] * x[0] + row[1] * x[1]);
            if slack <= 1e-6 * (1.0 + bi.abs()) {
                active.insert(c);
            }
        }
        Ok(FilterOutput {
            decision: FilterDecision::Act {
                action: x,
                modified: true,
            },
            active,
            risk_level: r,
            iterations,
            solve_us: elapsed_us(started),
        })
    }

    fn hold(
        &self,
        cause: HoldCause,
        violated: ActiveSet,
        r: f64,
        iterations: u32,
        started: Instant,
    ) -> FilterOutput {
        FilterOutput {
            decision: FilterDecision::Hold(cause),
            active: violated,
            risk_level: r,
            iterations,
            solve_us: started.elapsed().as_secs_f64() * 1e6,
        }
    }

    /// Converts a normalised action to (Δinsert mm, Δrotate deg).
    pub fn to_physical(&self, action: [f64; 2]) -> [f64; 2] {
        [
            action[0] * self.max_translate_mm,
            action[1] * self.max_rotate_deg,
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn box_only() -> FilterConfig {
        FilterConfig {
            combined_at_high_risk: 2.0,
            ..FilterConfig::default()
        }
    }

    fn free_input(action: [f64; 2]) -> FilterInput {
        FilterInput {
            action,
            inserted_mm: 100.0,
            stroke: StrokeLimits::UNLIMITED,
            risk: RiskSignals::default(),
        }
    }

    #[test]
    fn feasible_action_passes_unchanged() {
        let mut f = SafetyFilter::new(FilterConfig::default(), 3.0, 30.0, 0.1).unwrap();
        let out = f.filter(&free_input([0.3, -0.7])).unwrap();
        assert_eq!(
            out.decision,
            FilterDecision::Act {
                action: [0.3, -0.7],
                modified: false
            }
        );
        assert!(out.active.is_empty());
        assert_eq!(out.iterations, 0);
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(200))]
        /// Box constraints only: the QP's answer is the analytic projection (componentwise clamp).
        #[test]
        fn box_constraints_give_the_analytic_projection(
            a0 in -4.0f64..4.0, a1 in -4.0f64..4.0,
            adv in 0.0f64..4.0, ret in 0.0f64..4.0,
            speed in 1.0f64..30.0, rot_speed in 10.0f64..300.0,
        ) {
            let cfg = FilterConfig { insert_speed_max_mm_s: speed, rotate_speed_max_deg_s: rot_speed, ..box_only() };
            let mut f = SafetyFilter::new(cfg, 3.0, 30.0, 0.1).unwrap();
            let input = FilterInput {
                action: [a0, a1],
                inserted_mm: 100.0,
                stroke: StrokeLimits { advance_max_mm: adv, retract_max_mm: ret },
                risk: RiskSignals::default(),
            };
            let out = f.filter(&input).unwrap();
            let hi0 = (speed * 0.1 / 3.0).min(adv / 3.0);
            let lo0 = -(speed * 0.1 / 3.0).min(ret / 3.0);
            let l1 = rot_speed * 0.1 / 30.0;
            let want = [a0.clamp(lo0, hi0), a1.clamp(-l1, l1)];
            let got = out.action();
            // Within the interior-point solver's accuracy: 1e-6 failed once by 7e-6 (session 6) on
            // a box of near-zero width, where the IPM's answer sits a few µ inside the bound.
            prop_assert!((got[0] - want[0]).abs() < 2e-5, "a0 {} vs {}", got[0], want[0]);
            prop_assert!((got[1] - want[1]).abs() < 2e-5, "a1 {} vs {}", got[1], want[1]);
            // The rows binding in the analytic answer are reported active.
            if a0 > hi0 + 1e-6 {
                prop_assert!(out.active.contains(Constraint::InsertSpeedMax) || out.active.contains(Constraint::StrokeAdvance));
            }
            if a1 > l1 + 1e-6 {
                prop_assert!(out.active.contains(Constraint::RotateSpeedPos));
            }
            if a1 < -l1 - 1e-6 {
                prop_assert!(out.active.contains(Constraint::RotateSpeedNeg));
            }
        }

        /// With the coupling row active, the answer is the Euclidean projection onto the
        /// (convex) feasible polygon: feasible, and no feasible grid point is closer.
        #[test]
        fn coupled_answer_is_the_nearest_feasible_point(a0 in -2.0f64..2.0, a1 in -2.0f64..2.0, xi in 0.0f64..1.0) {
            let mut f = SafetyFilter::new(FilterConfig::default(), 3.0, 30.0, 0.1).unwrap();
            let input = FilterInput { action: [a0, a1], risk: RiskSignals { xi: Some(xi), ..RiskSignals::default() }, ..free_input([a0, a1]) };
            let out = f.filter(&input).unwrap();
            let x = out.action();
            let b = f.b;
            prop_assert!(SafetyFilter::violated(&b, x, 1e-6).is_empty());
            let d = |p: [f64; 2]| (p[0] - a0).powi(2) + (p[1] - a1).powi(2);
            let n = 80;
            for i in 0..=n {
                for j in 0..=n {
                    let p = [-1.0 + 2.0 * f64::from(i) / f64::from(n), -1.0 + 2.0 * f64::from(j) / f64::from(n)];
                    if SafetyFilter::violated(&b, p, 0.0).is_empty() {
                        prop_assert!(d(x) <= d(p) + 1e-6, "grid point {:?} closer than {:?}", p, x);
                    }
                }
            }
        }
    }

    #[test]
    fn infeasible_problem_means_hold() {
        // Beyond the insertion limit and the gait cannot retract this period: no admissible action.
        let mut f = SafetyFilter::new(FilterConfig::default(), 3.0, 30.0, 0.1).unwrap();
        let input = FilterInput {
            action: [0.5, 0.0],
            inserted_mm: 510.0,
            stroke: StrokeLimits {
                advance_max_mm: 3.0,
                retract_max_mm: 0.0,
            },
            risk: RiskSignals::default(),
        };
        let out = f.filter(&input).unwrap();
        assert_eq!(out.decision, FilterDecision::Hold(HoldCause::Infeasible));
        assert_eq!(out.action(), [0.0, 0.0]);
        assert!(out.active.contains(Constraint::InsertionMax));
    }

    #[test]
    fn past_the_insertion_limit_with_stroke_available_retracts() {
        let mut f = SafetyFilter::new(FilterConfig::default(), 3.0, 30.0, 0.1).unwrap();
        let input = FilterInput {
            action: [0.5, 0.0],
            inserted_mm: 501.5,
            ..free_input([0.5, 0.0])
        };
        let out = f.filter(&input).unwrap();
        let a = out.action();
        assert!((a[0] - (-0.5)).abs() < 1e-6, "{a:?}");
        assert!(out.active.contains(Constraint::InsertionMax));
    }

    #[test]
    fn high_risk_forbids_advancing_but_allows_retraction() {
        let mut f = SafetyFilter::new(FilterConfig::default(), 3.0, 30.0, 0.1).unwrap();
        let risk = RiskSignals {
            xi: Some(0.95),
            ..RiskSignals::default()
        };
        let adv = f
            .filter(&FilterInput {
                risk,
                ..free_input([0.8, 0.0])
            })
            .unwrap();
        assert!(adv.action()[0].abs() < 1e-6, "{:?}", adv.action());
        assert!(adv.active.contains(Constraint::RiskAdvance));
        assert!((adv.risk_level - 1.0).abs() < 1e-12);
        let ret = f
            .filter(&FilterInput {
                risk,
                ..free_input([-0.8, 0.0])
            })
            .unwrap();
        assert_eq!(ret.action(), [-0.8, 0.0]);
        // Push and twist together are limited at high risk: |a0| + |a1| <= 1.
        let both = f
            .filter(&FilterInput {
                risk,
                ..free_input([-0.8, 0.8])
            })
            .unwrap();
        let a = both.action();
        assert!(
            (a[0] + 0.5).abs() < 1e-6 && (a[1] - 0.5).abs() < 1e-6,
            "{a:?}"
        );
        assert!(both.active.contains(Constraint::CombinedNP));
    }

    #[test]
    fn risk_from_contact_and_retraction_probability() {
        let f = SafetyFilter::new(FilterConfig::default(), 3.0, 30.0, 0.1).unwrap();
        let none = f.risk_level(&RiskSignals::default()).unwrap();
        assert_eq!(none, 0.0);
        let r = f
            .risk_level(&RiskSignals {
                contact: Some(0.5),
                p_retraction: Some(0.6),
                ..RiskSignals::default()
            })
            .unwrap();
        // 1 - 0.5 * 0.4 = 0.8 -> (0.8 - 0.5) / 0.4 = 0.75
        assert!((r - 0.75).abs() < 1e-12, "{r}");
        let moderate = f
            .risk_level(&RiskSignals {
                xi: Some(0.7),
                contact: Some(0.0),
                p_retraction: Some(0.0),
            })
            .unwrap();
        assert!((moderate - 0.5).abs() < 1e-12);
    }

    #[test]
    fn non_finite_input_is_a_typed_error() {
        let mut f = SafetyFilter::new(FilterConfig::default(), 3.0, 30.0, 0.1).unwrap();
        let e = f.filter(&free_input([f64::NAN, 0.0])).unwrap_err();
        assert!(matches!(
            e,
            FilterError::NonFinite {
                field: "action[0]",
                ..
            }
        ));
        let e = f
            .filter(&FilterInput {
                risk: RiskSignals {
                    xi: Some(f64::INFINITY),
                    ..RiskSignals::default()
                },
                ..free_input([0.0, 0.0])
            })
            .unwrap_err();
        assert!(matches!(
            e,
            FilterError::NonFinite {
                field: "risk.xi",
                ..
            }
        ));
        let e = f
            .filter(&FilterInput {
                risk: RiskSignals {
                    p_retraction: Some(1.5),
                    ..RiskSignals::default()
                },
                ..free_input([0.0, 0.0])
            })
            .unwrap_err();
        assert!(matches!(
            e,
            FilterError::OutOfRange {
                field: "risk.p_retraction",
                ..
            }
        ));
    }

    #[test]
    fn bad_config_is_refused() {
        let cfg = FilterConfig {
            xi_high: 0.2,
            ..FilterConfig::default()
        };
        assert!(matches!(
            SafetyFilter::new(cfg, 3.0, 30.0, 0.1),
            Err(FilterError::OutOfRange {
                field: "xi_high",
                ..
            })
        ));
        assert!(SafetyFilter::new(FilterConfig::default(), 0.0, 30.0, 0.1).is_err());
        assert!(SafetyFilter::new(FilterConfig::default(), 3.0, 30.0, f64::NAN).is_err());
    }

    #[test]
    fn repeated_solves_reuse_the_solver() {
        // Alternate feasible / infeasible / clipped steps on one filter: each answer matches a fresh filter.
        let mut f = SafetyFilter::new(FilterConfig::default(), 3.0, 30.0, 0.1).unwrap();
        let inputs = [
            free_input([2.0, 0.0]),
            FilterInput {
                inserted_mm: 510.0,
                stroke: StrokeLimits {
                    advance_max_mm: 1.0,
                    retract_max_mm: 0.0,
                },
                ..free_input([1.0, 0.0])
            },
            free_input([0.5, 3.0]),
            free_input([-0.2, 0.1]),
        ];
        for input in inputs {
            let got = f.filter(&input).unwrap();
            let mut fresh = SafetyFilter::new(FilterConfig::default(), 3.0, 30.0, 0.1).unwrap();
            let want = fresh.filter(&input).unwrap();
            assert_eq!(got.decision.clone_kind(), want.decision.clone_kind());
            let (g, w) = (got.action(), want.action());
            assert!((g[0] - w[0]).abs() < 1e-6 && (g[1] - w[1]).abs() < 1e-6);
        }
    }

    impl FilterDecision {
        fn clone_kind(&self) -> u8 {
            match self {
                FilterDecision::Act {
                    modified: false, ..
                } => 0,
                FilterDecision::Act { modified: true, .. } => 1,
                FilterDecision::Hold(_) => 2,
            }
        }
    }
}
