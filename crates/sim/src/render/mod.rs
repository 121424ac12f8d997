//! Fluoroscopy-like renderer: an orthographic projection of the vessel roadmap (contrast-filled
//! lumen, darker than the background), the radiopaque wire, quantum-like noise, detector blur,
//! contrast drift and optional static distractors (rib-like bands, soft blobs, a catheter shadow).
//! It renders the full frame (default 512x512) and the local tip crop I_t (default 64x64 over
//! 16 mm) directly at crop resolution, and returns ground truth with each image: the wire mask and
//! the tip pixel.
//!
//! # Appearance model
//! Intensity (gray levels, 255 = full scale) is
//! `background * vignette(x, y) * exp(-mu * L_vessel - A_distractors) * T_wire`, then contrast
//! drift `gain * I + offset + gradient`, then noise with standard deviation
//! `noise_sigma * sqrt(I / background)`, then a box blur, then rounding to `u8`.
//! `L_vessel` is the path length (mm) through the lumen, the maximum over the centreline segments
//! (so overlapping segments and bifurcations form a union), lengthened by 1/sin of the segment's
//! tilt to the image plane (capped at 4x); `mu` makes a vessel of the anatomy's median radius reach
//! `vessel_contrast` on its centreline. Everything up to the wire is static and precomputed in
//! [`Renderer::new`]; a frame costs only the wire, noise, blur and drift. The wire is drawn as
//! capsules with a cylinder profile, at least `wire_min_width_px` wide; `T_wire` is `exp` of minus the
//! attenuation of every pass of the wire over the pixel, summed (a wire folded back over itself or a
//! loop crossing its shaft images two strands deep, as in an X-ray), each pass counted once at its
//! joints; its mask marks pixels whose centre lies within the (widened) wire radius of the polyline,
//! plus the pixel holding the tip.
//!
//! # Coordinates
//! Pixel `(i, j)` covers `[i, i+1) x [j, j+1)`; its centre is `(i + 0.5, j + 0.5)`. `x` goes right
//! along `view_right`, `y` goes down along `view_down`. The anatomy's projected bounds (lumen
//! included) are centred in the frame with `margin_px` free on the longer side; pixel spacing is
//! uniform ([`Renderer::mm_per_px`]). The wire is a node list from the TIP (index 0) to the
//! insertion end.
//!
//! # Determinism
//! Same inputs and seed give the same bytes: noise is a counter-based hash of (seed, pixel index);
//! the drift is a smooth function of the seed (random knots every `drift_period_frames` seeds), so
//! using the frame index as the seed gives slowly drifting contrast with fresh noise each frame.
//!
//! ```
//! use nalgebra::Vector3;
//! use vlpr_sim::anatomy::{Anatomy, Branch};
//! use vlpr_sim::render::{Crop, Frame, RenderConfig, Renderer};
//!
//! let pts: Vec<_> = (0..=40).map(|i| Vector3::new(0.0, 2.0 * i as f64, 0.0)).collect();
//! let anatomy = Anatomy {
//!     name: "tube".into(),
//!     branches: vec![Branch::new("main", pts.clone(), vec![2.0; pts.len()], None)],
//!     insertion_mm: pts[0],
//!     insertion_dir: Vector3::y(),
//!     targets: vec![],
//!     wire: "0.014".into(),
//! };
//! let renderer = Renderer::new(&anatomy, &RenderConfig::default())?;
//! let wire: Vec<_> = pts[..20].iter().rev().copied().collect(); // tip first
//! let mut frame = Frame::new();
//! renderer.frame(&wire, 0.18, 7, &mut frame)?;
//! assert_eq!(frame.pixels.len(), 512 * 512);
//! let mut crop = Crop::new();
//! renderer.crop(&wire, 0.18, 7, &mut crop)?;
//! assert_eq!(crop.tip_px, [32.0, 32.0]);
//! # Ok::<(), vlpr_sim::render::RenderError>(())
//! ```

mod config;
mod error;
mod png_io;
mod post;
mod raster;
mod rng;

pub use config::RenderConfig;
pub use error::RenderError;
pub use png_io::write_png;

use crate::anatomy::Anatomy;
use nalgebra::Vector3;
use post::{FrameCoords, Post, PostScratch};
use raster::{Canvas, Projection, WireScratch};

/// Noise-stream salts, so a frame and a crop with the same seed have independent noise.
const SALT_FRAME: u64 = 0x0F4A_3E00;
const SALT_CROP: u64 = 0xC409_0000;

/// Reusable per-image working buffers.
#[derive(Debug, Default, Clone)]
struct Scratch {
    base: Vec<f32>,
    work: Vec<f32>,
    wire_px: Vec<[f64; 2]>,
    xtab: Vec<(u32, u32, f32)>,
    post: PostScratch,
    wire: WireScratch,
}

/// A rendered full frame with its ground truth. Reuse one across calls: its buffers are kept, so
/// rendering allocates nothing after the first frame.
#[derive(Debug, Default, Clone)]
pub struct Frame {
    /// Gray pixels, `size_px x size_px`, row-major, top row first (y down).
    pub pixels: Vec<u8>,
    /// Wire ground-truth mask, same layout, 0 or 1.
    pub mask: Vec<u8>,
    /// Tip position in pixels `(x, y)` (pixel centres at `i + 0.5`); may lie outside the frame
    /// if the tip does.
    pub tip_px: [f64; 2],
    /// Side of the image, px (0 before the first render).
    pub size_px: usize,
    scratch: Scratch,
}

impl Frame {
    /// An empty frame, to be filled by [`Renderer::frame`].
    pub fn new() -> Self {
        Self::default()
    }
}

/// A rendered tip crop I_t with its ground truth, centred on the tip, at crop resolution.
#[derive(Debug, Default, Clone)]
pub struct Crop {
    /// Gray pixels, `size_px x size_px`, row-major, y down, axis-aligned with the frame.
    pub pixels: Vec<u8>,
    /// Wire ground-truth mask, same layout, 0 or 1.
    pub mask: Vec<u8>,
    /// Tip position in crop pixels: always the crop centre `(size_px / 2, size_px / 2)`.
    pub tip_px: [f64; 2],
    /// Side of the crop, px (0 before the first render).
    pub size_px: usize,
    scratch: Scratch,
}

impl Crop {
    /// An empty crop, to be filled by [`Renderer::crop`].
    pub fn new() -> Self {
        Self::default()
    }
}

/// The renderer of one anatomy: projection and precomputed static roadmap.
#[derive(Debug, Clone)]
pub struct Renderer {
    cfg: RenderConfig,
    proj: Projection,
    roadmap: Vec<f32>,
    wire_att: f32,
    crop_mm_per_px: f64,
}

/// Edges longer than this are drawn as a curve, mm. Every edge of a uniform rod is shorter (at most
/// 1.5 segments: 4.5 mm for the 0.035"), so only the graded rod's long proximal edges are affected.
const CURVE_EDGES_ABOVE_MM: f64 = 6.0;
/// Length of the pieces a long edge is drawn in, mm.
const CURVE_PIECE_MM: f64 = 2.0;

/// Calls `emit` with the wire's nodes in order and, inside each edge longer than
/// [`CURVE_EDGES_ABOVE_MM`], points of the Catmull–Rom curve through the nodes, so the graded rod's
/// 20 mm proximal edges image as the bent wire they stand for, not as chords.
fn for_each_drawn_point(wire_mm: &[Vector3<f64>], mut emit: impl FnMut(&Vector3<f64>)) {
    for (i, p1) in wire_mm.iter().enumerate() {
        emit(p1);
        let Some(p2) = wire_mm.get(i + 1) else {
            break;
        };
        let len = (p2 - p1).norm();
        if len <= CURVE_EDGES_ABOVE_MM {
            continue;
        }
        // Where the wire ends, the missing neighbour extrapolates the parabola through the three
        // nearest nodes (a straight line if there are only two).
        let before = i.checked_sub(1).and_then(|j| wire_mm.get(j)).copied();
        let after = wire_mm.get(i + 2).copied();
        let p0 =
            before.unwrap_or_else(|| after.map_or(p1 * 2.0 - p2, |p3| p1 * 3.0 - p2 * 3.0 + p3));
        let p3 =
            after.unwrap_or_else(|| before.map_or(p2 * 2.0 - p1, |p0| p2 * 3.0 - p1 * 3.0 + p0));
        let pieces = (len / CURVE_PIECE_MM).ceil() as usize;
        for k in 1..pieces {
            let t = k as f64 / pieces as f64;
            let (t2, t3) = (t * t, t * t * t);
            let q = (p1 * 2.0
                + (p2 - p0) * t
                + (p0 * 2.0 - p1 * 5.0 + p2 * 4.0 - p3) * t2
                + (p1 * 3.0 - p0 - p2 * 3.0 + p3) * t3)
                * 0.5;
            emit(&q);
        }
    }
}

fn check_wire(wire_mm: &[Vector3<f64>], wire_radius_mm: f64) -> Result<(), RenderError> {
    if wire_mm.is_empty() {
        return Err(RenderError::EmptyWire);
    }
    if let Some(index) = wire_mm
        .iter()
        .position(|p| !p.iter().all(|c| c.is_finite()))
    {
        return Err(RenderError::NonFiniteWire { index });
    }
    if !(wire_radius_mm.is_finite() && wire_radius_mm > 0.0) {
        return Err(RenderError::InvalidWireRadius(wire_radius_mm));
    }
    Ok(())
}

/// Marks the pixel that holds `tip` (if inside the image).
fn mark_tip(mask: &mut [u8], w: usize, h: usize, tip: [f64; 2]) {
    let (x, y) = (tip[0].floor(), tip[1].floor());
    if x >= 0.0
        && y >= 0.0
        && x < w as f64
        && y < h as f64
        && let Some(m) = mask.get_mut(y as usize * w + x as usize)
    {
        *m = 1;
    }
}

impl Renderer {
    /// Validates the config, fits the anatomy into the frame and precomputes the roadmap.
    pub fn new(anatomy: &Anatomy, cfg: &RenderConfig) -> Result<Self, RenderError> {
        cfg.validate()?;
        raster::validate_anatomy(anatomy)?;
        let proj = Projection::fit(anatomy, cfg)?;
        let roadmap = raster::build_roadmap(anatomy, &proj, cfg);
        Ok(Self {
            cfg: cfg.clone(),
            roadmap,
            proj,
            wire_att: -(1.0 - cfg.wire_contrast).ln() as f32,
            crop_mm_per_px: cfg.crop_fov_mm / cfg.crop_size_px as f64,
        })
    }

    /// The config this renderer was built with.
    pub fn config(&self) -> &RenderConfig {
        &self.cfg
    }

    /// Frame pixel spacing, mm per px (same along x and y).
    pub fn mm_per_px(&self) -> f64 {
        self.proj.mm_per_px
    }

    /// Crop pixel spacing, mm per px (`crop_fov_mm / crop_size_px`).
    pub fn crop_mm_per_px(&self) -> f64 {
        self.crop_mm_per_px
    }

    /// The tip crop cut from a full frame (`image_size_px`² gray pixels, as a camera gives it) around
    /// the frame point `center_px`, at the crop's spacing (bilinear, edges clamped): what a deployed
    /// classifier sees, centred on the perceived tip. [`Renderer::crop`] renders the same view from
    /// the simulator's wire instead. `out` gets `crop_size_px`² pixels.
    pub fn crop_from_frame(
        &self,
        frame: &[u8],
        center_px: [f64; 2],
        out: &mut Vec<u8>,
    ) -> Result<(), RenderError> {
        let n = self.cfg.image_size_px;
        if frame.len() != n * n {
            return Err(RenderError::BufferSize {
                width: n,
                height: n,
                expected: n * n,
                got: frame.len(),
            });
        }
        if !(center_px[0].is_finite() && center_px[1].is_finite()) {
            return Err(RenderError::InvalidConfig {
                field: "center_px",
                reason: format!("must be finite, got {center_px:?}"),
            });
        }
        let c = self.cfg.crop_size_px;
        let tab = |t: f64, i: usize| self.crop_tap(t, i);
        let xs: Vec<(usize, usize, f64)> = (0..c).map(|i| tab(center_px[0], i)).collect();
        out.clear();
        out.reserve(c * c);
        let px = |y: usize, x: usize| f64::from(frame.get(y * n + x).copied().unwrap_or(0));
        for j in 0..c {
            let (y0, y1, wy) = tab(center_px[1], j);
            for &(x0, x1, wx) in &xs {
                let top = px(y0, x0) + wx * (px(y0, x1) - px(y0, x0));
                let bot = px(y1, x0) + wx * (px(y1, x1) - px(y1, x0));
                out.push((top + wy * (bot - top)).round().clamp(0.0, 255.0) as u8);
            }
        }
        Ok(())
    }

    /// The bilinear tap of crop pixel `i` along one frame axis, for a crop centred on frame
    /// coordinate `centre_px`: the two frame pixels either side (clamped to the frame) and the
    /// weight of the second. Shared by [`Renderer::crop`] and [`Renderer::crop_from_frame`], so the
    /// rendered and the cut crop sample the frame at the same points.
    fn crop_tap(&self, centre_px: f64, i: usize) -> (usize, usize, f64) {
        let n = self.cfg.image_size_px;
        let k = self.crop_mm_per_px / self.proj.mm_per_px;
        let half = self.cfg.crop_size_px as f64 * 0.5;
        let f = (centre_px + (i as f64 + 0.5 - half) * k - 0.5).clamp(0.0, (n - 1) as f64);
        let i0 = f.floor();
        let i0u = i0 as usize;
        (i0u, (i0u + 1).min(n - 1), f - i0)
    }

    /// Side of the full frame, px.
    pub fn image_size_px(&self) -> usize {
        self.cfg.image_size_px
    }

    /// Side of the tip crop, px.
    pub fn crop_size_px(&self) -> usize {
        self.cfg.crop_size_px
    }

    /// Unit view direction in the world (`view_right x view_down`; -z for the default AP view).
    pub fn view_dir(&self) -> Vector3<f64> {
        self.proj.view
    }

    /// The precomputed static roadmap (vessels, distractors, vignette) in gray levels before drift
    /// and noise, `image_size_px^2` values, row-major.
    pub fn roadmap(&self) -> &[f32] {
        &self.roadmap
    }

    /// Projects a world point (mm) to frame pixel coordinates `(x, y)`.
    pub fn world_to_pixel(&self, p: &Vector3<f64>) -> [f64; 2] {
        self.proj.world_to_pixel(p)
    }

    /// The world point (mm) seen at frame pixel coordinates `px`, on the plane through the
    /// anatomy's bounding-box centre perpendicular to the view direction.
    pub fn pixel_to_world_plane(&self, px: [f64; 2]) -> Vector3<f64> {
        self.proj.pixel_to_world_plane(px)
    }

    /// Renders the full frame of the wire `wire_mm` (tip first) into `out`.
    ///
    /// Errors: [`RenderError::EmptyWire`], [`RenderError::NonFiniteWire`],
    /// [`RenderError::InvalidWireRadius`]; `out` is left unchanged then.
    pub fn frame(
        &self,
        wire_mm: &[Vector3<f64>],
        wire_radius_mm: f64,
        seed: u64,
        out: &mut Frame,
    ) -> Result<(), RenderError> {
        check_wire(wire_mm, wire_radius_mm)?;
        let n = self.cfg.image_size_px;
        let sc = &mut out.scratch;
        out.size_px = n;
        out.pixels.resize(n * n, 0);
        out.mask.clear();
        out.mask.resize(n * n, 0);
        sc.work.clear();
        sc.work.extend_from_slice(&self.roadmap);
        sc.wire_px.clear();
        let (proj, px) = (&self.proj, &mut sc.wire_px);
        for_each_drawn_point(wire_mm, |p| px.push(proj.world_to_pixel(p)));
        let r_px = (wire_radius_mm / self.proj.mm_per_px).max(0.5 * self.cfg.wire_min_width_px);
        let mut canvas = Canvas {
            w: n,
            h: n,
            base: &self.roadmap,
            work: &mut sc.work,
            mask: &mut out.mask,
            wire: &mut sc.wire,
        };
        raster::draw_wire(&mut canvas, &sc.wire_px, r_px, self.wire_att);
        let Some(&tip) = sc.wire_px.first() else {
            return Err(RenderError::EmptyWire);
        };
        mark_tip(&mut out.mask, n, n, tip);
        out.tip_px = tip;
        let inv = 1.0 / n as f64;
        let fc = FrameCoords {
            x0: 0.5 * inv,
            dx: inv,
            y0: 0.5 * inv,
            dy: inv,
        };
        post::finish(
            &Post::new(&self.cfg, seed, SALT_FRAME),
            fc,
            n,
            n,
            &sc.work,
            &mut sc.post,
            &mut out.pixels,
        );
        Ok(())
    }

    /// Renders the tip crop I_t (centred on `wire_mm[0]`, axis-aligned with the frame) directly at
    /// crop resolution into `out`: the roadmap is sampled bilinearly from the precomputed buffer
    /// (edge values outside the frame), the wire is drawn at crop scale, then the same drift, noise
    /// and blur as a frame. Errors as [`Renderer::frame`].
    // Indexing: `crop_tap` clamps the taps to the `n x n` roadmap and `base` holds `c * c`
    // pixels; the per-pixel resampling.
    #[allow(clippy::indexing_slicing)]
    pub fn crop(
        &self,
        wire_mm: &[Vector3<f64>],
        wire_radius_mm: f64,
        seed: u64,
        out: &mut Crop,
    ) -> Result<(), RenderError> {
        check_wire(wire_mm, wire_radius_mm)?;
        let n = self.cfg.image_size_px;
        let c = self.cfg.crop_size_px;
        let sc = &mut out.scratch;
        out.size_px = c;
        out.pixels.resize(c * c, 0);
        out.mask.clear();
        out.mask.resize(c * c, 0);
        // Frame px per crop px, and the frame position of the tip.
        let k = self.crop_mm_per_px / self.proj.mm_per_px;
        let Some(tip_mm) = wire_mm.first() else {
            return Err(RenderError::EmptyWire);
        };
        let tip = self.proj.world_to_pixel(tip_mm);
        let half = c as f64 * 0.5;
        let tab = |t: f64, i: usize| {
            let (i0, i1, w) = self.crop_tap(t, i);
            (i0 as u32, i1 as u32, w as f32)
        };
        sc.xtab.clear();
        sc.xtab.extend((0..c).map(|i| tab(tip[0], i)));
        sc.base.resize(c * c, 0.0);
        let rm = &self.roadmap;
        for j in 0..c {
            let (y0, y1, wy) = tab(tip[1], j);
            let (r0, r1) = (
                &rm[y0 as usize * n..(y0 as usize + 1) * n],
                &rm[y1 as usize * n..(y1 as usize + 1) * n],
            );
            for (b, &(x0, x1, wx)) in sc.base[j * c..(j + 1) * c].iter_mut().zip(&sc.xtab) {
                let (x0, x1) = (x0 as usize, x1 as usize);
                let top = r0[x0] + wx * (r0[x1] - r0[x0]);
                let bot = r1[x0] + wx * (r1[x1] - r1[x0]);
                *b = top + wy * (bot - top);
            }
        }
        sc.work.clear();
        sc.work.extend_from_slice(&sc.base);
        let inv_k = 1.0 / k;
        sc.wire_px.clear();
        let (proj, px) = (&self.proj, &mut sc.wire_px);
        for_each_drawn_point(wire_mm, |p| {
            let q = proj.world_to_pixel(p);
            px.push([
                (q[0] - tip[0]) * inv_k + half,
                (q[1] - tip[1]) * inv_k + half,
            ]);
        });
        let r_px = (wire_radius_mm / self.crop_mm_per_px).max(0.5 * self.cfg.wire_min_width_px);
        let mut canvas = Canvas {
            w: c,
            h: c,
            base: &sc.base,
            work: &mut sc.work,
            mask: &mut out.mask,
            wire: &mut sc.wire,
        };
        raster::draw_wire(&mut canvas, &sc.wire_px, r_px, self.wire_att);
        mark_tip(&mut out.mask, c, c, [half, half]);
        out.tip_px = [half, half];
        let inv = 1.0 / n as f64;
        let fc = FrameCoords {
            x0: (tip[0] + (0.5 - half) * k) * inv,
            dx: k * inv,
            y0: (tip[1] + (0.5 - half) * k) * inv,
            dy: k * inv,
        };
        post::finish(
            &Post::new(&self.cfg, seed, SALT_CROP),
            fc,
            c,
            c,
            &sc.work,
            &mut sc.post,
            &mut out.pixels,
        );
        Ok(())
    }
}

#[cfg(test)]
mod curve_tests {
    #![allow(clippy::unwrap_used)] // tests fail loudly by design
    use super::*;

    fn drawn(wire: &[Vector3<f64>]) -> Vec<Vector3<f64>> {
        let mut out = Vec::new();
        for_each_drawn_point(wire, |p| out.push(*p));
        out
    }

    #[test]
    fn a_uniform_rod_is_drawn_through_its_nodes_only() {
        // 3 mm edges and a 4.4 mm last edge (a uniform 0.035" rod): nothing is added.
        let mut wire: Vec<Vector3<f64>> = (0..40)
            .map(|k| Vector3::new(3.0 * k as f64, (0.1 * k as f64).sin(), 0.0))
            .collect();
        wire.push(Vector3::new(3.0 * 39.0 + 4.4, 0.0, 0.0));
        assert_eq!(drawn(&wire), wire);
    }

    #[test]
    fn long_edges_are_drawn_on_the_curve_they_stand_for() {
        // Nodes 20 mm apart on a 40 mm circle: a chord strays 1.27 mm inside it; the drawn points
        // stay within 0.2 mm of it (0.1 mm on the interior edges), every node still drawn, in order.
        let r = 40.0;
        let step = 2.0 * (10.0f64 / r).asin();
        let wire: Vec<Vector3<f64>> = (0..6)
            .map(|k| {
                let a = step * k as f64;
                Vector3::new(r * a.cos(), r * a.sin(), 0.0)
            })
            .collect();
        let pts = drawn(&wire);
        assert!(pts.len() >= wire.len() + 5 * 9, "{} points", pts.len());
        let mut next = 0;
        for p in &pts {
            if next < wire.len() && (p - wire[next]).norm() < 1e-12 {
                next += 1;
            }
            // Every point, end edges included (extrapolated neighbours), is far closer to the
            // circle than the chord's 1.27 mm.
            assert!(
                (p.norm() - r).abs() < 0.2,
                "{p:?} is {} from the circle",
                p.norm() - r
            );
        }
        assert_eq!(next, wire.len());
        let interior: Vec<_> = pts
            .iter()
            .filter(|p| {
                let a = p.y.atan2(p.x);
                a > step + 1e-9 && a < 4.0 * step - 1e-9
            })
            .collect();
        assert!(!interior.is_empty());
        for p in interior {
            assert!((p.norm() - r).abs() < 0.1, "{p:?}: {}", p.norm() - r);
        }
    }
}
