//! Renderer configuration.

use super::RenderError;
use serde::{Deserialize, Serialize};

/// Appearance and geometry of the fluoroscopy-like renderer.
///
/// Every field has a default (see [`RenderConfig::default`]); a config file may give any subset.
/// Intensities are fractions of the 8-bit full scale (1.0 = 255) unless a field says `gray`.
/// Contrasts are `1 - transmission`: 0 = invisible, 1 = black.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RenderConfig {
    /// Side of the square full frame, px. Default 512.
    pub image_size_px: usize,
    /// Side of the square tip crop I_t, px. Default 64. At most `image_size_px`.
    pub crop_size_px: usize,
    /// Field of view of the tip crop, mm (crop pixel spacing = `crop_fov_mm / crop_size_px`).
    /// Default 16 mm.
    pub crop_fov_mm: f64,
    /// Choose the view from the anatomy (default `true`): look along the axis of the anatomy's
    /// smallest bounding-box extent, which is the AP view of every built-in anatomy (world y for the
    /// RAS carotid and renal trees, with superior up; world z for the coronary tree). When `false`,
    /// `view_right` and `view_down` are used as given.
    pub auto_view: bool,
    /// World direction of the image +x axis (left to right). Default `[1, 0, 0]`.
    pub view_right: [f64; 3],
    /// World direction of the image +y axis (top to bottom). Default `[0, -1, 0]`: with
    /// `view_right` = +x this is an AP view looking along world -z (the view direction is
    /// `view_right x view_down`). Must be unit and orthogonal to `view_right`.
    pub view_down: [f64; 3],
    /// Margin kept free between the anatomy's projected bounds (lumen included) and the frame
    /// edge, px. Default 24.
    pub margin_px: f64,
    /// Background intensity at the frame centre, fraction of full scale. Default 0.8.
    pub background: f64,
    /// Vignette: relative intensity loss at the frame corners (quadratic in radius). Default 0.25.
    pub vignette: f64,
    /// Contrast at the centreline of a vessel of the anatomy's median radius. Attenuation is
    /// proportional to the path length through the lumen (a cylinder), so wider vessels are darker
    /// and every vessel has a smooth radial profile. Default 0.4.
    pub vessel_contrast: f64,
    /// Contrast of the wire on its centreline (radiopaque). Default 0.8.
    pub wire_contrast: f64,
    /// Minimum drawn width of the wire, px (frame and crop): thinner wires are widened to this.
    /// Default 1.5.
    pub wire_min_width_px: f64,
    /// Noise standard deviation in gray levels (of 255) at the background intensity, as seen in
    /// the output after blurring. Quantum-like: it scales with the square root of the local
    /// intensity. Default 3.
    pub noise_sigma: f64,
    /// Half-width of the separable box blur, px (0 = no blur, at most 8). Default 1 (3x3).
    pub blur_radius_px: usize,
    /// Contrast drift amplitude: relative global gain change, plus an offset and a gentle
    /// linear gradient of half this amplitude. Default 0.06.
    pub drift_amplitude: f64,
    /// The drift is a smooth function of the frame seed: it interpolates between random values
    /// drawn every `drift_period_frames` seeds, so consecutive seeds drift slowly. Default 64.
    pub drift_period_frames: u64,
    /// Number of static distractor structures (rib-like bands, soft blobs, a catheter shadow),
    /// placed from a seed derived from the anatomy's name and `distractor_seed`. Default 3,
    /// at most 16.
    pub distractor_count: usize,
    /// Peak contrast of a distractor. Default 0.15.
    pub distractor_contrast: f64,
    /// Extra seed for the distractor layout. Default 0.
    pub distractor_seed: u64,
}

impl Default for RenderConfig {
    fn default() -> Self {
        Self {
            image_size_px: 512,
            crop_size_px: 64,
            crop_fov_mm: 16.0,
            auto_view: true,
            view_right: [1.0, 0.0, 0.0],
            view_down: [0.0, -1.0, 0.0],
            margin_px: 24.0,
            background: 0.8,
            vignette: 0.25,
            vessel_contrast: 0.4,
            wire_contrast: 0.8,
            wire_min_width_px: 1.5,
            noise_sigma: 3.0,
            blur_radius_px: 1,
            drift_amplitude: 0.06,
            drift_period_frames: 64,
            distractor_count: 3,
            distractor_contrast: 0.15,
            distractor_seed: 0,
        }
    }
}

fn bad(field: &'static str, reason: impl Into<String>) -> RenderError {
    RenderError::InvalidConfig {
        field,
        reason: reason.into(),
    }
}

fn check_range(
    field: &'static str,
    v: f64,
    lo: f64,
    hi: f64,
    hi_inclusive: bool,
) -> Result<(), RenderError> {
    let ok = v.is_finite() && v >= lo && if hi_inclusive { v <= hi } else { v < hi };
    if ok {
        Ok(())
    } else {
        let close = if hi_inclusive { ']' } else { ')' };
        Err(bad(
            field,
            format!("must be finite and in [{lo}, {hi}{close}, got {v}"),
        ))
    }
}

fn check_unit(field: &'static str, v: [f64; 3]) -> Result<(), RenderError> {
    if v.iter().any(|c| !c.is_finite()) {
        return Err(bad(field, format!("must be finite, got {v:?}")));
    }
    let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    if (n - 1.0).abs() > 1e-6 {
        return Err(bad(field, format!("must be a unit vector, got norm {n}")));
    }
    Ok(())
}

impl RenderConfig {
    /// Largest accepted `image_size_px`.
    pub const MAX_IMAGE_SIZE_PX: usize = 8192;
    /// Largest accepted `blur_radius_px`.
    pub const MAX_BLUR_RADIUS_PX: usize = 8;
    /// Largest accepted `distractor_count`.
    pub const MAX_DISTRACTORS: usize = 16;

    /// Parses a TOML document (any subset of the fields; unknown keys are rejected) and validates it.
    pub fn from_toml_str(text: &str) -> Result<Self, RenderError> {
        Self::parse(text, "<string>")
    }

    /// Loads a TOML file, like `sim.toml`: any subset of the fields, unknown keys rejected, then
    /// validated. Errors: [`RenderError::Io`], [`RenderError::ConfigParse`] (naming the file and the
    /// key), [`RenderError::InvalidConfig`].
    pub fn from_file(path: impl AsRef<std::path::Path>) -> Result<Self, RenderError> {
        let p = path.as_ref();
        let text = std::fs::read_to_string(p).map_err(|source| RenderError::Io {
            path: p.to_path_buf(),
            source,
        })?;
        Self::parse(&text, &p.display().to_string())
    }

    fn parse(text: &str, path: &str) -> Result<Self, RenderError> {
        let cfg: Self = toml::from_str(text).map_err(|e| RenderError::ConfigParse {
            path: path.to_string(),
            message: e.to_string(),
        })?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), RenderError> {
        if self.image_size_px < 16 || self.image_size_px > Self::MAX_IMAGE_SIZE_PX {
            return Err(bad(
                "image_size_px",
                format!(
                    "must be in [16, {}], got {}",
                    Self::MAX_IMAGE_SIZE_PX,
                    self.image_size_px
                ),
            ));
        }
        if self.crop_size_px < 4 {
            return Err(bad(
                "crop_size_px",
                format!("must be at least 4, got {}", self.crop_size_px),
            ));
        }
        if self.crop_size_px > self.image_size_px {
            return Err(bad(
                "crop_size_px",
                format!(
                    "must not exceed image_size_px ({}), got {}",
                    self.image_size_px, self.crop_size_px
                ),
            ));
        }
        if !(self.crop_fov_mm.is_finite() && self.crop_fov_mm > 0.0) {
            return Err(bad(
                "crop_fov_mm",
                format!("must be finite and > 0, got {}", self.crop_fov_mm),
            ));
        }
        check_unit("view_right", self.view_right)?;
        check_unit("view_down", self.view_down)?;
        let [a, b] = [self.view_right, self.view_down];
        let dot = a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
        if dot.abs() > 1e-6 {
            return Err(bad(
                "view_down",
                format!("must be orthogonal to view_right, dot = {dot}"),
            ));
        }
        let max_margin = (self.image_size_px as f64 - 8.0) / 2.0;
        check_range("margin_px", self.margin_px, 0.0, max_margin, true)?;
        check_range("background", self.background, 0.0, 1.0, true)?;
        if self.background <= 0.0 {
            return Err(bad("background", "must be > 0"));
        }
        check_range("vignette", self.vignette, 0.0, 1.0, false)?;
        check_range("vessel_contrast", self.vessel_contrast, 0.0, 1.0, false)?;
        check_range("wire_contrast", self.wire_contrast, 0.0, 1.0, false)?;
        check_range("wire_min_width_px", self.wire_min_width_px, 0.0, 16.0, true)?;
        check_range("noise_sigma", self.noise_sigma, 0.0, 128.0, true)?;
        if self.blur_radius_px > Self::MAX_BLUR_RADIUS_PX {
            return Err(bad(
                "blur_radius_px",
                format!(
                    "must be at most {}, got {}",
                    Self::MAX_BLUR_RADIUS_PX,
                    self.blur_radius_px
                ),
            ));
        }
        check_range("drift_amplitude", self.drift_amplitude, 0.0, 0.5, true)?;
        if self.drift_period_frames == 0 {
            return Err(bad("drift_period_frames", "must be at least 1"));
        }
        if self.distractor_count > Self::MAX_DISTRACTORS {
            return Err(bad(
                "distractor_count",
                format!(
                    "must be at most {}, got {}",
                    Self::MAX_DISTRACTORS,
                    self.distractor_count
                ),
            ));
        }
        check_range(
            "distractor_contrast",
            self.distractor_contrast,
            0.0,
            1.0,
            false,
        )?;
        Ok(())
    }
}

#[cfg(test)]
mod toml_tests {
    use super::*;

    #[test]
    fn a_subset_loads_and_keeps_the_other_defaults() {
        let c = RenderConfig::from_toml_str("noise_sigma = 9.0\nblur_radius_px = 2\n").unwrap();
        assert_eq!(c.noise_sigma, 9.0);
        assert_eq!(c.blur_radius_px, 2);
        assert_eq!(c.image_size_px, RenderConfig::default().image_size_px);
    }

    #[test]
    fn unknown_keys_and_bad_values_are_named() {
        let e = RenderConfig::from_toml_str("noise_sigmaa = 9.0\n").unwrap_err();
        assert!(
            matches!(&e, RenderError::ConfigParse { message, .. } if message.contains("noise_sigmaa")),
            "{e}"
        );
        let e = RenderConfig::from_toml_str("blur_radius_px = 99\n").unwrap_err();
        assert!(
            matches!(
                e,
                RenderError::InvalidConfig {
                    field: "blur_radius_px",
                    ..
                }
            ),
            "{e}"
        );
        let e = RenderConfig::from_file("/nonexistent/render.toml").unwrap_err();
        assert!(matches!(e, RenderError::Io { .. }), "{e}");
    }
}
