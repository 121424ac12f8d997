//! Per-image post-processing: contrast drift, quantum-like noise, separable box blur, 8-bit
//! quantisation.

use super::RenderConfig;
use super::rng;

/// Sum of the four bytes of a uniform u32 (Irwin-Hall, n = 4): mean 510, standard deviation
/// sqrt(4 * (256^2 - 1) / 12).
const IH4_MEAN: f32 = 510.0;
const IH4_INV_SD: f32 = 1.0 / 147.801_21;

/// Per-image parameters derived from the config and the seed.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Post {
    gain: f32,
    offset_gray: f32,
    tilt_x_gray: f32,
    tilt_y_gray: f32,
    sigma_pre_gray: f32,
    inv_bg_gray: f32,
    radius: usize,
    key1: u32,
    key2: u32,
}

/// Maps image pixel indices to normalised frame coordinates (`0..1` across the full frame), so
/// the drift gradient of a crop matches the frame at the same place: `x_n = x0 + dx * x`.
#[derive(Debug, Clone, Copy)]
pub(crate) struct FrameCoords {
    pub x0: f64,
    pub dx: f64,
    pub y0: f64,
    pub dy: f64,
}

/// Smooth value noise in [-1, 1] over the seed: random knots every `period` seeds, smoothstep
/// interpolation between them. `channel` selects an independent sequence.
fn drift_value(seed: u64, period: u64, channel: u64) -> f64 {
    let k = seed / period;
    let f = (seed % period) as f64 / period as f64;
    let knot = |k: u64| {
        let h = rng::mix64(k ^ rng::mix64(0xC0DE_D21F_0000 + channel));
        (h >> 11) as f64 * (2.0 / (1u64 << 53) as f64) - 1.0
    };
    let s = f * f * (3.0 - 2.0 * f);
    knot(k) + (knot(k.wrapping_add(1)) - knot(k)) * s
}

impl Post {
    /// `salt` separates the noise streams of frames and crops rendered with the same seed.
    pub fn new(cfg: &RenderConfig, seed: u64, salt: u64) -> Self {
        let amp = cfg.drift_amplitude;
        let p = cfg.drift_period_frames.max(1);
        let bg_gray = 255.0 * cfg.background;
        let half_amp_gray = 0.5 * amp * bg_gray;
        let k = rng::mix64(seed ^ rng::mix64(salt));
        let m = (2 * cfg.blur_radius_px + 1) as f64;
        Self {
            gain: (1.0 + amp * drift_value(seed, p, 0)) as f32,
            offset_gray: (half_amp_gray * drift_value(seed, p, 1)) as f32,
            tilt_x_gray: (half_amp_gray * drift_value(seed, p, 2)) as f32,
            tilt_y_gray: (half_amp_gray * drift_value(seed, p, 3)) as f32,
            // A box of side m averages m^2 independent samples: scale up so the output has sigma.
            sigma_pre_gray: (cfg.noise_sigma * m) as f32,
            inv_bg_gray: (1.0 / bg_gray) as f32,
            radius: cfg.blur_radius_px,
            key1: k as u32,
            key2: (k >> 32) as u32,
        }
    }
}

/// Reusable buffers of the post-processing.
#[derive(Debug, Default, Clone)]
pub(crate) struct PostScratch {
    pad: Vec<f32>,
    hbuf: Vec<f32>,
    colsum: Vec<f32>,
}

/// Drift, noise, blur and quantise the composed image `work` (`w x h`, gray levels) into `out`.
// Indexing: `work`, `hbuf` and `out` are `w * h`, `pad` is `w + 2r` and rows are clamped to
// `h - 1`; the per-pixel noise and box blur.
#[allow(clippy::indexing_slicing)]
pub(crate) fn finish(
    p: &Post,
    fc: FrameCoords,
    w: usize,
    h: usize,
    work: &[f32],
    s: &mut PostScratch,
    out: &mut [u8],
) {
    debug_assert_eq!(work.len(), w * h);
    debug_assert_eq!(out.len(), w * h);
    let r = p.radius;
    s.pad.resize(w + 2 * r, 0.0);
    s.hbuf.resize(w * h, 0.0);
    s.colsum.resize(w, 0.0);
    let tx_step = (p.tilt_x_gray as f64 * fc.dx) as f32;
    let tx0 = p.tilt_x_gray as f64 * (fc.x0 - 0.5);
    for y in 0..h {
        let row_add = (p.offset_gray as f64
            + tx0
            + p.tilt_y_gray as f64 * (fc.y0 + fc.dy * y as f64 - 0.5)) as f32;
        let src = &work[y * w..(y + 1) * w];
        let base_idx = (y * w) as u32;
        let (k1, k2, gain, sig, inv_bg) = (p.key1, p.key2, p.gain, p.sigma_pre_gray, p.inv_bg_gray);
        let dst = &mut s.pad[r..r + w];
        for (x, (d, &v0)) in dst.iter_mut().zip(src).enumerate() {
            // One hash round per pixel: the seed picks a random offset into the hash sequence and
            // an output xor (a bijection on each byte, so the distribution is unchanged).
            let hsh = rng::lowbias32(base_idx.wrapping_add(x as u32).wrapping_add(k1)) ^ k2;
            let lo = hsh & 0x00FF_00FF;
            let hi = (hsh >> 8) & 0x00FF_00FF;
            let pair = lo + hi;
            let sum = (pair & 0xFFFF) + (pair >> 16);
            let n = (sum as f32 - IH4_MEAN) * IH4_INV_SD;
            let v = gain * v0 + row_add + tx_step * x as f32;
            let sd = sig * (v.max(0.0) * inv_bg).sqrt();
            *d = v + sd * n;
        }
        if r == 0 {
            s.hbuf[y * w..(y + 1) * w].copy_from_slice(&s.pad[..w]);
            continue;
        }
        let (first, last) = (s.pad[r], s.pad[r + w - 1]);
        s.pad[..r].fill(first);
        s.pad[r + w..].fill(last);
        let hrow = &mut s.hbuf[y * w..(y + 1) * w];
        hrow.copy_from_slice(&s.pad[..w]);
        for k in 1..=2 * r {
            for (o, &v) in hrow.iter_mut().zip(&s.pad[k..k + w]) {
                *o += v;
            }
        }
    }
    if r == 0 {
        for (o, &v) in out.iter_mut().zip(&s.hbuf) {
            *o = quantise(v);
        }
        return;
    }
    let inv = 1.0 / ((2 * r + 1) * (2 * r + 1)) as f32;
    let row = |j: usize| j.min(h - 1) * w;
    let colsum = &mut s.colsum;
    colsum.copy_from_slice(&s.hbuf[..w]);
    for c in colsum.iter_mut() {
        *c *= (r + 1) as f32;
    }
    for j in 1..=r {
        let o = row(j);
        for (c, &v) in colsum.iter_mut().zip(&s.hbuf[o..o + w]) {
            *c += v;
        }
    }
    for y in 0..h {
        for (o, &c) in out[y * w..(y + 1) * w].iter_mut().zip(colsum.iter()) {
            *o = quantise(c * inv);
        }
        if y + 1 < h {
            let (add, sub) = (row(y + r + 1), y.saturating_sub(r) * w);
            let (a, b) = (&s.hbuf[add..add + w], &s.hbuf[sub..sub + w]);
            for ((c, &va), &vb) in colsum.iter_mut().zip(a).zip(b) {
                *c += va - vb;
            }
        }
    }
}

#[inline(always)]
fn quantise(v: f32) -> u8 {
    // Clamp first so the float-to-int conversion vectorises; NaN stays NaN and `as` maps it to 0.
    (v.clamp(0.0, 255.0) + 0.5) as i32 as u8
}
