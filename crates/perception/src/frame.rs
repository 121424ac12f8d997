//! Frames: a borrowed gray `u8` image of any size, and the preprocessing that turns an RGB camera
//! frame into an X-ray-like gray frame (gray, inverted, contrast-normalised), as the paper does
//! before detection.

use crate::PerceptionError;
use serde::{Deserialize, Serialize};

/// A borrowed gray frame: `width x height` pixels, row-major, top row first (y down), 0 = black.
///
/// Pixel `(i, j)` covers `[i, i+1) x [j, j+1)`, so its centre is `(i + 0.5, j + 0.5)`: the convention
/// of the renderer's ground truth (`vlpr_sim::render::Frame::tip_px`).
#[derive(Debug, Clone, Copy)]
pub struct GrayFrame<'a> {
    width: usize,
    height: usize,
    pixels: &'a [u8],
}

impl<'a> GrayFrame<'a> {
    /// Wraps a pixel buffer. Errors: [`PerceptionError::EmptyFrame`] for a zero side,
    /// [`PerceptionError::BufferSize`] when `pixels.len() != width * height`.
    pub fn new(width: usize, height: usize, pixels: &'a [u8]) -> Result<Self, PerceptionError> {
        check_buffer(width, height, 1, pixels.len())?;
        Ok(Self {
            width,
            height,
            pixels,
        })
    }

    /// Wraps an [`image::GrayImage`].
    pub fn from_image(img: &'a image::GrayImage) -> Result<Self, PerceptionError> {
        Self::new(img.width() as usize, img.height() as usize, img.as_raw())
    }

    /// Width, px.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height, px.
    pub fn height(&self) -> usize {
        self.height
    }

    /// The pixels, row-major.
    pub fn pixels(&self) -> &'a [u8] {
        self.pixels
    }
}

fn check_buffer(
    width: usize,
    height: usize,
    channels: usize,
    got: usize,
) -> Result<(), PerceptionError> {
    if width == 0 || height == 0 {
        return Err(PerceptionError::EmptyFrame { width, height });
    }
    let expected = width
        .checked_mul(height)
        .and_then(|n| n.checked_mul(channels))
        .unwrap_or(usize::MAX);
    if got != expected {
        return Err(PerceptionError::BufferSize {
            width,
            height,
            channels,
            expected,
            got,
        });
    }
    Ok(())
}

/// RGB camera frame → X-ray-like gray frame: Rec. 601 luma, optional inversion, then a percentile
/// contrast stretch of the frame's own histogram onto `[out_low, out_high]`.
///
/// Why inverted: the paper films its phantom with a camera, where the wire shows bright against a
/// dark backdrop; inverting makes it dark on a bright field, as a radiopaque wire is under
/// fluoroscopy, which is the look the detector (and the policy's crop) is built for. Set
/// `invert = false` for a dark wire on a light box.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct XrayPreprocess {
    /// Invert the luma (default `true`).
    pub invert: bool,
    /// Percentile of the (inverted) luma mapped to `out_low` (default 0.5).
    pub low_percentile: f64,
    /// Percentile mapped to `out_high` (default 99.5).
    pub high_percentile: f64,
    /// Output gray level of the low percentile (default 8: never 0, so ratios stay defined).
    pub out_low: u8,
    /// Output gray level of the high percentile (default 220, near the renderer's background).
    pub out_high: u8,
}

impl Default for XrayPreprocess {
    fn default() -> Self {
        Self {
            invert: true,
            low_percentile: 0.5,
            high_percentile: 99.5,
            out_low: 8,
            out_high: 220,
        }
    }
}

impl XrayPreprocess {
    /// Checks the fields.
    pub fn validate(&self) -> Result<(), PerceptionError> {
        let ok = |p: f64| p.is_finite() && (0.0..=100.0).contains(&p);
        if !ok(self.low_percentile) || !ok(self.high_percentile) {
            return Err(PerceptionError::InvalidConfig {
                field: "low_percentile",
                reason: format!(
                    "percentiles must be finite and in [0, 100], got {} and {}",
                    self.low_percentile, self.high_percentile
                ),
            });
        }
        if self.low_percentile >= self.high_percentile {
            return Err(PerceptionError::InvalidConfig {
                field: "high_percentile",
                reason: format!(
                    "must exceed low_percentile ({}), got {}",
                    self.low_percentile, self.high_percentile
                ),
            });
        }
        if self.out_low >= self.out_high {
            return Err(PerceptionError::InvalidConfig {
                field: "out_high",
                reason: format!(
                    "must exceed out_low ({}), got {}",
                    self.out_low, self.out_high
                ),
            });
        }
        Ok(())
    }

    /// Converts an interleaved RGB buffer (`width * height * 3` bytes) into `out` (resized to
    /// `width * height`). Errors as [`GrayFrame::new`], plus [`PerceptionError::InvalidConfig`].
    pub fn apply(
        &self,
        width: usize,
        height: usize,
        rgb: &[u8],
        out: &mut Vec<u8>,
    ) -> Result<(), PerceptionError> {
        self.validate()?;
        check_buffer(width, height, 3, rgb.len())?;
        out.clear();
        let (rgb, _) = rgb.as_chunks::<3>();
        out.extend(rgb.iter().map(|&[r, g, b]| {
            let y = ((77 * r as u32 + 150 * g as u32 + 29 * b as u32 + 128) >> 8) as u8;
            if self.invert { 255 - y } else { y }
        }));
        let mut hist = [0u32; 256];
        for &v in out.iter() {
            if let Some(h) = hist.get_mut(usize::from(v)) {
                *h += 1;
            }
        }
        let n = out.len() as f64;
        let level = |pct: f64| {
            let want = (pct / 100.0 * n).ceil().max(1.0) as u64;
            let mut acc = 0u64;
            for (v, &c) in hist.iter().enumerate() {
                acc += c as u64;
                if acc >= want {
                    return v as f32;
                }
            }
            255.0
        };
        let (lo, hi) = (level(self.low_percentile), level(self.high_percentile));
        let (ol, oh) = (self.out_low as f32, self.out_high as f32);
        let mut lut = [0u8; 256];
        for (v, o) in lut.iter_mut().enumerate() {
            let t = if hi > lo {
                ((v as f32 - lo) / (hi - lo)).clamp(0.0, 1.0)
            } else {
                0.5
            };
            *o = (ol + t * (oh - ol) + 0.5) as u8;
        }
        for v in out.iter_mut() {
            if let Some(&o) = lut.get(usize::from(*v)) {
                *v = o;
            }
        }
        Ok(())
    }

    /// [`XrayPreprocess::apply`] on an [`image::RgbImage`].
    pub fn apply_image(&self, img: &image::RgbImage) -> Result<image::GrayImage, PerceptionError> {
        let (w, h) = (img.width(), img.height());
        let mut out = Vec::new();
        self.apply(w as usize, h as usize, img.as_raw(), &mut out)?;
        image::GrayImage::from_raw(w, h, out).ok_or(PerceptionError::BufferSize {
            width: w as usize,
            height: h as usize,
            channels: 1,
            expected: w as usize * h as usize,
            got: 0,
        })
    }
}
