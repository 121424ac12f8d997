//! The default guidewire: a quasi-static Cosserat rod in its Kirchhoff limit (stiff stretch and
//! shear), discretised into nodes at fixed material coordinates from the tip.
//!
//! Per load increment the equilibrium of
//!
//! * bending: ½ EI(σ) A_i |κ_i − κ̄_i|², with κ_i the discrete curvature vector at node i (a linear
//!   function of three consecutive nodes) and κ̄_i the pre-shape's rest curvature along the material
//!   frame's first director;
//! * stretch: ½ (EA/l) (|x_{i+1} − x_i| − l)²;
//! * twist: ½ GJ/L_shaft (φ_tip − θ)², with φ measured against the rotation-minimising (Bishop) frame
//!   transported from the clamped proximal end, θ the proximal rotation;
//! * wall contact: ½ k_c g² for a node whose clearance g to the lumen wall is positive, with
//!   regularised Coulomb friction against the node's position at the start of the increment;
//! * a tip load (for validation) and a small viscous drag;
//!
//! is solved by Newton iterations on the node positions with an O(N) banded Cholesky (the idea of the
//! direct solver of Deul et al. 2018 in a quasi-static setting: the wire's inertia is negligible at
//! robot speeds), alternated with a scalar Newton solve for the tip twist. The tip twist is tracked as
//! a local minimum, so a pre-bent tip held by the vessel's curvature lags the proximal rotation and
//! then snaps round (whip), as real wires do. After each actuation every node with positive
//! clearance is projected back into the lumen, so no node ever leaves it.

use super::WireModel;
use super::band::BandMatrix;
use super::config::{SolverConfig, WireConfig};
use crate::SimError;
use crate::lumen::Lumen;
use nalgebra::Vector3;

/// Shortest inserted length the model keeps, in segments.
const MIN_SEGMENTS: usize = 1;

/// The quasi-static Cosserat rod.
#[derive(Debug, Clone)]
pub struct CosseratWire {
    cfg: WireConfig,
    solver: SolverConfig,
    /// Free nodes, tip first.
    x: Vec<Vector3<f64>>,
    /// Free nodes followed by the clamped base node (what `nodes_mm` returns).
    out: Vec<Vector3<f64>>,
    anchors: Vec<Vector3<f64>>,
    prev: Vec<Vector3<f64>>,
    hosts: Vec<u32>,
    clearance: Vec<f64>,
    normals: Vec<Vector3<f64>>,
    forces: Vec<f64>,
    base: Vector3<f64>,
    dir: Vector3<f64>,
    u_base: Vector3<f64>,
    inserted_mm: f64,
    theta: f64,
    phi_tip: f64,
    tip_load: Vector3<f64>,
    bend_dir: Vector3<f64>,
    iterations: u64,
    // Scratch.
    h: BandMatrix,
    factor: BandMatrix,
    rhs: Vec<f64>,
    border: Vec<f64>,
    border_raw: Vec<f64>,
    fn_anchor: Vec<f64>,
    x_save: Vec<Vector3<f64>>,
    hosts_save: Vec<u32>,
    u_edge: Vec<Vector3<f64>>,
    t_edge: Vec<Vector3<f64>>,
    /// The discretisation along the wire (fixed material coordinates), extended on demand.
    grid: Grid,
    /// The potential of the current state when the last line search computed it (cleared when the
    /// state or the increment's anchors change): the next iteration's starting energy.
    energy_now: Option<f64>,
}

/// Node positions along the wire in material coordinates: `segment_mm` apart over the distal
/// `fine_length_mm`, then growing by `segment_growth` per segment up to `proximal_segment_mm`
/// (variable beam density: the proximal shaft, which lies in the wide access vessels, needs fewer
/// nodes than the tip). With `proximal_segment_mm == segment_mm` the grid is uniform.
#[derive(Debug, Clone, Default)]
struct Grid {
    /// σ_k: material coordinate of node k from the tip, mm.
    sigma: Vec<f64>,
    /// Nominal rest length of edge k (node k to node k + 1), mm.
    spacing: Vec<f64>,
    /// Node k's share of wire length in units of `segment_mm` (exactly 1 where the grid is fine):
    /// the per-node contact stiffness and drag scale with it, so the discretisation does not
    /// change the wall's stiffness per unit length.
    weight: Vec<f64>,
}

impl Grid {
    /// Makes sure edges 0..=k (and so σ of nodes 0..=k + 1) exist.
    fn ensure(&mut self, cfg: &WireConfig, k: usize) {
        let l = cfg.segment_mm;
        if self.sigma.is_empty() {
            self.sigma.push(0.0);
        }
        while self.spacing.len() <= k {
            let j = self.spacing.len();
            let sigma = self.sigma.last().copied().unwrap_or(0.0);
            let prev = self.spacing.last().copied().unwrap_or(l);
            let dl = if sigma + l <= cfg.fine_length_mm || cfg.proximal_segment_mm <= l {
                l
            } else {
                (prev * cfg.segment_growth).clamp(l, cfg.proximal_segment_mm)
            };
            let w = if j == 0 || (prev == l && dl == l) {
                1.0
            } else {
                0.5 * (prev + dl) / l
            };
            // In the fine zone σ is a product, exactly as on a uniform grid.
            let next = if dl == l && prev == l {
                (j + 1) as f64 * l
            } else {
                sigma + dl
            };
            self.spacing.push(dl);
            self.weight.push(w);
            self.sigma.push(next);
        }
    }

    /// Nominal rest length of edge k (`segment_mm` beyond what exists).
    #[inline]
    fn spacing(&self, k: usize, segment_mm: f64) -> f64 {
        self.spacing.get(k).copied().unwrap_or(segment_mm)
    }

    /// Node k's length weight (1 beyond what exists).
    #[inline]
    fn weight(&self, k: usize) -> f64 {
        self.weight.get(k).copied().unwrap_or(1.0)
    }

    /// Number of free nodes for an inserted length: the last edge within [0.5, 1.5) of its
    /// nominal spacing.
    fn nodes_for(&mut self, cfg: &WireConfig, inserted_mm: f64) -> usize {
        let mut n = MIN_SEGMENTS;
        loop {
            self.ensure(cfg, n);
            let (Some(&s), Some(&dl)) = (self.sigma.get(n), self.spacing.get(n - 1)) else {
                return n;
            };
            if s + 0.5 * dl <= inserted_mm {
                n += 1;
            } else {
                return n;
            }
        }
    }
}

#[inline]
fn transport(u: Vector3<f64>, a: &Vector3<f64>, b: &Vector3<f64>) -> Vector3<f64> {
    let v = a.cross(b);
    let c = a.dot(b);
    if c <= -0.999_999 {
        return u;
    }
    u * c + v.cross(&u) + v * (v.dot(&u) / (1.0 + c))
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

impl CosseratWire {
    /// A wire with no inserted length; call [`WireModel::reset`] before use.
    pub fn new(cfg: WireConfig, solver: SolverConfig) -> Self {
        Self {
            cfg,
            solver,
            x: Vec::new(),
            out: Vec::new(),
            anchors: Vec::new(),
            prev: Vec::new(),
            hosts: Vec::new(),
            clearance: Vec::new(),
            normals: Vec::new(),
            forces: Vec::new(),
            base: Vector3::zeros(),
            dir: Vector3::x(),
            u_base: Vector3::y(),
            inserted_mm: 0.0,
            theta: 0.0,
            phi_tip: 0.0,
            tip_load: Vector3::zeros(),
            bend_dir: Vector3::y(),
            iterations: 0,
            h: BandMatrix::default(),
            factor: BandMatrix::default(),
            rhs: Vec::new(),
            border: Vec::new(),
            border_raw: Vec::new(),
            fn_anchor: Vec::new(),
            x_save: Vec::new(),
            hosts_save: Vec::new(),
            u_edge: Vec::new(),
            t_edge: Vec::new(),
            grid: Grid::default(),
            energy_now: None,
        }
    }

    /// Material coordinate of node k (k may be n, the base's slot), mm.
    #[inline]
    fn sigma(&self, k: usize) -> f64 {
        self.grid
            .sigma
            .get(k)
            .copied()
            .unwrap_or(k as f64 * self.seg())
    }

    fn seg(&self) -> f64 {
        self.cfg.segment_mm
    }

    /// Rest length of edge k (between free node k and node k+1; the last one ends at the base).
    #[inline]
    fn rest_len(&self, k: usize) -> f64 {
        let n = self.x.len();
        if k + 1 < n {
            self.grid.spacing(k, self.cfg.segment_mm)
        } else {
            self.inserted_mm - self.sigma(n - 1)
        }
    }

    /// Position of node k: free nodes, then the base (k = n), then the clamp's ghost node (k = n+1).
    #[inline]
    fn pos(&self, k: usize) -> Vector3<f64> {
        let n = self.x.len();
        if let Some(&p) = self.x.get(k) {
            p
        } else if k == n {
            self.base
        } else {
            self.base - self.dir * self.seg()
        }
    }

    /// Edge lengths on both sides of node i (1..=n), with the ghost edge of one segment.
    #[inline]
    fn side_lengths(&self, i: usize) -> (f64, f64) {
        let n = self.x.len();
        let la = self.rest_len(i - 1);
        let lb = if i < n { self.rest_len(i) } else { self.seg() };
        (la, lb)
    }

    /// Adds or removes nodes at the proximal end so the last edge stays within [0.5, 1.5) of its
    /// nominal spacing.
    fn update_topology(&mut self, lumen: &Lumen) {
        loop {
            let n = self.x.len();
            self.grid.ensure(&self.cfg, n);
            let last = self.inserted_mm - self.sigma(n - 1);
            let nominal = |k: usize| self.grid.spacing(k, self.cfg.segment_mm);
            if last >= 1.5 * nominal(n - 1) {
                let p = self.base + self.dir * (self.inserted_mm - self.sigma(n));
                let host = self
                    .hosts
                    .get(n)
                    .copied()
                    .or_else(|| self.hosts.last().copied())
                    .unwrap_or(0);
                self.x.push(p);
                self.anchors.push(p);
                self.prev.push(p);
                let q = lumen.query_local(host, &p, self.cfg.radius_mm);
                // Keep hosts aligned: free nodes then base.
                self.hosts.insert(n, q.segment);
                self.clearance.push(q.clearance_mm);
                self.normals.push(q.normal);
            } else if n > MIN_SEGMENTS && last < 0.5 * nominal(n - 2) {
                self.x.pop();
                self.anchors.pop();
                self.prev.pop();
                self.hosts.remove(n - 1);
                self.clearance.pop();
                self.normals.pop();
            } else {
                break;
            }
        }
    }

    /// Bishop frame per edge (edge e runs from node e+1 to node e; e = n is the ghost edge).
    // Indexing: the edge buffers are resized to n + 1 here and `e + 1 <= n`.
    #[allow(clippy::indexing_slicing)]
    fn compute_frames(&mut self) {
        let n = self.x.len();
        self.t_edge.clear();
        self.u_edge.clear();
        self.t_edge.resize(n + 1, Vector3::zeros());
        self.u_edge.resize(n + 1, Vector3::zeros());
        self.t_edge[n] = self.dir;
        self.u_edge[n] = self.u_base;
        for e in (0..n).rev() {
            let t = (self.pos(e) - self.pos(e + 1))
                .try_normalize(1e-12)
                .unwrap_or(self.t_edge[e + 1]);
            self.t_edge[e] = t;
            let u = transport(self.u_edge[e + 1], &self.t_edge[e + 1], &t);
            let u = (u - t * t.dot(&u))
                .try_normalize(1e-12)
                .unwrap_or_else(|| any_perpendicular(&t));
            self.u_edge[e] = u;
        }
    }

    /// Rest-curvature magnitude at node i (1..=n): the pre-shape angle over its Voronoi region.
    #[inline]
    fn rest_kappa(&self, i: usize) -> f64 {
        let (la, lb) = self.side_lengths(i);
        let sigma = self.sigma(i);
        let hb = if i == self.x.len() { 0.0 } else { 0.5 * lb };
        let ang = self
            .cfg
            .preshape_angle_between(sigma - 0.5 * la, sigma + hb);
        ang / (0.5 * la + hb)
    }

    /// First material director at node i for a twist φ, built on the distal edge's Bishop frame.
    // Indexing: `i` is a node in 1..=n and the edge buffers hold n + 1 edges (`compute_frames`);
    // called per node in the solver's loops.
    #[allow(clippy::indexing_slicing)]
    #[inline]
    fn director(&self, i: usize, phi: f64) -> Vector3<f64> {
        let t = self.t_edge[i - 1];
        let u = self.u_edge[i - 1];
        let v = t.cross(&u);
        u * phi.cos() + v * phi.sin()
    }

    #[inline]
    fn kappa_at(&self, i: usize) -> ([f64; 3], Vector3<f64>, f64) {
        let (la, lb) = self.side_lengths(i);
        // At the clamped base the curvature lives on the distal half-region only (the ghost edge
        // fixes the tangent; it adds no length).
        let area = if i == self.x.len() {
            0.5 * la
        } else {
            0.5 * (la + lb)
        };
        let k = 1.0 / area;
        let c = [k / la, -(k / la + k / lb), k / lb];
        let kap = self.pos(i - 1) * c[0] + self.pos(i) * c[1] + self.pos(i + 1) * c[2];
        (c, kap, area)
    }

    fn query_all(&mut self, lumen: &Lumen) {
        let n = self.x.len();
        let r = self.cfg.radius_mm;
        // Hosts: one per free node, then the base's.
        let per_node = self.clearance.iter_mut().zip(self.normals.iter_mut());
        for ((x, host), (clearance, normal)) in
            self.x.iter().zip(self.hosts.iter_mut()).zip(per_node)
        {
            let q = lumen.query_local(*host, x, r);
            *host = q.segment;
            *clearance = q.clearance_mm;
            *normal = q.normal;
        }
        if let Some(host) = self.hosts.get_mut(n) {
            *host = lumen.query_local(*host, &self.base, r).segment;
        }
    }

    /// Total potential of the current state (frames and lumen queries must be current). Friction
    /// is the potential of the increment (normal force frozen at its start); drag is the proximal term.
    // Indexing: node and edge indices of the current state (per-node buffers hold n, edge buffers
    // n + 1 entries); the solver's inner loop.
    #[allow(clippy::indexing_slicing)]
    fn energy(&self) -> f64 {
        let n = self.x.len();
        let reach = self.cfg.preshape_length_mm + self.seg();
        let mut e = 0.0;
        for i in 1..=n {
            let (_, kap, area) = self.kappa_at(i);
            let sigma = self.sigma(i);
            let mut resid = kap;
            if sigma <= reach {
                let kb = self.rest_kappa(i);
                if kb != 0.0 {
                    resid -= self.director(i, self.phi_tip) * kb;
                }
            }
            e += 0.5 * self.cfg.ei_at(sigma) * area * resid.norm_squared();
        }
        for k in 0..n {
            let l0 = self.rest_len(k);
            let len = (self.pos(k) - self.pos(k + 1)).norm();
            e += 0.5 * self.cfg.stretch_ea_n / l0 * (len - l0).powi(2);
        }
        let shaft = (self.inserted_mm - self.cfg.preshape_length_mm).max(self.seg());
        e += 0.5 * self.cfg.torsion_gj_nmm2 / shaft * (self.phi_tip - self.theta).powi(2);
        let kc = self.cfg.contact_stiffness_n_per_mm;
        let onset = self.cfg.contact_onset_mm;
        let mu = self.cfg.friction;
        let eps = self.cfg.friction_stick_mm;
        for k in 0..n {
            let w = self.grid.weight(k);
            e += contact_energy(self.clearance[k], kc * w, onset);
            e += 0.5 * self.cfg.drag_n_per_mm * w * (self.x[k] - self.prev[k]).norm_squared();
            if mu > 0.0 && self.fn_anchor.get(k).copied().unwrap_or(0.0) > 0.0 {
                let nrm = self.normals[k];
                let delta = self.x[k] - self.anchors[k];
                let dt = delta - nrm * nrm.dot(&delta);
                e += mu * self.fn_anchor[k] * ((dt.norm_squared() + eps * eps).sqrt() - eps);
            }
        }
        e - self.tip_load.dot(&self.x[0])
    }

    /// One Newton step with line search. `frames_current`: the Bishop frames already belong to the
    /// current nodes (true after a previous iteration, whose line search ends by computing them).
    // Indexing: node indices < n, edge indices <= n and DOF indices < 3n + 1 into buffers sized
    // at the iteration's start; the solver's inner loop.
    #[allow(clippy::indexing_slicing)]
    fn newton_iteration(&mut self, lumen: &Lumen, frames_current: bool) -> Result<f64, SimError> {
        let n = self.x.len();
        let dim = 3 * n;
        self.h.reset(dim);
        self.rhs.clear();
        self.rhs.resize(dim, 0.0);
        if !frames_current {
            self.compute_frames();
        }
        // Bending, nodes 1..=n (node n is the clamped base; its curvature involves the ghost node).
        let reach = self.cfg.preshape_length_mm + self.seg();
        for i in 1..=n {
            let (c, kap, area) = self.kappa_at(i);
            let sigma = self.sigma(i);
            let w = self.cfg.ei_at(sigma) * area;
            let mut resid = kap;
            if sigma <= reach {
                let kb = self.rest_kappa(i);
                if kb != 0.0 {
                    resid -= self.director(i, self.phi_tip) * kb;
                }
            }
            let idx = [i - 1, i, i + 1];
            for (a, &ia) in idx.iter().enumerate() {
                if ia >= n {
                    continue;
                }
                let g = resid * (w * c[a]);
                for d in 0..3 {
                    self.rhs[3 * ia + d] -= g[d];
                }
                for (b, &ib) in idx.iter().enumerate() {
                    if ib >= n || ib > ia {
                        continue;
                    }
                    self.h.add_block_scaled_identity(ia, ib, w * c[a] * c[b]);
                }
            }
        }
        // Stretch, edges 0..n (edge n-1 ends at the base).
        let ks_scale = self.cfg.stretch_ea_n;
        for k in 0..n {
            let l0 = self.rest_len(k);
            let d = self.pos(k) - self.pos(k + 1);
            let len = d.norm().max(1e-12);
            let dh = d / len;
            let ks = ks_scale / l0;
            let g = dh * (ks * (len - l0));
            // Geometric stiffness clamped at zero under compression (a convex approximation).
            let ratio = ((len - l0) / len).max(0.0);
            let mut m = [[0.0; 3]; 3];
            for (r, row) in m.iter_mut().enumerate() {
                for (cc, v) in row.iter_mut().enumerate() {
                    let id = if r == cc { 1.0 } else { 0.0 };
                    *v = ks * (dh[r] * dh[cc] + ratio * (id - dh[r] * dh[cc]));
                }
            }
            for d3 in 0..3 {
                self.rhs[3 * k + d3] -= g[d3];
            }
            self.h.add_block(k, k, &lower(&m));
            if k + 1 < n {
                for d3 in 0..3 {
                    self.rhs[3 * (k + 1) + d3] += g[d3];
                }
                self.h.add_block(k + 1, k + 1, &lower(&m));
                let neg = neg(&m);
                self.h.add_block(k + 1, k, &neg);
            }
        }
        // Contact, friction, drag, tip load.
        let kc = self.cfg.contact_stiffness_n_per_mm;
        let mu = self.cfg.friction;
        for k in 0..n {
            let w = self.grid.weight(k);
            let eta = self.cfg.drag_n_per_mm * w;
            let mut m = [[0.0; 3]; 3];
            let mut g = (self.x[k] - self.prev[k]) * eta;
            for (d, row) in m.iter_mut().enumerate() {
                row[d] += eta + 1e-9;
            }
            let gap = self.clearance[k];
            let (fnorm, kn) = contact_law(gap, kc * w, self.cfg.contact_onset_mm);
            if fnorm > 0.0 {
                let nrm = self.normals[k];
                g += nrm * fnorm;
                for (r, row) in m.iter_mut().enumerate() {
                    for (c, v) in row.iter_mut().enumerate() {
                        *v += kn * nrm[r] * nrm[c];
                    }
                }
                if mu > 0.0 && self.fn_anchor[k] > 0.0 {
                    // Smooth Coulomb friction against the node's position at the start of the load
                    // increment: |F_t| = μ F_n |δ| / sqrt(|δ|² + ε²), ε the stick regularisation.
                    let delta = self.x[k] - self.anchors[k];
                    let dt = delta - nrm * nrm.dot(&delta);
                    let eps = self.cfg.friction_stick_mm;
                    let sn = (dt.norm_squared() + eps * eps).sqrt();
                    // The normal force is the one at the start of the increment, so friction is
                    // the gradient of a potential within the increment and Newton converges.
                    let stiff = mu * self.fn_anchor[k].min(fnorm.max(0.0) * 4.0) / sn;
                    g += dt * stiff;
                    for (r, row) in m.iter_mut().enumerate() {
                        for (c, v) in row.iter_mut().enumerate() {
                            let id = if r == c { 1.0 } else { 0.0 };
                            *v += stiff * (id - nrm[r] * nrm[c]);
                        }
                    }
                }
            }
            if k == 0 {
                g -= self.tip_load;
            }
            for d in 0..3 {
                self.rhs[3 * k + d] -= g[d];
            }
            self.h.add_block(k, k, &lower(&m));
        }
        // The tip twist φ is solved together with the positions: the system is bordered,
        // [H b; bᵀ c] [dx; dφ] = [−g; −g_φ], and the border is eliminated with a Schur complement
        // (two banded solves with one factorisation), so twist and contact converge together.
        self.border.clear();
        self.border.resize(dim, 0.0);
        let mut g_phi = 0.0;
        let mut c_phi = 0.0;
        for i in 1..=n {
            let sigma = self.sigma(i);
            if sigma > reach {
                break;
            }
            let kb = self.rest_kappa(i);
            if kb == 0.0 {
                continue;
            }
            let (c, kap, area) = self.kappa_at(i);
            let w = self.cfg.ei_at(sigma) * area;
            let m1 = self.director(i, self.phi_tip);
            let m1p = self.director(i, self.phi_tip + std::f64::consts::FRAC_PI_2);
            g_phi -= w * kb * kap.dot(&m1p);
            c_phi += w * kb * kap.dot(&m1);
            for (a, &ia) in [i - 1, i, i + 1].iter().enumerate() {
                if ia < n {
                    for d in 0..3 {
                        self.border[3 * ia + d] -= w * kb * c[a] * m1p[d];
                    }
                }
            }
        }
        let shaft = (self.inserted_mm - self.cfg.preshape_length_mm).max(self.seg());
        let k_twist = self.cfg.torsion_gj_nmm2 / shaft;
        g_phi += k_twist * (self.phi_tip - self.theta);
        c_phi += k_twist;
        // `h` stays as assembled; its factor (with a diagonal shift if needed) goes to `factor`.
        let mut shift = 0.0;
        while !self.factor.factor(&self.h, shift) {
            shift = if shift == 0.0 {
                1e-3 * self.cfg.contact_stiffness_n_per_mm
            } else {
                shift * 4.0
            };
            if shift > 1e9 {
                return Err(SimError::Diverged(
                    "rod Hessian could not be made positive definite".into(),
                ));
            }
        }
        self.border_raw.clone_from(&self.border);
        self.factor.solve2_in_place(&mut self.rhs, &mut self.border);
        let b_y1: f64 = self.border_dot_rhs_raw(dim);
        let schur = c_phi - self.border_quad(dim);
        let rhs_phi = -g_phi - b_y1;
        let mut d_phi = if schur > 1e-12 * (1.0 + c_phi.abs()) {
            rhs_phi / schur
        } else {
            0.2 * rhs_phi.signum()
        };
        d_phi = d_phi.clamp(-0.3, 0.3);
        for i in 0..dim {
            self.rhs[i] -= self.border[i] * d_phi;
        }
        let mut max_step = 0.0f64;
        for k in 0..n {
            let s = (self.rhs[3 * k].powi(2)
                + self.rhs[3 * k + 1].powi(2)
                + self.rhs[3 * k + 2].powi(2))
            .sqrt();
            max_step = max_step.max(s);
        }
        if !max_step.is_finite() || !d_phi.is_finite() {
            return Err(SimError::Diverged("non-finite Newton step".into()));
        }
        let mut scale = if max_step > self.solver.max_node_step_mm {
            self.solver.max_node_step_mm / max_step
        } else {
            1.0
        };
        // Backtracking line search on the potential: a step that raises it is halved (up to 6 times).
        // Small steps (near convergence) are taken as they are.
        let check = max_step * scale > self.solver.line_search_above_mm;
        let e0 = match (check, self.energy_now.take()) {
            (false, _) => 0.0,
            (true, Some(e)) => e,
            (true, None) => self.energy(),
        };
        self.x_save.clone_from(&self.x);
        self.hosts_save.clone_from(&self.hosts);
        let phi0 = self.phi_tip;
        for attempt in 0..7 {
            for k in 0..n {
                self.x[k] = self.x_save[k]
                    + Vector3::new(self.rhs[3 * k], self.rhs[3 * k + 1], self.rhs[3 * k + 2])
                        * scale;
            }
            self.phi_tip = phi0 + d_phi * scale;
            self.hosts.clone_from(&self.hosts_save);
            self.query_all(lumen);
            self.compute_frames();
            if !check || attempt == 6 {
                break;
            }
            let e = self.energy();
            if e <= e0 + 1e-12 * (1.0 + e0.abs()) {
                self.energy_now = Some(e);
                break;
            }
            scale *= 0.5;
        }
        Ok((max_step * scale).max(d_phi.abs() * scale * self.cfg.preshape_length_mm))
    }

    /// bᵀ y1 with y1 = H⁻¹(−g) (in `rhs` after the solve) and b the raw border.
    fn border_dot_rhs_raw(&self, dim: usize) -> f64 {
        let pairs = self.border_raw.iter().zip(&self.rhs).take(dim);
        pairs.map(|(b, y)| b * y).sum()
    }

    /// bᵀ H⁻¹ b.
    fn border_quad(&self, dim: usize) -> f64 {
        let pairs = self.border_raw.iter().zip(&self.border).take(dim);
        pairs.map(|(b, y)| b * y).sum()
    }

    /// Newton iterations until the largest node step falls below the tolerance, at least
    /// `newton_iterations` and at most `max_newton_iterations`.
    fn solve(&mut self, lumen: &Lumen) -> Result<(), SimError> {
        // The increment's anchors, drag reference and friction bounds were just set.
        self.energy_now = None;
        let mut it = 0;
        loop {
            let step = self.newton_iteration(lumen, it > 0)?;
            it += 1;
            if super::DIAGNOSTICS.load(std::sync::atomic::Ordering::Relaxed) {
                let worst = self
                    .clearance
                    .iter()
                    .cloned()
                    .enumerate()
                    .fold((0, f64::MIN), |m, (i, g)| if g > m.1 { (i, g) } else { m });
                eprintln!(
                    "  it {it:2}: step {step:.5} mm, worst gap {worst:?}, phi {:.4}, theta {:.4}",
                    self.phi_tip, self.theta
                );
            }
            self.iterations += 1;
            super::ITERATIONS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            if it >= self.solver.max_newton_iterations
                || (it >= self.solver.newton_iterations && step < self.solver.tolerance_mm)
            {
                if std::env::var_os("VLPR_DEBUG_NEWTON").is_some()
                    && it >= self.solver.max_newton_iterations
                {
                    let worst = self
                        .clearance
                        .iter()
                        .cloned()
                        .enumerate()
                        .fold((0, f64::MIN), |m, (i, g)| if g > m.1 { (i, g) } else { m });
                    eprintln!(
                        "newton: no convergence, last step {step:.4} mm, worst clearance {worst:?}, n {}",
                        self.x.len()
                    );
                }
                return Ok(());
            }
        }
    }

    /// Newton iterations done since construction (a cost counter for benchmarks).
    pub fn newton_iterations_done(&self) -> u64 {
        self.iterations
    }

    fn finish(&mut self, lumen: &Lumen) {
        let n = self.x.len();
        let kc = self.cfg.contact_stiffness_n_per_mm;
        self.forces.clear();
        let per_node = self.clearance.iter().zip(&self.normals);
        for (k, (x, (&g, normal))) in self.x.iter_mut().zip(per_node).enumerate() {
            // Wall force of the converged state; then nodes still outside are put back inside.
            let w = self.grid.weight(k);
            self.forces
                .push(contact_law(g, kc * w, self.cfg.contact_onset_mm).0);
            if g > 0.0 {
                *x -= normal * g;
            }
        }
        self.forces.push(0.0);
        self.query_all(lumen);
        self.compute_frames();
        self.bend_dir = if n >= 1 {
            self.director(1, self.phi_tip)
        } else {
            self.u_base
        };
        self.out.clear();
        self.out.extend_from_slice(&self.x);
        self.out.push(self.base);
    }

    /// Follow-the-leader predictor for an insertion change `dl`: every node slides along the current
    /// wire polyline by `dl` (the tip extrapolates along its direction). Newton then corrects it; the
    /// predictor only makes the first iterate close to equilibrium.
    // Indexing: `pts` holds the n free nodes and the base, `arc` their arc lengths, and the
    // search keeps `j + 1 < arc.len()`; called once per actuation for every node.
    #[allow(clippy::indexing_slicing)]
    fn predict_slide(&mut self, lumen: &Lumen, dl: f64) {
        let n = self.x.len();
        if dl == 0.0 || n == 0 {
            return;
        }
        // Polyline from the base (arc 0) to the tip (arc = sum of edge lengths).
        let mut pts = Vec::with_capacity(n + 1);
        pts.push(self.base);
        for k in (0..n).rev() {
            pts.push(self.x[k]);
        }
        let mut arc = Vec::with_capacity(n + 1);
        let mut acc = 0.0;
        arc.push(0.0);
        for j in 1..pts.len() {
            acc += (pts[j] - pts[j - 1]).norm();
            arc.push(acc);
        }
        let total = acc;
        // Beyond the tip, extrapolate along the lumen axis (not the tip direction, which may point
        // into the wall when the pre-bent tip leans on it).
        let wire_dir = (pts[n] - pts[n.saturating_sub(1)])
            .try_normalize(1e-12)
            .unwrap_or(self.dir);
        let tip_dir = lumen
            .segments()
            .get(self.hosts[0] as usize)
            .and_then(|seg| (seg.b_mm - seg.a_mm).try_normalize(1e-12))
            .map_or(wire_dir, |axis| {
                if axis.dot(&wire_dir) < 0.0 {
                    -axis
                } else {
                    axis
                }
            });
        let mut j = 0usize;
        // Node k sits at base-arc (its index in pts is n - k); after the slide it moves to arc + dl.
        for k in (0..n).rev() {
            let a = arc[n - k] + dl;
            let p = if a >= total {
                pts[n] + tip_dir * (a - total)
            } else if a <= 0.0 {
                self.base + self.dir * a
            } else {
                while j + 1 < arc.len() && arc[j + 1] < a {
                    j += 1;
                }
                while j > 0 && arc[j] > a {
                    j -= 1;
                }
                let seg = (arc[j + 1] - arc[j]).max(1e-12);
                let t = ((a - arc[j]) / seg).clamp(0.0, 1.0);
                pts[j] + (pts[j + 1] - pts[j]) * t
            };
            self.x[k] = p;
        }
    }

    /// Normal forces at the start of a load increment (friction bounds for its Newton iterations).
    fn set_friction_anchor(&mut self) {
        let kc = self.cfg.contact_stiffness_n_per_mm;
        let onset = self.cfg.contact_onset_mm;
        self.fn_anchor.clear();
        let grid = &self.grid;
        let forces = self.clearance.iter().enumerate();
        self.fn_anchor
            .extend(forces.map(|(k, &g)| contact_law(g, kc * grid.weight(k), onset).0));
    }

    /// Current tip twist relative to the Bishop frame, rad.
    pub fn tip_twist_rad(&self) -> f64 {
        self.phi_tip
    }
}

/// Potential of [`contact_law`] (its integral over the gap).
#[inline]
fn contact_energy(gap: f64, kc: f64, onset: f64) -> f64 {
    if onset <= 0.0 {
        return if gap > 0.0 { 0.5 * kc * gap * gap } else { 0.0 };
    }
    let u = gap / onset;
    if u <= -1.0 {
        0.0
    } else if u < 0.0 {
        let a = u + 1.0;
        kc * onset * onset * a * a * a / 6.0
    } else {
        kc * onset * onset * (1.0 / 6.0 + 0.5 * u + 0.5 * u * u)
    }
}

/// Smooth (C²) penalty contact law: zero force beyond `onset` inside the wall, a cubic ramp up to
/// the wall, linear with stiffness `kc` past it. Returns (normal force, d force / d gap).
#[inline]
fn contact_law(gap: f64, kc: f64, onset: f64) -> (f64, f64) {
    if onset <= 0.0 {
        return if gap > 0.0 {
            (kc * gap, kc)
        } else {
            (0.0, 0.0)
        };
    }
    let u = gap / onset;
    if u <= -1.0 {
        (0.0, 0.0)
    } else if u < 0.0 {
        let a = u + 1.0;
        (kc * onset * 0.5 * a * a, kc * a)
    } else {
        (kc * onset * (0.5 + u), kc)
    }
}

fn lower(m: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let mut o = *m;
    o[0][1] = 0.0;
    o[0][2] = 0.0;
    o[1][2] = 0.0;
    o
}

fn neg(m: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let mut o = *m;
    for row in &mut o {
        for v in row {
            *v = -*v;
        }
    }
    o
}

impl WireModel for CosseratWire {
    fn reset(
        &mut self,
        lumen: &Lumen,
        insertion_mm: Vector3<f64>,
        insertion_dir: Vector3<f64>,
        inserted_mm: f64,
        rotation_rad: f64,
    ) -> Result<(), SimError> {
        let dir = insertion_dir
            .try_normalize(1e-12)
            .ok_or_else(|| SimError::InvalidConfig("insertion direction is zero".into()))?;
        if !inserted_mm.is_finite() || inserted_mm <= 0.0 || !rotation_rad.is_finite() {
            return Err(SimError::InvalidConfig(format!(
                "initial inserted length {inserted_mm} mm / rotation {rotation_rad} rad"
            )));
        }
        self.base = insertion_mm;
        self.dir = dir;
        self.u_base = any_perpendicular(&dir);
        self.inserted_mm = inserted_mm.max(self.seg());
        self.theta = rotation_rad;
        self.phi_tip = rotation_rad;
        let n = self.grid.nodes_for(&self.cfg, self.inserted_mm);
        self.grid.ensure(&self.cfg, n);
        self.x.clear();
        for k in 0..n {
            let sigma = self.sigma(k);
            self.x.push(self.base + dir * (self.inserted_mm - sigma));
        }
        self.anchors = self.x.clone();
        self.prev = self.x.clone();
        let r = self.cfg.radius_mm;
        self.hosts.clear();
        self.clearance.clear();
        self.normals.clear();
        for x in &self.x {
            let q = lumen.query_global(x, r);
            self.hosts.push(q.segment);
            self.clearance.push(q.clearance_mm);
            self.normals.push(q.normal);
        }
        self.hosts.push(lumen.query_global(&self.base, r).segment);
        self.tip_load = Vector3::zeros();
        // Let the pre-shape take its rest form.
        for _ in 0..3 {
            self.anchors.clone_from(&self.x);
            self.set_friction_anchor();
            self.prev.clone_from(&self.x);
            self.solve(lumen)?;
        }
        self.finish(lumen);
        Ok(())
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
        if self.x.is_empty() {
            return Err(SimError::InvalidConfig("wire used before reset".into()));
        }
        let s = self.solver.substeps.max(1);
        let target_len = (self.inserted_mm + d_insert_mm).max(self.seg());
        let dl = (target_len - self.inserted_mm) / s as f64;
        let dth = d_rotate_rad / s as f64;
        for _ in 0..s {
            self.predict_slide(lumen, dl);
            self.inserted_mm += dl;
            self.theta += dth;
            self.update_topology(lumen);
            self.anchors.clone_from(&self.x);
            self.set_friction_anchor();
            self.prev.clone_from(&self.x);
            self.solve(lumen)?;
        }
        self.finish(lumen);
        if self.x.iter().any(|p| !p.iter().all(|v| v.is_finite())) {
            return Err(SimError::Diverged("non-finite node position".into()));
        }
        Ok(())
    }

    fn nodes_mm(&self) -> &[Vector3<f64>] {
        &self.out
    }
    fn contact_forces_n(&self) -> &[f64] {
        &self.forces
    }
    fn max_contact_force_n(&self) -> f64 {
        self.forces
            .iter()
            .enumerate()
            .map(|(k, &f)| f / self.grid.weight(k))
            .fold(0.0, f64::max)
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
        self.solver.substeps
    }
    fn box_clone(&self) -> Box<dyn WireModel> {
        Box::new(self.clone())
    }
    fn set_tip_load_n(&mut self, force_n: Vector3<f64>) {
        self.tip_load = force_n;
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::indexing_slicing)] // tests fail loudly by design
    use super::*;
    use crate::wire::WirePreset;

    #[test]
    fn a_uniform_grid_is_the_product_grid_with_unit_weights() {
        let cfg = WireConfig::preset(WirePreset::Wire035).uniform();
        let mut g = Grid::default();
        g.ensure(&cfg, 400);
        for k in 0..=400 {
            assert_eq!(g.sigma[k], k as f64 * cfg.segment_mm);
            assert_eq!(g.spacing[k], cfg.segment_mm);
            assert_eq!(g.weight[k], 1.0);
        }
        // The node count of a reset is the rounded one of a uniform rod.
        for inserted in [3.0, 4.4, 4.5, 4.6, 20.0, 151.0, 600.0] {
            let want = ((inserted / cfg.segment_mm).round() as usize).max(MIN_SEGMENTS);
            assert_eq!(g.nodes_for(&cfg, inserted), want, "{inserted} mm");
        }
    }

    #[test]
    fn a_graded_grid_is_fine_distally_and_grows_smoothly() {
        let cfg = WireConfig::preset(WirePreset::Wire035);
        let mut g = Grid::default();
        g.ensure(&cfg, 200);
        let l = cfg.segment_mm;
        for k in 0..200 {
            let (s, dl) = (g.sigma[k], g.spacing[k]);
            assert!((g.sigma[k + 1] - (s + dl)).abs() < 1e-9);
            if s + l <= cfg.fine_length_mm {
                assert_eq!(dl, l, "edge {k} at {s} mm");
                assert_eq!(g.weight[k], 1.0);
            } else {
                let prev = g.spacing[k - 1];
                assert!(
                    dl >= prev && dl <= prev * cfg.segment_growth + 1e-12,
                    "edge {k}"
                );
                assert!(dl <= cfg.proximal_segment_mm);
                assert!((g.weight[k] - 0.5 * (prev + dl) / l).abs() < 1e-12);
            }
        }
        assert_eq!(g.spacing[199], cfg.proximal_segment_mm);
        // 600 mm of wire: 33 fine nodes and about 30 graded ones instead of 200.
        let n = g.nodes_for(&cfg, 600.0);
        assert!((55..=70).contains(&n), "{n} nodes");
        let last = 600.0 - g.sigma[n - 1];
        assert!(last >= 0.5 * g.spacing[n - 1] && last < 1.5 * g.spacing[n - 1]);
    }
}
