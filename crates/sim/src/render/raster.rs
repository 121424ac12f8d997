//! Geometry: the orthographic projection, the static roadmap (vessels, distractors, vignette) and
//! the wire capsules.

use super::rng;
use super::{RenderConfig, RenderError};
use crate::anatomy::Anatomy;
use nalgebra::Vector3;

/// Orthographic projection of the world (mm) onto the frame (px, pixel centres at `i + 0.5`).
#[derive(Debug, Clone)]
pub(crate) struct Projection {
    pub right: Vector3<f64>,
    pub down: Vector3<f64>,
    /// Unit view direction (`right x down`), pointing from the source to the detector.
    pub view: Vector3<f64>,
    /// Anatomy bounding-box centre, mm: the depth of `pixel_to_world_plane`.
    pub centre_world: Vector3<f64>,
    /// Image-plane coordinates (along `right`, `down`) of the frame centre, mm.
    pub centre_u_mm: f64,
    pub centre_v_mm: f64,
    pub mm_per_px: f64,
    pub half_px: f64,
}

/// View axes for an anatomy: look along the axis of its smallest extent (see `RenderConfig::auto_view`).
fn auto_axes(anatomy: &Anatomy) -> (Vector3<f64>, Vector3<f64>) {
    let mut lo = Vector3::repeat(f64::INFINITY);
    let mut hi = Vector3::repeat(f64::NEG_INFINITY);
    for b in &anatomy.branches {
        for p in &b.points_mm {
            lo = lo.inf(p);
            hi = hi.sup(p);
        }
    }
    let ext = hi - lo;
    if !ext.iter().all(|v| v.is_finite()) {
        return (Vector3::x(), -Vector3::y());
    }
    if ext.y <= ext.x && ext.y <= ext.z {
        (Vector3::x(), -Vector3::z())
    } else if ext.x <= ext.y && ext.x <= ext.z {
        (Vector3::y(), -Vector3::z())
    } else {
        (Vector3::x(), -Vector3::y())
    }
}

impl Projection {
    pub fn fit(anatomy: &Anatomy, cfg: &RenderConfig) -> Result<Self, RenderError> {
        let (right, down) = if cfg.auto_view {
            auto_axes(anatomy)
        } else {
            (Vector3::from(cfg.view_right), Vector3::from(cfg.view_down))
        };
        let view = right.cross(&down);
        let mut lo3 = Vector3::repeat(f64::INFINITY);
        let mut hi3 = Vector3::repeat(f64::NEG_INFINITY);
        let (mut ulo, mut uhi, mut vlo, mut vhi) = (
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        );
        let mut add = |p: &Vector3<f64>, r: f64| {
            lo3 = lo3.inf(p);
            hi3 = hi3.sup(p);
            let (u, v) = (p.dot(&right), p.dot(&down));
            ulo = ulo.min(u - r);
            uhi = uhi.max(u + r);
            vlo = vlo.min(v - r);
            vhi = vhi.max(v + r);
        };
        for b in &anatomy.branches {
            for (p, r) in b.points_mm.iter().zip(&b.radii_mm) {
                add(p, *r);
            }
        }
        if anatomy.insertion_mm.iter().all(|c| c.is_finite()) {
            add(&anatomy.insertion_mm, 0.0);
        }
        let extent = (uhi - ulo).max(vhi - vlo);
        let usable_px = cfg.image_size_px as f64 - 2.0 * cfg.margin_px;
        let mm_per_px = extent / usable_px;
        if !(mm_per_px.is_finite() && mm_per_px > 0.0) {
            return Err(RenderError::InvalidAnatomy(format!(
                "projected extent is {extent} mm; need a finite, non-zero extent"
            )));
        }
        Ok(Self {
            right,
            down,
            view,
            centre_world: (lo3 + hi3) * 0.5,
            centre_u_mm: 0.5 * (ulo + uhi),
            centre_v_mm: 0.5 * (vlo + vhi),
            mm_per_px,
            half_px: cfg.image_size_px as f64 * 0.5,
        })
    }

    #[inline]
    pub fn world_to_pixel(&self, p: &Vector3<f64>) -> [f64; 2] {
        [
            (p.dot(&self.right) - self.centre_u_mm) / self.mm_per_px + self.half_px,
            (p.dot(&self.down) - self.centre_v_mm) / self.mm_per_px + self.half_px,
        ]
    }

    pub fn pixel_to_world_plane(&self, px: [f64; 2]) -> Vector3<f64> {
        let u = (px[0] - self.half_px) * self.mm_per_px + self.centre_u_mm;
        let v = (px[1] - self.half_px) * self.mm_per_px + self.centre_v_mm;
        let c = self.centre_world;
        c + self.right * (u - c.dot(&self.right)) + self.down * (v - c.dot(&self.down))
    }
}

/// Checks that every branch has finite points and non-negative finite radii, one per point.
pub(crate) fn validate_anatomy(anatomy: &Anatomy) -> Result<(), RenderError> {
    if anatomy.branches.iter().all(|b| b.points_mm.is_empty()) {
        return Err(RenderError::InvalidAnatomy("no centreline points".into()));
    }
    for b in &anatomy.branches {
        if b.points_mm.len() != b.radii_mm.len() {
            return Err(RenderError::InvalidAnatomy(format!(
                "branch `{}` has {} points but {} radii",
                b.name,
                b.points_mm.len(),
                b.radii_mm.len()
            )));
        }
        if let Some(i) = b
            .points_mm
            .iter()
            .position(|p| !p.iter().all(|c| c.is_finite()))
        {
            return Err(RenderError::InvalidAnatomy(format!(
                "branch `{}` point {i} is not finite",
                b.name
            )));
        }
        if let Some(i) = b
            .radii_mm
            .iter()
            .position(|r| !(r.is_finite() && *r >= 0.0))
        {
            return Err(RenderError::InvalidAnatomy(format!(
                "branch `{}` radius {i} is not finite and >= 0",
                b.name
            )));
        }
    }
    Ok(())
}

/// Ceiling of a finite, non-negative value without a libm call (no SSE4.1 in the baseline target).
#[inline(always)]
fn ceil_nonneg(v: f64) -> usize {
    let t = v as usize;
    if (t as f64) < v { t + 1 } else { t }
}

/// Integer pixel box `[x0, x1) x [y0, y1)` covering a disc-swept segment, clamped to the image;
/// `None` when it misses the image (or a coordinate is NaN).
#[inline]
fn pixel_box(
    a: [f64; 2],
    b: [f64; 2],
    r: f64,
    w: usize,
    h: usize,
) -> Option<(usize, usize, usize, usize)> {
    let (wf, hf) = (w as f64, h as f64);
    let (xlo, xhi) = (a[0].min(b[0]) - r, a[0].max(b[0]) + r);
    let (ylo, yhi) = (a[1].min(b[1]) - r, a[1].max(b[1]) + r);
    // Written so that NaN fails and ends here.
    if !(xhi > 0.0 && yhi > 0.0 && xlo < wf && ylo < hf) {
        return None;
    }
    // Truncation is the floor for non-negative values.
    let (x0, y0) = (xlo.max(0.0) as usize, ylo.max(0.0) as usize);
    let (x1, y1) = (ceil_nonneg(xhi.min(wf)), ceil_nonneg(yhi.min(hf)));
    if x0 < x1 && y0 < y1 {
        Some((x0, x1, y0, y1))
    } else {
        None
    }
}

/// Path length through each pixel's lumen (mm), max over all branch segments (a union of the
/// segment frusta), with the 1/sin(tilt) lengthening of segments seen obliquely (capped at 4).
// Indexing: `k1 <= m - 1` (with radii per point, `validate_anatomy`) and the pixel box is clipped
// to the `n x n` image; the rasteriser.
#[allow(clippy::indexing_slicing)]
fn vessel_chord_mm(anatomy: &Anatomy, proj: &Projection, n: usize) -> Vec<f32> {
    let mut chord = vec![0.0f32; n * n];
    let s = proj.mm_per_px;
    for br in &anatomy.branches {
        let m = br.points_mm.len();
        let segs = if m == 1 { 1 } else { m.saturating_sub(1) };
        for k in 0..segs {
            let k1 = (k + 1).min(m - 1);
            let (p0, p1) = (br.points_mm[k], br.points_mm[k1]);
            let (r0, r1) = (br.radii_mm[k] / s, br.radii_mm[k1] / s);
            let (a, b) = (proj.world_to_pixel(&p0), proj.world_to_pixel(&p1));
            let len3 = (p1 - p0).norm();
            let len2 = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt() * s;
            let secant = if len3 <= 1e-9 {
                1.0
            } else if len2 <= len3 / 4.0 {
                4.0
            } else {
                len3 / len2
            };
            let Some((x0, x1, y0, y1)) = pixel_box(a, b, r0.max(r1) + 1.0, n, n) else {
                continue;
            };
            let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
            let l2 = dx * dx + dy * dy;
            let inv = if l2 > 1e-12 { 1.0 / l2 } else { 0.0 };
            let scale = 2.0 * s * secant;
            for y in y0..y1 {
                let py = y as f64 + 0.5 - a[1];
                let row = &mut chord[y * n..(y + 1) * n];
                for (x, c) in row.iter_mut().enumerate().take(x1).skip(x0) {
                    let px = x as f64 + 0.5 - a[0];
                    let t = ((px * dx + py * dy) * inv).clamp(0.0, 1.0);
                    let (ex, ey) = (px - t * dx, py - t * dy);
                    let r = r0 + t * (r1 - r0);
                    let q = r * r - (ex * ex + ey * ey);
                    if q > 0.0 {
                        let v = (scale * q.sqrt()) as f32;
                        if v > *c {
                            *c = v;
                        }
                    }
                }
            }
        }
    }
    chord
}

/// Median lumen radius over all points with a positive radius, mm.
fn median_radius_mm(anatomy: &Anatomy) -> Option<f64> {
    let mut r: Vec<f64> = anatomy
        .branches
        .iter()
        .flat_map(|b| b.radii_mm.iter().copied())
        .filter(|r| *r > 0.0)
        .collect();
    if r.is_empty() {
        return None;
    }
    r.sort_by(f64::total_cmp);
    r.get(r.len() / 2).copied()
}

/// Adds the attenuation of the static distractors (image-space structures) to `att`.
// Indexing: pixel boxes are clipped to the `n x n` image that `att` holds; the rasteriser.
#[allow(clippy::indexing_slicing)]
fn add_distractors(
    att: &mut [f32],
    n: usize,
    cfg: &RenderConfig,
    anatomy: &Anatomy,
    mm_per_px: f64,
) {
    if cfg.distractor_count == 0 || cfg.distractor_contrast <= 0.0 {
        return;
    }
    let mut st = rng::mix64(
        rng::fnv1a(anatomy.name.as_bytes()) ^ rng::mix64(cfg.distractor_seed ^ 0xD157_AC70),
    );
    let peak = -(1.0 - cfg.distractor_contrast).ln();
    let inv_n = 1.0 / n as f64;
    for i in 0..cfg.distractor_count {
        match i % 3 {
            // Rib-like band: a gently curved, soft-edged band crossing the frame.
            0 => {
                let y0 = rng::range(&mut st, 0.15, 0.85);
                let slope = rng::range(&mut st, -0.4, 0.4);
                let curv = rng::range(&mut st, -0.8, 0.8);
                let half_w = rng::range(&mut st, 0.025, 0.045);
                let amp = peak * rng::range(&mut st, 0.6, 1.0);
                for y in 0..n {
                    let yn = (y as f64 + 0.5) * inv_n;
                    for x in 0..n {
                        let xn = (x as f64 + 0.5) * inv_n - 0.5;
                        let yc = y0 + slope * xn + curv * xn * xn;
                        let dydx = slope + 2.0 * curv * xn;
                        let d = (yn - yc) / (1.0 + dydx * dydx).sqrt() / half_w;
                        if d.abs() < 4.0 {
                            att[y * n + x] += (amp * (-d * d).exp()) as f32;
                        }
                    }
                }
            }
            // Soft blob (vertebral body, soft tissue): an oriented Gaussian ellipse.
            1 => {
                let (cx, cy) = (rng::range(&mut st, 0.2, 0.8), rng::range(&mut st, 0.2, 0.8));
                let (sa, sb) = (
                    rng::range(&mut st, 0.05, 0.12),
                    rng::range(&mut st, 0.04, 0.09),
                );
                let th = rng::range(&mut st, 0.0, std::f64::consts::PI);
                let (c, s) = (th.cos(), th.sin());
                let amp = peak * rng::range(&mut st, 0.5, 0.9);
                for y in 0..n {
                    let dy = (y as f64 + 0.5) * inv_n - cy;
                    for x in 0..n {
                        let dx = (x as f64 + 0.5) * inv_n - cx;
                        let (a, b) = ((c * dx + s * dy) / sa, (-s * dx + c * dy) / sb);
                        let q = 0.5 * (a * a + b * b);
                        if q < 12.0 {
                            att[y * n + x] += (amp * (-q).exp()) as f32;
                        }
                    }
                }
            }
            // Catheter shadow: a thin tube (about 2 mm across) running top to bottom.
            _ => {
                let x0 = rng::range(&mut st, 0.15, 0.85);
                let slope = rng::range(&mut st, -0.3, 0.3);
                let curv = rng::range(&mut st, -0.5, 0.5);
                let r_px = (1.0 / mm_per_px).max(1.0);
                let amp = -(1.0 - (2.0 * cfg.distractor_contrast).min(0.6)).ln();
                for y in 0..n {
                    let yn = (y as f64 + 0.5) * inv_n - 0.5;
                    let xc = (x0 + slope * yn + curv * yn * yn) * n as f64;
                    let dxdy = slope + 2.0 * curv * yn;
                    let k = 1.0 / (1.0 + dxdy * dxdy).sqrt();
                    let lo = (xc - r_px / k - 1.0).floor().max(0.0) as usize;
                    let hi = ((xc + r_px / k + 1.0).ceil().max(0.0) as usize).min(n);
                    for x in lo..hi {
                        let d = (x as f64 + 0.5 - xc) * k / r_px;
                        if d.abs() < 1.0 {
                            att[y * n + x] += (amp * (1.0 - d * d).sqrt()) as f32;
                        }
                    }
                }
            }
        }
    }
}

/// The static roadmap in gray levels (0..255, f32): background x vignette x vessel and distractor
/// transmission.
// Indexing: `att` is `n x n` and `x, y < n`; the per-pixel pass.
#[allow(clippy::indexing_slicing)]
pub(crate) fn build_roadmap(anatomy: &Anatomy, proj: &Projection, cfg: &RenderConfig) -> Vec<f32> {
    let n = cfg.image_size_px;
    let mut att = vessel_chord_mm(anatomy, proj, n);
    let mu_per_mm = match median_radius_mm(anatomy) {
        Some(r) if cfg.vessel_contrast > 0.0 => -(1.0 - cfg.vessel_contrast).ln() / (2.0 * r),
        _ => 0.0,
    } as f32;
    for a in att.iter_mut() {
        *a *= mu_per_mm;
    }
    add_distractors(&mut att, n, cfg, anatomy, proj.mm_per_px);
    let bg = (255.0 * cfg.background) as f32;
    let half = n as f64 * 0.5;
    let inv_r2 = 1.0 / (2.0 * half * half);
    for y in 0..n {
        let dy = y as f64 + 0.5 - half;
        for x in 0..n {
            let dx = x as f64 + 0.5 - half;
            let vig = (1.0 - cfg.vignette * (dx * dx + dy * dy) * inv_r2) as f32;
            let i = y * n + x;
            att[i] = bg * vig * (-att[i]).exp();
        }
    }
    att
}

/// Per-pixel state of [`draw_wire`]'s passes, kept between frames (reset where the last frame drew).
#[derive(Debug, Default, Clone)]
pub(crate) struct WireScratch {
    /// Index of the last segment that reached the pixel; `u32::MAX` where none has.
    last_seg: Vec<u32>,
    /// Largest attenuation profile of the pass now over the pixel.
    pass: Vec<f32>,
    /// Summed profiles of the earlier passes over the pixel.
    done: Vec<f32>,
    /// Pixels reached this frame.
    touched: Vec<u32>,
    /// Arc length of each polyline point from the first, px.
    arc: Vec<f64>,
}

/// Where the wire is drawn: a `w x h` canvas with the wire-free image `base`, the image being
/// composed `work` (initialised to `base`) and the ground-truth mask.
pub(crate) struct Canvas<'a> {
    pub w: usize,
    pub h: usize,
    pub base: &'a [f32],
    pub work: &'a mut [f32],
    pub mask: &'a mut [u8],
    pub wire: &'a mut WireScratch,
}

/// Draws the wire polyline (pixel coordinates) as capsules with the attenuation profile
/// `att_centre * sqrt(1 - (d / r_edge)^2)`, `r_edge = r_px + 0.5` for anti-aliasing; the mask marks
/// `d <= r_px`. Within one pass of the wire over a pixel (consecutive segments, whose capsules
/// overlap at their joints) the profile is the largest of its capsules', so joints are not darkened
/// twice; separate passes (the wire folded back over itself, a loop crossing its shaft: segments
/// more than a wire width apart along the wire) add their profiles, as the attenuation of two
/// strands of wire in one ray does. The pixel's transmission is `exp(-sum)` times `base`.
// Indexing: `k, k + 1` are clamped to the polyline, the pixel box is clipped to the `w x h`
// canvas whose buffers hold `w * h` pixels, and the scratch buffers are resized to `w * h`; the
// rasteriser.
#[allow(clippy::indexing_slicing)]
pub(crate) fn draw_wire(c: &mut Canvas<'_>, pts_px: &[[f64; 2]], r_px: f64, att_centre: f32) {
    let r_edge = r_px + 0.5;
    let (re2, rm2) = (r_edge * r_edge, r_px * r_px);
    let inv_re2 = 1.0 / re2;
    // Segments that reach one pixel and lie closer than this along the wire are one pass.
    let join_px = 2.0 * r_edge;
    let n = c.w * c.h;
    let ws = &mut *c.wire;
    if ws.last_seg.len() != n {
        ws.last_seg.clear();
        ws.last_seg.resize(n, u32::MAX);
        ws.pass.clear();
        ws.pass.resize(n, 0.0);
        ws.done.clear();
        ws.done.resize(n, 0.0);
        ws.touched.clear();
    }
    ws.arc.clear();
    let mut acc = 0.0;
    for (k, p) in pts_px.iter().enumerate() {
        if k > 0 {
            let q = pts_px[k - 1];
            acc += ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt();
        }
        ws.arc.push(acc);
    }
    let segs = if pts_px.len() == 1 {
        1
    } else {
        pts_px.len().saturating_sub(1)
    };
    for k in 0..segs {
        let a = pts_px[k];
        let b = pts_px[(k + 1).min(pts_px.len() - 1)];
        let Some((x0, x1, y0, y1)) = pixel_box(a, b, r_edge, c.w, c.h) else {
            continue;
        };
        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
        let l2 = dx * dx + dy * dy;
        let inv = if l2 > 1e-12 { 1.0 / l2 } else { 0.0 };
        let arc_start = ws.arc[k];
        for y in y0..y1 {
            let py = y as f64 + 0.5 - a[1];
            let row = y * c.w;
            for x in x0..x1 {
                let px = x as f64 + 0.5 - a[0];
                let t = ((px * dx + py * dy) * inv).clamp(0.0, 1.0);
                let (ex, ey) = (px - t * dx, py - t * dy);
                let d2 = ex * ex + ey * ey;
                if d2 < re2 {
                    let i = row + x;
                    let prof = ((1.0 - d2 * inv_re2) as f32).sqrt();
                    let last = ws.last_seg[i];
                    if last == u32::MAX {
                        ws.touched.push(i as u32);
                        ws.pass[i] = prof;
                    } else {
                        let last_end = ws.arc[(last as usize + 1).min(ws.arc.len() - 1)];
                        if arc_start - last_end > join_px {
                            ws.done[i] += ws.pass[i];
                            ws.pass[i] = prof;
                        } else if prof > ws.pass[i] {
                            ws.pass[i] = prof;
                        }
                    }
                    ws.last_seg[i] = k as u32;
                    if d2 <= rm2 {
                        c.mask[i] = 1;
                    }
                }
            }
        }
    }
    for &i in &ws.touched {
        let i = i as usize;
        let v = c.base[i] * (-att_centre * (ws.done[i] + ws.pass[i])).exp();
        if v < c.work[i] {
            c.work[i] = v;
        }
        ws.last_seg[i] = u32::MAX;
        ws.pass[i] = 0.0;
        ws.done[i] = 0.0;
    }
    ws.touched.clear();
}

#[cfg(test)]
mod wire_tests {
    #![allow(clippy::unwrap_used, clippy::indexing_slicing)] // tests fail loudly by design
    use super::*;

    const W: usize = 64;
    const ATT: f32 = 0.8;

    /// The composed image of `pts` on a uniform base of 1.0, drawn twice through one scratch (the
    /// second draw must not see the first's state).
    fn draw(pts: &[[f64; 2]], r_px: f64) -> Vec<f32> {
        let base = vec![1.0f32; W * W];
        let mut ws = WireScratch::default();
        let mut out = Vec::new();
        for _ in 0..2 {
            let mut work = base.clone();
            let mut mask = vec![0u8; W * W];
            let mut c = Canvas {
                w: W,
                h: W,
                base: &base,
                work: &mut work,
                mask: &mut mask,
                wire: &mut ws,
            };
            draw_wire(&mut c, pts, r_px, ATT);
            out = work;
        }
        out
    }

    fn at(img: &[f32], x: usize, y: usize) -> f32 {
        img[y * W + x]
    }

    #[test]
    fn one_pass_is_darkened_once_however_finely_it_is_cut() {
        // A straight wire along y = 32.5 drawn as 2 points or as 201 (joints every 0.2 px): the same
        // image, the centre row at exp(-ATT) (profile 1 on the axis) and nowhere darker.
        let coarse = draw(&[[8.0, 32.5], [56.0, 32.5]], 1.5);
        let fine: Vec<[f64; 2]> = (0..=240).map(|k| [8.0 + 0.2 * k as f64, 32.5]).collect();
        let fine = draw(&fine, 1.5);
        for (a, b) in coarse.iter().zip(&fine) {
            assert!((a - b).abs() < 1e-6, "{a} vs {b}");
        }
        let centre = at(&coarse, 30, 32);
        assert!((centre - (-ATT).exp()).abs() < 1e-3, "centre {centre}");
        assert!(coarse.iter().all(|&v| v >= (-ATT).exp() - 1e-6));
    }

    #[test]
    fn a_wire_folded_back_over_itself_images_two_strands_deep() {
        // Out along y = 32.5 and back along y = 32.9 (a hairpin, the strands 0.4 px apart): where they
        // overlap the transmission is the product of the two strands', as in an X-ray; the single
        // strand beyond the fold's end is as dark as an unfolded wire.
        let mut pts: Vec<[f64; 2]> = (0..=40).map(|k| [10.0 + k as f64, 32.5]).collect();
        pts.extend((0..=20).map(|k| [50.0 - k as f64, 32.9]));
        let folded = draw(&pts, 1.5);
        let single = draw(&[[10.0, 32.5], [50.0, 32.5]], 1.5);
        let back = draw(&[[50.0, 32.9], [30.0, 32.9]], 1.5);
        let (f, s, b) = (at(&folded, 40, 32), at(&single, 40, 32), at(&back, 40, 32));
        assert!((f - s * b).abs() < 1e-4, "folded {f}, strands {s} and {b}");
        assert!(f < 0.6 * s);
        // Past the returning strand's end (x = 30) only the first strand lies.
        let (f, s) = (at(&folded, 20, 32), at(&single, 20, 32));
        assert!((f - s).abs() < 1e-6, "{f} vs {s}");
    }

    #[test]
    fn a_loop_crossing_its_shaft_is_darker_at_the_crossing() {
        // Right along y = 20.5, down, then up across the first run at x = 40.5: the crossing pixel
        // has both strands' attenuation, a pixel on one strand only has one.
        let mut pts: Vec<[f64; 2]> = (0..=30).map(|k| [10.0 + k as f64, 20.5]).collect();
        pts.extend((1..=20).map(|k| [40.0 + 0.5 * k as f64 / 20.0, 20.5 + k as f64]));
        pts.extend((1..=30).map(|k| [40.5, 40.5 - k as f64]));
        let img = draw(&pts, 1.0);
        let one = (-ATT).exp();
        let crossing = at(&img, 40, 20);
        assert!(
            crossing < one * one * 1.05,
            "crossing {crossing}, one strand {one}"
        );
        assert!((at(&img, 25, 20) - one).abs() < 2e-2);
    }
}
