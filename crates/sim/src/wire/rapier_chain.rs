//! Rapier rigid-chain baseline: a chain of rapier3d capsules connected by impulse joints, behind the
//! same [`WireModel`] trait as the default [`super::CosseratWire`].
//!
//! * Each rod segment (`cfg.segment_mm` long, `cfg.radius_mm` radius) is a dynamic rigid body with
//!   a capsule collider along its local x axis, which points toward the tip. Consecutive capsules
//!   are joined at their shared node by a generic impulse joint whose linear axes are locked
//!   (spherical) and whose three angular axes carry force-based position motors targeting the
//!   joint's rest orientation: stiffness EI(σ)/l about the two bending axes (`cfg.ei_at`, so the tip
//!   is softer) and GJ/l about the twist axis. The pre-shaped tip is the joints' rest orientation:
//!   the joint at material coordinate σ from the tip is bent about local z by
//!   `cfg.preshape_angle_between(σ − l/2, σ + l/2)`.
//! * The proximal capsule is a position-based kinematic body on the insertion axis, pushed along it
//!   by the inserted length and rotated about it by the accumulated rotation. Its distal end lies
//!   between 0.5 and 1.5 segments inside the insertion point, so the last edge of the node list has
//!   the same range of lengths as in the Cosserat model. When it moves past 1.5 segments it turns
//!   dynamic and a new kinematic capsule is added behind it; when it withdraws below 0.5 segments
//!   it is removed and the last dynamic capsule becomes the kinematic one. Only the inserted length
//!   exists.
//! * Lumen contact (the choice made here): **no wall collider**. After every rapier step each
//!   dynamic capsule's two end nodes are queried with [`Lumen::query_local`] (topology-preserving,
//!   host tracked per node) and the capsule is moved back inside (both ends projected, pose rebuilt
//!   from the projected ends); the outward normal velocity at the contact is removed and Coulomb
//!   friction (`cfg.friction`) reduces the tangential velocity by at most μ times the normal
//!   velocity change. The wall force on a node is the corrective impulse over dt. This is robust
//!   (no tunnelling by construction) and avoids the trimesh contacts that went NaN before.
//! * Units inside rapier: millimetres, seconds, and masses in tonnes, so that forces are newtons and
//!   torques N·mm. Masses are scaled (the real wire's inertia is negligible and would need
//!   microsecond steps): each capsule's mass is chosen so that a shaft bending joint oscillates at
//!   about half a step's period, which keeps the chain close to quasi-static within an actuation.
//!   Gravity is off (a horizontal phantom, neutral buoyancy); bodies and motors are damped so the
//!   chain settles. The rapier world's origin is the insertion point (f32 precision); positions are
//!   converted to f64 at the boundary.
//! * Deterministic: rapier runs single-threaded (its `parallel` feature is not enabled), and a deep
//!   copy clones every rapier set (the pipeline holds only workspace and is created afresh).

use super::WireModel;
use super::config::{SolverConfig, WireConfig};
use crate::SimError;
use crate::lumen::Lumen;
use nalgebra::Vector3;
use rapier3d::prelude::{
    CCDSolver, ColliderBuilder, ColliderSet, DefaultBroadPhase, GenericJointBuilder,
    ImpulseJointHandle, ImpulseJointSet, IntegrationParameters, InteractionGroups, IslandManager,
    JointAxesMask, JointAxis, MotorModel, MultibodyJointSet, NarrowPhase, PhysicsPipeline, Pose,
    RigidBodyBuilder, RigidBodyHandle, RigidBodySet, RigidBodyType, Rotation, SoftBodySet, Vector,
};

/// Simulated time of one rapier step, s.
const DT_S: f32 = 1e-3;
/// Shaft bending joint frequency times dt (sets the scaled segment mass).
const OMEGA_DT: f32 = 10.0;
/// Motor damping ratio of the joints.
const MOTOR_ZETA: f32 = 1.0;
/// Body damping (linear and angular), 1/s.
const BODY_DAMPING_PER_S: f32 = 50.0;
/// Solver iterations per rapier step.
const SOLVER_ITERATIONS: usize = 8;

/// The rapier state that is deep-copied.
#[derive(Clone)]
struct World {
    bodies: RigidBodySet,
    colliders: ColliderSet,
    joints: ImpulseJointSet,
    multibody: MultibodyJointSet,
    soft: SoftBodySet,
    islands: IslandManager,
    broad: DefaultBroadPhase,
    narrow: NarrowPhase,
    ccd: CCDSolver,
    params: IntegrationParameters,
}

impl World {
    fn new() -> Self {
        let mut params = IntegrationParameters {
            dt: DT_S,
            num_solver_iterations: SOLVER_ITERATIONS,
            length_unit: 1.0,
            ..Default::default()
        };
        params.normalized_max_corrective_velocity = f32::MAX;
        params.normalized_max_linear_velocity = 1e6;
        Self {
            bodies: RigidBodySet::new(),
            colliders: ColliderSet::new(),
            joints: ImpulseJointSet::new(),
            multibody: MultibodyJointSet::new(),
            soft: SoftBodySet::default(),
            islands: IslandManager::new(),
            broad: DefaultBroadPhase::default(),
            narrow: NarrowPhase::new(),
            ccd: CCDSolver::new(),
            params,
        }
    }
}

/// Rapier chain of capsules (the baseline model).
pub struct RapierWire {
    cfg: WireConfig,
    solver: SolverConfig,
    world: World,
    pipeline: PhysicsPipeline,
    /// Bodies tip first; the last one is the kinematic proximal capsule.
    chain: Vec<RigidBodyHandle>,
    /// Joint k joins `chain[k]` (distal) and `chain[k + 1]` (proximal).
    joints: Vec<ImpulseJointHandle>,
    /// Insertion point in the world (the rapier origin), mm.
    base: Vector3<f64>,
    /// Insertion direction (unit).
    dir: Vector3<f64>,
    /// A unit vector perpendicular to `dir` (the kinematic body's local y at zero rotation).
    u_base: Vector3<f64>,
    inserted_mm: f64,
    theta: f64,
    /// Distance of the kinematic capsule's distal end from the insertion point along `dir`, mm.
    kin_end_mm: f64,
    segment_mass: f32,
    tip_load: Vector3<f64>,
    nodes: Vec<Vector3<f64>>,
    forces: Vec<f64>,
    hosts: Vec<u32>,
    bend_dir: Vector3<f64>,
}

impl Clone for RapierWire {
    fn clone(&self) -> Self {
        Self {
            cfg: self.cfg.clone(),
            solver: self.solver.clone(),
            world: self.world.clone(),
            pipeline: PhysicsPipeline::new(),
            chain: self.chain.clone(),
            joints: self.joints.clone(),
            base: self.base,
            dir: self.dir,
            u_base: self.u_base,
            inserted_mm: self.inserted_mm,
            theta: self.theta,
            kin_end_mm: self.kin_end_mm,
            segment_mass: self.segment_mass,
            tip_load: self.tip_load,
            nodes: self.nodes.clone(),
            forces: self.forces.clone(),
            hosts: self.hosts.clone(),
            bend_dir: self.bend_dir,
        }
    }
}

#[inline]
fn to_glam(v: &Vector3<f64>) -> Vector {
    Vector::new(v.x as f32, v.y as f32, v.z as f32)
}

#[inline]
fn to_na(v: Vector) -> Vector3<f64> {
    Vector3::new(f64::from(v.x), f64::from(v.y), f64::from(v.z))
}

fn any_perpendicular(d: &Vector3<f64>) -> Vector3<f64> {
    let a = if d.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let p = a - d * d.dot(&a);
    p.try_normalize(1e-12).unwrap_or_else(Vector3::z)
}

impl RapierWire {
    /// A wire with no inserted length; call [`WireModel::reset`] before use.
    pub fn new(cfg: WireConfig, solver: SolverConfig) -> Self {
        Self {
            cfg,
            solver,
            world: World::new(),
            pipeline: PhysicsPipeline::new(),
            chain: Vec::new(),
            joints: Vec::new(),
            base: Vector3::zeros(),
            dir: Vector3::x(),
            u_base: Vector3::y(),
            inserted_mm: 0.0,
            theta: 0.0,
            kin_end_mm: 0.0,
            segment_mass: 1.0,
            tip_load: Vector3::zeros(),
            nodes: Vec::new(),
            forces: Vec::new(),
            hosts: Vec::new(),
            bend_dir: Vector3::y(),
        }
    }

    fn seg(&self) -> f64 {
        self.cfg.segment_mm
    }

    /// Number of rigid bodies (dynamic capsules plus the kinematic one).
    pub fn body_count(&self) -> usize {
        self.chain.len()
    }

    /// Rotation of the kinematic body: local x to `dir`, local y to `u_base` turned by `theta`.
    fn kinematic_rotation(&self) -> Rotation {
        let d = to_glam(&self.dir);
        let u = to_glam(&self.u_base);
        let align = Rotation::from_rotation_arc(Vector::X, d);
        // Twist so that the local y lands on u_base, then the accumulated rotation.
        let y_now = align * Vector::Y;
        let twist0 = signed_angle(y_now, u, d);
        (Rotation::from_axis_angle(d, self.theta as f32 + twist0) * align).normalize()
    }

    /// Pose of the kinematic capsule with its distal end `end_mm` along the axis.
    fn kinematic_pose(&self, end_mm: f64) -> Pose {
        let half = 0.5 * self.seg();
        let centre = self.dir * (end_mm - half);
        Pose::from_parts(to_glam(&centre), self.kinematic_rotation())
    }

    fn half_len(&self) -> f32 {
        (0.5 * self.seg()) as f32
    }

    /// Inserts a capsule body.
    fn add_body(&mut self, body_type: RigidBodyType, pose: Pose) -> RigidBodyHandle {
        let damping = BODY_DAMPING_PER_S;
        let rb = RigidBodyBuilder::new(body_type)
            .pose(pose)
            .linear_damping(damping)
            .angular_damping(damping)
            .gravity_scale(0.0)
            .can_sleep(false)
            .build();
        let h = self.world.bodies.insert(rb);
        let col = ColliderBuilder::capsule_x(self.half_len(), self.cfg.radius_mm as f32)
            .mass(self.segment_mass)
            .collision_groups(InteractionGroups::none())
            .build();
        self.world
            .colliders
            .insert_with_parent(col, h, &mut self.world.bodies);
        h
    }

    /// Joins `distal` (body k) and `proximal` (body k+1) at node k+1.
    fn add_joint(
        &mut self,
        k: usize,
        distal: RigidBodyHandle,
        proximal: RigidBodyHandle,
    ) -> ImpulseJointHandle {
        let l = self.seg();
        let sigma = (k + 1) as f64 * l;
        let rest = self
            .cfg
            .preshape_angle_between(sigma - 0.5 * l, sigma + 0.5 * l) as f32;
        let k_bend = (self.cfg.ei_at(sigma) / l) as f32;
        let k_twist = (self.cfg.torsion_gj_nmm2 / l) as f32;
        let inertia = self.bend_inertia();
        let damp = |k: f32| 2.0 * MOTOR_ZETA * (k * inertia).sqrt();
        let h = self.half_len();
        let frame1 = Pose::from_parts(Vector::new(h, 0.0, 0.0), Rotation::IDENTITY);
        let frame2 = Pose::from_parts(
            Vector::new(-h, 0.0, 0.0),
            Rotation::from_axis_angle(Vector::Z, -rest),
        );
        let joint = GenericJointBuilder::new(JointAxesMask::LOCKED_SPHERICAL_AXES)
            .local_frame1(frame1)
            .local_frame2(frame2)
            .contacts_enabled(false)
            .motor_model(JointAxis::AngX, MotorModel::ForceBased)
            .motor_model(JointAxis::AngY, MotorModel::ForceBased)
            .motor_model(JointAxis::AngZ, MotorModel::ForceBased)
            .motor_position(JointAxis::AngX, 0.0, k_twist, damp(k_twist))
            .motor_position(JointAxis::AngY, 0.0, k_bend, damp(k_bend))
            .motor_position(JointAxis::AngZ, 0.0, k_bend, damp(k_bend))
            .build();
        self.world.joints.insert(proximal, distal, joint, true)
    }

    /// Bending moment of inertia of one capsule about its centre (from the scaled mass), t·mm².
    fn bend_inertia(&self) -> f32 {
        let l = self.seg() as f32;
        self.segment_mass * l * l / 12.0
    }

    /// Adds or removes capsules at the proximal end so the kinematic capsule's distal end stays within
    /// [0.5, 1.5) segments of the insertion point.
    fn update_topology(&mut self) {
        let l = self.seg();
        loop {
            if self.kin_end_mm >= 1.5 * l {
                let Some(&kin) = self.chain.last() else {
                    return;
                };
                if let Some(b) = self.world.bodies.get_mut(kin) {
                    b.set_body_type(RigidBodyType::Dynamic, true);
                }
                self.kin_end_mm -= l;
                let pose = self.kinematic_pose(self.kin_end_mm);
                let new_kin = self.add_body(RigidBodyType::KinematicPositionBased, pose);
                let k = self.chain.len() - 1;
                let j = self.add_joint(k, kin, new_kin);
                self.chain.push(new_kin);
                self.joints.push(j);
                // A new node just before the base.
                let at = self.hosts.len().saturating_sub(1);
                let host = self.hosts.get(at).copied().unwrap_or(0);
                self.hosts.insert(at, host);
            } else if self.kin_end_mm < 0.5 * l && self.chain.len() >= 2 {
                let Some(kin) = self.chain.pop() else { return };
                self.joints.pop();
                self.world.bodies.remove(
                    kin,
                    &mut self.world.islands,
                    &mut self.world.colliders,
                    &mut self.world.joints,
                    &mut self.world.multibody,
                    &mut self.world.soft,
                    true,
                );
                self.kin_end_mm += l;
                let pose = self.kinematic_pose(self.kin_end_mm);
                if let Some(&last) = self.chain.last()
                    && let Some(b) = self.world.bodies.get_mut(last)
                {
                    b.set_body_type(RigidBodyType::KinematicPositionBased, true);
                    b.set_position(pose, true);
                    b.set_linvel(Vector::ZERO, false);
                    b.set_angvel(Vector::ZERO, false);
                }
                if self.hosts.len() >= 3 {
                    let at = self.hosts.len() - 2;
                    self.hosts.remove(at);
                }
            } else {
                return;
            }
        }
    }

    /// Distal and proximal end of body `i` in rapier coordinates.
    fn ends(&self, i: usize) -> Option<(Vector, Vector)> {
        let b = self.world.bodies.get(*self.chain.get(i)?)?;
        let p = b.position();
        let h = self.half_len();
        Some((
            p.transform_point(Vector::new(h, 0.0, 0.0)),
            p.transform_point(Vector::new(-h, 0.0, 0.0)),
        ))
    }

    /// One rapier step, then the lumen projection of every dynamic capsule. Accumulates wall impulses
    /// per node into `impulse`.
    fn step(&mut self, lumen: &Lumen, impulse: &mut [f64]) {
        let tip_load = to_glam(&self.tip_load);
        if let Some(&tip) = self.chain.first()
            && let Some((distal, _)) = self.ends(0)
            && let Some(b) = self.world.bodies.get_mut(tip)
        {
            b.reset_forces(false);
            if b.is_dynamic() && tip_load != Vector::ZERO {
                b.add_force_at_point(tip_load, distal, true);
            }
        }
        let w = &mut self.world;
        self.pipeline.step(
            Vector::ZERO,
            &w.params,
            &mut w.islands,
            &mut w.broad,
            &mut w.narrow,
            &mut w.bodies,
            &mut w.colliders,
            &mut w.joints,
            &mut w.multibody,
            &mut w.soft,
            &mut w.ccd,
            &(),
            &(),
        );
        self.project(lumen, impulse);
    }

    /// Moves every dynamic capsule's ends back inside the lumen; removes the outward normal velocity
    /// and applies Coulomb friction at those ends.
    fn project(&mut self, lumen: &Lumen, impulse: &mut [f64]) {
        let r = self.cfg.radius_mm;
        let mu = self.cfg.friction as f32;
        let dt = DT_S;
        let n_dyn = self.chain.len().saturating_sub(1);
        let base = to_glam(&self.base);
        let half_mass = 0.5 * self.segment_mass;
        for i in 0..n_dyn {
            let Some((a, b)) = self.ends(i) else { continue };
            let mut corr = [Vector::ZERO; 2];
            let mut normals = [Vector::ZERO; 2];
            let mut any = false;
            let slots = corr.iter_mut().zip(normals.iter_mut());
            for (e, (p, (c, n))) in [a, b].into_iter().zip(slots).enumerate() {
                let node = i + e;
                let host = self.hosts.get(node).copied().unwrap_or(0);
                let pw = to_na(p + base);
                let q = lumen.query_local(host, &pw, r);
                if let Some(hs) = self.hosts.get_mut(node) {
                    *hs = q.segment;
                }
                if q.clearance_mm > 0.0 && q.clearance_mm.is_finite() {
                    let nrm = to_glam(&q.normal);
                    *c = -nrm * q.clearance_mm as f32;
                    *n = nrm;
                    any = true;
                }
            }
            if !any {
                continue;
            }
            let Some(body) = self
                .chain
                .get(i)
                .and_then(|&h| self.world.bodies.get_mut(h))
            else {
                continue;
            };
            let (a2, b2) = (a + corr[0], b + corr[1]);
            let old_axis = (a - b).normalize_or_zero();
            let new_axis = (a2 - b2).normalize_or_zero();
            let rot = if old_axis != Vector::ZERO && new_axis != Vector::ZERO {
                (Rotation::from_rotation_arc(old_axis, new_axis) * body.position().rotation)
                    .normalize()
            } else {
                body.position().rotation
            };
            let centre = 0.5 * (a2 + b2);
            body.set_position(Pose::from_parts(centre, rot), false);
            // Velocity: inelastic normal, Coulomb friction on the tangential part.
            let mut v = body.linvel();
            for (e, (&nrm, c)) in normals.iter().zip(&corr).enumerate() {
                if nrm == Vector::ZERO {
                    continue;
                }
                let vn = v.dot(nrm).max(0.0);
                let dn = vn + c.length() / dt;
                let mut dv = -nrm * vn;
                let vt = v - nrm * v.dot(nrm);
                let vt_len = vt.length();
                if vt_len > 0.0 && mu > 0.0 {
                    let cut = (mu * dn).min(vt_len);
                    dv -= vt * (cut / vt_len);
                }
                // Half the change per contacting end.
                dv *= 0.5;
                v += dv;
                if let Some(imp) = impulse.get_mut(i + e) {
                    *imp += f64::from(half_mass * dn);
                }
            }
            body.set_linvel(v, false);
        }
    }

    /// Rebuilds the node list (tip first, base last), hosts and the bend direction.
    fn collect_nodes(&mut self, lumen: &Lumen) {
        let n_dyn = self.chain.len().saturating_sub(1);
        let base = to_glam(&self.base);
        self.nodes.clear();
        for i in 0..=n_dyn {
            let Some((distal, _)) = self.ends(i) else {
                continue;
            };
            let p = if i == 0 {
                distal
            } else {
                match self.ends(i - 1) {
                    Some((_, prox)) => 0.5 * (distal + prox),
                    None => distal,
                }
            };
            self.nodes.push(to_na(p + base));
        }
        self.nodes.push(self.base);
        let r = self.cfg.radius_mm;
        self.hosts.resize(self.nodes.len(), 0);
        let last = self.nodes.len() - 1;
        for (k, (p, host)) in self.nodes.iter().zip(self.hosts.iter_mut()).enumerate() {
            if k == last {
                continue;
            }
            *host = lumen.query_local(*host, p, r).segment;
        }
        // Bend direction: the tip capsule's local y, perpendicular to the tip direction.
        let tip_dir = match self.nodes.as_slice() {
            [a, b, ..] => (a - b).try_normalize(1e-12),
            _ => None,
        };
        let y = self
            .chain
            .first()
            .and_then(|&h| self.world.bodies.get(h))
            .map(|b| to_na(b.position().rotation * Vector::Y));
        self.bend_dir = match (tip_dir, y) {
            (Some(t), Some(y)) => (y - t * t.dot(&y)).try_normalize(1e-9).unwrap_or(y),
            (_, Some(y)) => y,
            _ => self.u_base,
        };
    }

    fn check_finite(&self) -> Result<(), SimError> {
        if !self.pipeline.quarantine().is_empty() {
            return Err(SimError::Diverged(
                "rapier quarantined non-finite bodies".into(),
            ));
        }
        if self.nodes.iter().any(|p| !p.iter().all(|v| v.is_finite()))
            || !self.bend_dir.iter().all(|v| v.is_finite())
        {
            return Err(SimError::Diverged("non-finite node position".into()));
        }
        Ok(())
    }

    /// Runs `solver.rapier_steps` steps, moving the kinematic capsule by `dl` and `dth` in total.
    fn run_steps(&mut self, lumen: &Lumen, dl: f64, dth: f64) -> Result<(), SimError> {
        let steps = self.solver.rapier_steps.max(1);
        let dl_step = dl / f64::from(steps);
        let dth_step = dth / f64::from(steps);
        let mut impulse = vec![0.0; self.chain.len() + 1];
        for _ in 0..steps {
            self.inserted_mm += dl_step;
            self.kin_end_mm += dl_step;
            self.theta += dth_step;
            let before = self.chain.len();
            self.update_topology();
            if self.chain.len() != before {
                // Node indices at the tip are unchanged; resize for the proximal end.
                impulse.resize(self.chain.len() + 1, 0.0);
            }
            let pose = self.kinematic_pose(self.kin_end_mm);
            if let Some(&kin) = self.chain.last()
                && let Some(b) = self.world.bodies.get_mut(kin)
            {
                b.set_next_kinematic_position(pose);
            }
            self.step(lumen, &mut impulse);
        }
        self.collect_nodes(lumen);
        let total_s = f64::from(DT_S) * f64::from(steps);
        self.forces.clear();
        self.forces.extend(
            impulse
                .iter()
                .take(self.nodes.len().saturating_sub(1))
                .map(|j| j / total_s),
        );
        self.forces.resize(self.nodes.len(), 0.0);
        self.check_finite()
    }
}

/// Signed angle from `a` to `b` about `axis` (all roughly perpendicular to `axis`).
fn signed_angle(a: Vector, b: Vector, axis: Vector) -> f32 {
    let c = a.cross(b).dot(axis);
    let d = a.dot(b);
    c.atan2(d)
}

impl WireModel for RapierWire {
    fn reset(
        &mut self,
        lumen: &Lumen,
        insertion_mm: Vector3<f64>,
        insertion_dir: Vector3<f64>,
        inserted_mm: f64,
        rotation_rad: f64,
    ) -> Result<(), SimError> {
        let dir = insertion_dir.try_normalize(1e-12).ok_or_else(|| {
            SimError::InvalidConfig("insertion direction is zero or non-finite".into())
        })?;
        if !dir.iter().all(|v| v.is_finite()) || !insertion_mm.iter().all(|v| v.is_finite()) {
            return Err(SimError::InvalidConfig(
                "non-finite insertion point or direction".into(),
            ));
        }
        if !inserted_mm.is_finite() || inserted_mm <= 0.0 || !rotation_rad.is_finite() {
            return Err(SimError::InvalidConfig(format!(
                "initial inserted length {inserted_mm} mm / rotation {rotation_rad} rad"
            )));
        }
        self.cfg.validate()?;
        self.solver.validate()?;
        let l = self.seg();
        self.world = World::new();
        self.pipeline = PhysicsPipeline::new();
        self.chain.clear();
        self.joints.clear();
        self.base = insertion_mm;
        self.dir = dir;
        self.u_base = any_perpendicular(&dir);
        self.inserted_mm = inserted_mm.max(l);
        self.theta = rotation_rad;
        self.tip_load = Vector3::zeros();
        let k_shaft = (self.cfg.shaft_ei_nmm2 / l) as f32;
        let omega = OMEGA_DT / DT_S;
        let inertia = k_shaft / (omega * omega);
        let lf = l as f32;
        self.segment_mass = (12.0 * inertia / (lf * lf)).max(f32::MIN_POSITIVE);
        // Dynamic capsules: n_dyn of them, the kinematic end at e in [0.5, 1.5) segments.
        let total = self.inserted_mm / l;
        let n_dyn = (total - 0.5).floor().max(0.0) as usize;
        self.kin_end_mm = self.inserted_mm - n_dyn as f64 * l;
        // Build the rest shape from the kinematic capsule toward the tip.
        let kin_pose = self.kinematic_pose(self.kin_end_mm);
        let kin = self.add_body(RigidBodyType::KinematicPositionBased, kin_pose);
        let h = self.half_len();
        let mut bodies_rev = vec![kin];
        let mut prox_pose = kin_pose;
        for k in (0..n_dyn).rev() {
            let sigma = (k + 1) as f64 * l;
            let rest = self
                .cfg
                .preshape_angle_between(sigma - 0.5 * l, sigma + 0.5 * l)
                as f32;
            let joint_pt = prox_pose.transform_point(Vector::new(h, 0.0, 0.0));
            let rot = (prox_pose.rotation * Rotation::from_axis_angle(Vector::Z, rest)).normalize();
            let centre = joint_pt + rot * Vector::new(h, 0.0, 0.0);
            let pose = Pose::from_parts(centre, rot);
            let body = self.add_body(RigidBodyType::Dynamic, pose);
            bodies_rev.push(body);
            prox_pose = pose;
        }
        bodies_rev.reverse();
        self.chain = bodies_rev;
        let pairs: Vec<_> = self
            .chain
            .iter()
            .copied()
            .zip(self.chain.iter().copied().skip(1))
            .take(n_dyn)
            .collect();
        for (k, (a, b)) in pairs.into_iter().enumerate() {
            let j = self.add_joint(k, a, b);
            self.joints.push(j);
        }
        // Hosts from global queries of the initial nodes.
        self.collect_nodes_global(lumen);
        // Let the chain settle in the lumen.
        self.run_steps(lumen, 0.0, 0.0)
    }

    fn actuate(
        &mut self,
        lumen: &Lumen,
        d_insert_mm: f64,
        d_rotate_rad: f64,
    ) -> Result<(), SimError> {
        if !d_insert_mm.is_finite() || !d_rotate_rad.is_finite() {
            return Err(SimError::InvalidAction(format!(
                "non-finite actuation ({d_insert_mm}, {d_rotate_rad})"
            )));
        }
        if self.chain.is_empty() {
            return Err(SimError::InvalidConfig("wire used before reset".into()));
        }
        let target_len = (self.inserted_mm + d_insert_mm).max(self.seg());
        let dl = target_len - self.inserted_mm;
        self.run_steps(lumen, dl, d_rotate_rad)
    }

    fn nodes_mm(&self) -> &[Vector3<f64>] {
        &self.nodes
    }
    fn contact_forces_n(&self) -> &[f64] {
        &self.forces
    }
    fn hosts(&self) -> &[u32] {
        &self.hosts
    }
    fn bend_dir(&self) -> Vector3<f64> {
        self.bend_dir
    }
    fn inserted_mm(&self) -> f64 {
        self.inserted_mm
    }
    fn rotation_rad(&self) -> f64 {
        self.theta
    }
    fn radius_mm(&self) -> f64 {
        self.cfg.radius_mm
    }
    fn physics_steps_per_actuation(&self) -> u32 {
        self.solver.rapier_steps
    }
    fn box_clone(&self) -> Box<dyn WireModel> {
        Box::new(self.clone())
    }
    fn set_tip_load_n(&mut self, force_n: Vector3<f64>) {
        if force_n.iter().all(|v| v.is_finite()) {
            self.tip_load = force_n;
        }
    }
}

impl RapierWire {
    /// Node list and hosts after a rebuild, with global lumen look-ups (no previous hosts).
    fn collect_nodes_global(&mut self, lumen: &Lumen) {
        self.hosts.clear();
        let n_dyn = self.chain.len().saturating_sub(1);
        let base = to_glam(&self.base);
        let r = self.cfg.radius_mm;
        for i in 0..=n_dyn {
            let Some((distal, _)) = self.ends(i) else {
                continue;
            };
            self.hosts
                .push(lumen.query_global(&to_na(distal + base), r).segment);
        }
        self.hosts.push(lumen.query_global(&self.base, r).segment);
        self.collect_nodes(lumen);
    }
}
