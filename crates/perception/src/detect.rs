//! Wire segmentation, sub-pixel tip detection and tracking on gray frames.
//!
//! # Method
//! 1. **Line response.** A radiopaque wire is a thin line darker than the field on *both* sides; a
//!    vessel edge, a rib band or a soft blob is darker on one side only, or wider than the probe. For
//!    each pixel, over four directions (horizontal, vertical, two diagonals), take the darker of the two
//!    pixels `line_offset_px` away on either side; the brightest of the four is the local field level
//!    `b` across the line, and the response is `1 - I / b` (0 where `I >= b`). Being a ratio, it is
//!    independent of the local transmission (a wire inside the dark arch of the aorta responds as one
//!    in a thin coronary), of the contrast drift's gain, and of the vignette.
//! 2. **Segmentation.** Hysteresis: seeds with response `>= seed_response`, grown 8-connected through
//!    `>= grow_response`, inside the vessel prior when one is set (the projected lumen of the
//!    registered vessel map: the wire is inside a vessel, a distractor mostly is not). Components
//!    smaller than `min_wire_px` are noise.
//! 3. **The wire and its tip.** Full frame: the component of largest response mass, preferring one
//!    that reaches the insertion (the prior's entry pixel). Tracked: the component nearest the last tip
//!    in a square region of half-side `track_half_size_px` around it. A geodesic distance transform
//!    (chamfer 5-7) over the component from its proximal end (the entry pixel in full frame, the
//!    pixels where the wire crosses the region's border when tracked) gives the tip pixel (the farthest
//!    one) and the centreline (centroids of geodesic level bands, tip first).
//! 4. **Sub-pixel tip and direction.** A response-weighted principal axis of the distal
//!    `tip_fit_px` of wire gives the tip direction. Along it the response profile falls to half the
//!    wire's level one half-width (at half maximum, measured across the wire) beyond the tip node, since
//!    the wire's rounded end has the same profile as its cross-section; so tip = half-maximum point
//!    along the axis minus the measured half-width. The signed turn of the distal wire gives the
//!    in-image bend direction.
//! 5. **Confidence** in [0, 1]: the product of a contrast term (the wire's response over the
//!    background response's spread, a signal-to-noise ratio), a length term, a term for a sharp wire end,
//!    and a consistency term (the step from the last tip when tracked; the margin over the second-best
//!    component in full frame). No component: no tip, confidence 0.
//!
//! Tracking is lost (and the same frame is re-detected in full) when no component lies within
//! `max_track_jump_px` of the last tip, when the tip found sits on the region's border (the tip may
//! have left it), or when the confidence falls under `min_track_confidence`.

use crate::{GrayFrame, PerceptionError};
use serde::{Deserialize, Serialize};

/// Tuning of the detection pipeline. Defaults suit the renderer's 512x512 frames of every built-in
/// anatomy; a config file may give any subset (unknown keys are rejected).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PerceptionConfig {
    /// Distance from a pixel to the two side probes of the line response, px: about the wire's
    /// half-width after blur, plus one. Default 3.
    pub line_offset_px: usize,
    /// Response (`1 - I / b`) a seed pixel reaches. Default 0.22.
    pub seed_response: f32,
    /// Response a grown pixel reaches. Default 0.10.
    pub grow_response: f32,
    /// Pixels of the chosen component fainter than this fraction of its median seed response are
    /// cut off (a faint line crossing the wire). Default 0.55.
    pub relative_grow: f32,
    /// Components with fewer pixels are noise. Default 8.
    pub min_wire_px: usize,
    /// Half-side of the tracking region around the last tip, px. Default 40.
    pub track_half_size_px: usize,
    /// Largest distance from the last tip to the wire in the tracking region, px. Default 24.
    pub max_track_jump_px: f64,
    /// Below this confidence a tracked frame is re-detected in full. Default 0.5.
    pub min_track_confidence: f64,
    /// Length of the distal wire fitted for the tip direction, px. Default 8.
    pub tip_fit_px: f64,
    /// Spacing of the centreline polyline, px. Default 3.
    pub centreline_step_px: f64,
    /// Signal-to-noise ratio of the wire's response at which the contrast term reaches 1.
    /// Default 10.
    pub full_confidence_snr: f64,
    /// Signal-to-noise ratio under which the contrast term is 0. Default 5.
    pub zero_confidence_snr: f64,
    /// Smallest turn of the distal `2 * tip_fit_px` of wire that is reported as a bend, degrees.
    /// Default 12.
    pub min_bend_turn_deg: f64,
    /// Check the tip found with the learned verifier ([`crate::verify::TipVerifier`], the shipped
    /// weights) and lower the confidence of a tip it scores as wrong. Default true.
    pub tip_verifier: bool,
    /// The verifier's probability that the tip is wrong at or above which its confidence is
    /// lowered (multiplied by 0.3, as the fold tests do). Default 0.5.
    pub tip_verifier_threshold: f64,
}

impl Default for PerceptionConfig {
    fn default() -> Self {
        Self {
            line_offset_px: 3,
            seed_response: 0.22,
            grow_response: 0.10,
            relative_grow: 0.55,
            min_wire_px: 8,
            track_half_size_px: 40,
            max_track_jump_px: 24.0,
            min_track_confidence: 0.5,
            tip_fit_px: 8.0,
            centreline_step_px: 3.0,
            full_confidence_snr: 10.0,
            zero_confidence_snr: 5.0,
            min_bend_turn_deg: 12.0,
            tip_verifier: true,
            tip_verifier_threshold: 0.5,
        }
    }
}

fn bad(field: &'static str, reason: String) -> PerceptionError {
    PerceptionError::InvalidConfig { field, reason }
}

impl PerceptionConfig {
    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), PerceptionError> {
        if !(1..=16).contains(&self.line_offset_px) {
            return Err(bad(
                "line_offset_px",
                format!("must be in [1, 16], got {}", self.line_offset_px),
            ));
        }
        let frac = |v: f32| v.is_finite() && v > 0.0 && v < 1.0;
        if !frac(self.seed_response) {
            return Err(bad(
                "seed_response",
                format!("must be in (0, 1), got {}", self.seed_response),
            ));
        }
        if !frac(self.grow_response) || self.grow_response > self.seed_response {
            return Err(bad(
                "grow_response",
                format!("must be in (0, seed_response], got {}", self.grow_response),
            ));
        }
        if !(self.relative_grow.is_finite() && (0.0..1.0).contains(&self.relative_grow)) {
            return Err(bad(
                "relative_grow",
                format!("must be in [0, 1), got {}", self.relative_grow),
            ));
        }
        if self.min_wire_px < 2 {
            return Err(bad(
                "min_wire_px",
                format!("must be at least 2, got {}", self.min_wire_px),
            ));
        }
        if self.track_half_size_px < 4 * self.line_offset_px {
            return Err(bad(
                "track_half_size_px",
                format!(
                    "must be at least 4 x line_offset_px ({}), got {}",
                    4 * self.line_offset_px,
                    self.track_half_size_px
                ),
            ));
        }
        let pos = |v: f64| v.is_finite() && v > 0.0;
        for (field, v) in [
            ("max_track_jump_px", self.max_track_jump_px),
            ("tip_fit_px", self.tip_fit_px),
            ("centreline_step_px", self.centreline_step_px),
            ("full_confidence_snr", self.full_confidence_snr),
        ] {
            if !pos(v) {
                return Err(bad(field, format!("must be finite and > 0, got {v}")));
            }
        }
        if !(self.zero_confidence_snr.is_finite()
            && self.zero_confidence_snr >= 0.0
            && self.zero_confidence_snr < self.full_confidence_snr)
        {
            return Err(bad(
                "zero_confidence_snr",
                format!(
                    "must be in [0, full_confidence_snr), got {}",
                    self.zero_confidence_snr
                ),
            ));
        }
        if !(self.min_track_confidence.is_finite()
            && (0.0..=1.0).contains(&self.min_track_confidence))
        {
            return Err(bad(
                "min_track_confidence",
                format!("must be in [0, 1], got {}", self.min_track_confidence),
            ));
        }
        if !(self.tip_verifier_threshold.is_finite()
            && self.tip_verifier_threshold > 0.0
            && self.tip_verifier_threshold <= 1.0)
        {
            return Err(bad(
                "tip_verifier_threshold",
                format!("must be in (0, 1], got {}", self.tip_verifier_threshold),
            ));
        }
        if !(self.min_bend_turn_deg.is_finite() && self.min_bend_turn_deg >= 0.0) {
            return Err(bad(
                "min_bend_turn_deg",
                format!("must be finite and >= 0, got {}", self.min_bend_turn_deg),
            ));
        }
        Ok(())
    }
}

/// How a detection was made.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
pub enum DetectionMode {
    /// The whole frame was searched (first frame, or the track was lost).
    #[default]
    FullFrame,
    /// Only the region around the last tip was searched.
    Tracked,
}

/// The tip found in a frame, in pixels (`x` right, `y` down, pixel centres at `i + 0.5`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TipPx {
    /// Sub-pixel tip position, px.
    pub tip_px: [f64; 2],
    /// Unit tip direction in the image (from the shaft toward the tip).
    pub dir_px: [f64; 2],
    /// Unit in-image bend direction: perpendicular to `dir_px`, toward the side the distal wire
    /// turns to; `None` when the imaged turn is under `min_bend_turn_deg` (a straight tip, or a
    /// bend seen edge-on).
    pub bend_px: Option<[f64; 2]>,
    /// Unsigned turn of the distal wire over `2 * tip_fit_px`, rad.
    pub turn_rad: f64,
}

/// What the pipeline reports for one frame.
#[derive(Debug, Clone, Default)]
pub struct Detection {
    /// Frame width, px.
    pub width: usize,
    /// Frame height, px.
    pub height: usize,
    /// Full-frame search or tracked region.
    pub mode: DetectionMode,
    /// The searched region `[x0, y0, x1, y1)`, px.
    pub region_px: [usize; 4],
    /// The tip, `None` when no wire was found.
    pub tip: Option<TipPx>,
    /// Confidence in [0, 1]; 0 when `tip` is `None`.
    pub confidence: f64,
    /// Wire centreline, px, tip first (the first point is `tip.tip_px`); empty without a tip. In a
    /// tracked frame it covers the wire inside the region only.
    pub centreline_px: Vec<[f64; 2]>,
    /// Wire mask, `width * height` values 0 or 1, row-major; only the searched region is filled.
    pub mask: Vec<u8>,
    /// Number of wire pixels in the mask.
    pub wire_px: usize,
    /// The wire's line response near the tip (`1 - I / b`), 0 without a tip.
    pub contrast: f64,
    /// Signal-to-noise ratio of that response over the background's response.
    pub snr: f64,
    /// Mean line response over the wire's pixels, 0..255 (what tracking compares the next frame's
    /// candidates with).
    pub strength: f64,
    /// Whether the wire looks folded or looped (two strands at the same distance along it from the
    /// proximal end): the tip may be the fold, so the confidence was lowered.
    pub folded: bool,
    /// Background pixels enclosed by the distal wire (a loop near the tip; 0 when none or when a
    /// band test already found the wire folded).
    pub hole_px: usize,
    /// Distance from the tip to the nearest enclosed pixel, px (infinite when there is none; 0 in
    /// a `Detection::default()`, before any frame).
    pub hole_tip_px: f64,
    /// The learned verifier's probability that the tip found is wrong (`None` without a tip or
    /// with the verifier off). At or above `tip_verifier_threshold` the confidence was lowered.
    pub tip_p_wrong: Option<f64>,
}

/// Where the wire may be: a mask of the projected lumen (dilated) and the pixel where the wire
/// enters (the projected insertion point). Built by [`crate::Registration::vessel_prior`].
#[derive(Debug, Clone, PartialEq)]
pub struct VesselPrior {
    /// Width, px.
    pub width: usize,
    /// Height, px.
    pub height: usize,
    /// `width * height` values, nonzero inside the allowed region.
    pub mask: Vec<u8>,
    /// Where the wire enters the image (its proximal end), px.
    pub entry_px: Option<[f64; 2]>,
}

#[derive(Debug, Clone, Copy)]
struct Comp {
    start: usize,
    len: usize,
    mass: f64,
}

#[derive(Debug, Clone, Copy)]
struct Track {
    tip_px: [f64; 2],
    /// Mean response over the wire's pixels, 0..255.
    strength: f64,
}

#[derive(Debug, Default, Clone)]
struct Scratch {
    resp: Vec<u8>,
    label: Vec<u32>,
    comps: Vec<Comp>,
    comp_px: Vec<u32>,
    stack: Vec<u32>,
    geo: Geodesic,
    /// Pixels of components dropped as too small, in the current components pass.
    dropped: Vec<u32>,
    mask_set: Vec<u32>,
    bands: Vec<[f64; 4]>,
    merged: Vec<u32>,
    band_box: Vec<[f64; 4]>,
    bg: Vec<f32>,
    /// The hole test's box of the distal wire (see [`enclosed_px`]).
    hole: Vec<u8>,
    /// Piece ids of [`join_pieces`] (`rw * rh`, zero between calls).
    pieces: Vec<u8>,
}

/// The detection pipeline with its tracking state. Reuse one across frames of a sequence: its
/// buffers are kept, so a frame allocates nothing once the sizes have been seen.
///
/// ```
/// use vlpr_perception::{GrayFrame, Pipeline, PerceptionConfig, VesselPrior};
/// // A bright field with a dark diagonal wire entering at (8, 8) and ending at (41, 40.5).
/// let (w, h) = (64, 64);
/// let mut px = vec![200u8; w * h];
/// for i in 8..=40 { for k in 0..2 { px[i * w + i + k] = 60; } }
/// let mut p = Pipeline::new(PerceptionConfig::default())?;
/// p.set_prior(VesselPrior { width: w, height: h, mask: vec![1; w * h], entry_px: Some([8.5, 8.5]) })?;
/// let det = p.process(&GrayFrame::new(w, h, &px)?)?;
/// let tip = det.tip.expect("a wire");
/// assert!((tip.tip_px[0] - 41.0).abs() < 1.5 && (tip.tip_px[1] - 40.5).abs() < 1.5);
/// assert!(det.confidence > 0.5);
/// # Ok::<(), vlpr_perception::PerceptionError>(())
/// ```
#[derive(Debug, Clone)]
pub struct Pipeline {
    cfg: PerceptionConfig,
    prior: Option<VesselPrior>,
    /// The prior's mask as runs `[x_start, x_end)` of nonzero pixels per row (the line response is
    /// computed only there; outside it is 0 anyway).
    prior_runs: Vec<Vec<[u32; 2]>>,
    track: Option<Track>,
    det: Detection,
    s: Scratch,
    verifier: Option<crate::verify::TipVerifier>,
}

const ORTHO: u32 = 5;
/// A geodesic band with more than this multiple of the median band's pixels holds two strands.
const MULTI_STRAND_BAND: f64 = 1.8;
/// Excess pixels (in median bands) over all bands that mark a folded wire.
const MULTI_STRAND_EXCESS: f64 = 2.0;
/// Length of the distal wire checked for folds and loops, px.
const FOLD_WINDOW_PX: f64 = 60.0;
/// Length of clean single strand behind a sharp, unrivalled end beyond which a fold or a loop
/// farther back does not make the end doubtful, px.
const FOLD_NEAR_PX: f64 = 15.0;
/// Background enclosed by the distal wire, px, from which a frame counts as looped.
const MIN_HOLE_PX: usize = 4;
/// ... and whose enclosed background comes this near the tip, px (about a wire width): the tip found
/// lies on the loop itself (its apex, where the farthest point of a looped wire is), not on a
/// stub past it.
const HOLE_TIP_PX: f64 = 3.0;
/// Largest gap bridged between wire components, px.
const GAP_PX: usize = 6;
/// Largest gap bridged across a knot (every pixel between the two ends as dark as the ends), px:
/// where the wire crosses itself several times the blob is wider than a strand, its line response
/// falls under the relative cut, and the wire beyond it would be lost.
const KNOT_GAP_PX: usize = 16;
/// Gray levels by which a pixel between two ends may be brighter than the brighter end and still
/// count as part of a knot (the noise, about 3 gray levels at the background, times 3).
const KNOT_DARK_MARGIN: u16 = 9;
const DIAG: u32 = 7;

impl Pipeline {
    /// A pipeline with no tracking state and no vessel prior. Errors: an invalid config.
    /// With `tip_verifier` on it carries the shipped verifier ([`Pipeline::set_verifier`] swaps it).
    pub fn new(cfg: PerceptionConfig) -> Result<Self, PerceptionError> {
        cfg.validate()?;
        let verifier = if cfg.tip_verifier {
            Some(crate::verify::TipVerifier::shipped()?)
        } else {
            None
        };
        Ok(Self {
            cfg,
            prior: None,
            prior_runs: Vec::new(),
            track: None,
            det: Detection::default(),
            s: Scratch::default(),
            verifier,
        })
    }

    /// Replaces the learned tip check (`None`: no check, whatever the config says).
    pub fn set_verifier(&mut self, verifier: Option<crate::verify::TipVerifier>) {
        self.verifier = verifier;
    }

    /// One detection pass, then the learned check of the tip found.
    fn detect_checked(&mut self, frame: &GrayFrame<'_>, track: Option<([f64; 2], f64)>) {
        self.detect(frame, track);
        self.det.tip_p_wrong = None;
        if let (Some(v), Some(t)) = (self.verifier.as_mut(), self.det.tip) {
            let p = v.p_wrong(frame, t.tip_px, t.dir_px);
            self.det.tip_p_wrong = Some(p);
            if p >= self.cfg.tip_verifier_threshold {
                self.det.confidence *= 0.3;
            }
        }
    }

    /// Sets the vessel prior; frames must then have its size. Errors:
    /// [`PerceptionError::BufferSize`] when the mask does not hold `width * height` values.
    pub fn set_prior(&mut self, prior: VesselPrior) -> Result<(), PerceptionError> {
        if prior.width == 0 || prior.height == 0 {
            return Err(PerceptionError::EmptyFrame {
                width: prior.width,
                height: prior.height,
            });
        }
        if prior.mask.len() != prior.width * prior.height {
            return Err(PerceptionError::BufferSize {
                width: prior.width,
                height: prior.height,
                channels: 1,
                expected: prior.width * prior.height,
                got: prior.mask.len(),
            });
        }
        self.prior_runs = mask_runs(&prior.mask, prior.width);
        self.prior = Some(prior);
        self.track = None;
        Ok(())
    }

    /// The config.
    pub fn config(&self) -> &PerceptionConfig {
        &self.cfg
    }

    /// Forgets the track: the next frame is searched in full.
    pub fn reset(&mut self) {
        self.track = None;
    }

    /// Whether the next frame will be tracked (a region around the last tip) rather than searched in
    /// full.
    pub fn is_tracking(&self) -> bool {
        self.track.is_some()
    }

    /// The last detection.
    pub fn detection(&self) -> &Detection {
        &self.det
    }

    /// Detects the wire in `frame`: in the region around the last tip when tracking, else (or when
    /// the track is lost) in the full frame. Errors: [`PerceptionError::FrameSizeMismatch`] when a
    /// prior is set and the frame's size differs.
    pub fn process(&mut self, frame: &GrayFrame<'_>) -> Result<&Detection, PerceptionError> {
        self.check_size(frame)?;
        if let Some(t) = self.track {
            self.detect_checked(frame, Some((t.tip_px, t.strength)));
            let lost =
                self.det.tip.is_none() || self.det.confidence < self.cfg.min_track_confidence;
            if !lost {
                self.update_track();
                return Ok(&self.det);
            }
        }
        self.detect_checked(frame, None);
        self.update_track();
        Ok(&self.det)
    }

    /// Detects in the full frame regardless of the track (the track is then updated from it).
    pub fn process_full_frame(
        &mut self,
        frame: &GrayFrame<'_>,
    ) -> Result<&Detection, PerceptionError> {
        self.check_size(frame)?;
        self.detect_checked(frame, None);
        self.update_track();
        Ok(&self.det)
    }

    fn check_size(&self, frame: &GrayFrame<'_>) -> Result<(), PerceptionError> {
        if let Some(p) = &self.prior
            && (p.width != frame.width() || p.height != frame.height())
        {
            return Err(PerceptionError::FrameSizeMismatch {
                got_width: frame.width(),
                got_height: frame.height(),
                view_width: p.width,
                view_height: p.height,
            });
        }
        Ok(())
    }

    fn update_track(&mut self) {
        self.track = match self.det.tip {
            Some(t) if self.det.confidence >= self.cfg.min_track_confidence => Some(Track {
                tip_px: t.tip_px,
                strength: self.det.strength,
            }),
            _ => None,
        };
    }

    /// One detection pass over the full frame (`around = None`) or the region around a point.
    // Indexing: pixel indices `li` come from the region's components (`< rw * rh`, the length of
    // `resp`, `label` and `dist`), `fi` maps them into the frame-sized mask, component spans are
    // `components`' own and band indices are clamped to `nb - 1`; this is the per-frame hot pass.
    #[allow(clippy::indexing_slicing)]
    fn detect(&mut self, frame: &GrayFrame<'_>, track: Option<([f64; 2], f64)>) {
        let around = track.map(|t| t.0);
        let (w, h) = (frame.width(), frame.height());
        let det = &mut self.det;
        let s = &mut self.s;
        // Mask: clear what the last frame set.
        if det.mask.len() != w * h {
            det.mask.clear();
            det.mask.resize(w * h, 0);
            s.mask_set.clear();
        } else {
            for &i in &s.mask_set {
                det.mask[i as usize] = 0;
            }
            s.mask_set.clear();
        }
        det.width = w;
        det.height = h;
        det.tip = None;
        det.confidence = 0.0;
        det.centreline_px.clear();
        det.wire_px = 0;
        det.contrast = 0.0;
        det.snr = 0.0;
        det.folded = false;
        det.hole_px = 0;
        det.hole_tip_px = f64::INFINITY;
        det.strength = 0.0;
        let region = match around {
            Some(c) => {
                let r = self.cfg.track_half_size_px as f64;
                let x0 = (c[0] - r).floor().clamp(0.0, w as f64) as usize;
                let y0 = (c[1] - r).floor().clamp(0.0, h as f64) as usize;
                let x1 = ((c[0] + r).ceil().clamp(0.0, w as f64) as usize).max(x0);
                let y1 = ((c[1] + r).ceil().clamp(0.0, h as f64) as usize).max(y0);
                [x0, y0, x1, y1]
            }
            None => [0, 0, w, h],
        };
        det.mode = if around.is_some() {
            DetectionMode::Tracked
        } else {
            DetectionMode::FullFrame
        };
        det.region_px = region;
        let [x0, y0, x1, y1] = region;
        let (rw, rh) = (x1 - x0, y1 - y0);
        if rw < 3 || rh < 3 {
            return;
        }
        let prior = self.prior.as_ref();
        let runs = prior.map(|_| self.prior_runs.as_slice());
        line_response(frame, region, self.cfg.line_offset_px, runs, &mut s.resp);
        let seed = (self.cfg.seed_response * 255.0).round() as u8;
        let grow = (self.cfg.grow_response * 255.0).round() as u8;
        components(
            &s.resp,
            rw,
            rh,
            seed,
            grow,
            self.cfg.min_wire_px,
            &mut s.label,
            &mut s.comps,
            &mut s.comp_px,
            &mut s.stack,
            &s.merged,
            &mut s.dropped,
        );
        if s.comps.is_empty() {
            return;
        }
        // Choose the wire's component.
        let to_xy = |li: u32| {
            let li = li as usize;
            [(x0 + li % rw) as f64 + 0.5, (y0 + li / rw) as f64 + 0.5]
        };
        let d2 = |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2);
        let entry = prior.and_then(|p| p.entry_px);
        let (best, consistency) = match around {
            Some(c) => {
                let mut best: Option<(usize, f64)> = None;
                // Only a component about as strong as the tracked wire (not a faint structure left
                // where the tip was before the wire was withdrawn).
                let strength = track.map_or(0.0, |t| t.1);
                for (k, comp) in s.comps.iter().enumerate() {
                    if comp.mass / (comp.len as f64) < 0.6 * strength {
                        continue;
                    }
                    let dmin = s.comp_px[comp.start..comp.start + comp.len]
                        .iter()
                        .map(|&li| d2(to_xy(li), c))
                        .fold(f64::INFINITY, f64::min);
                    if best.is_none_or(|(_, b)| dmin < b) {
                        best = Some((k, dmin));
                    }
                }
                let Some((k, dmin)) = best else { return };
                let jump = dmin.sqrt();
                if jump > self.cfg.max_track_jump_px {
                    return;
                }
                (k, 1.0)
            }
            None => {
                let score = |comp: &Comp| {
                    let near_entry = entry.is_some_and(|e| {
                        s.comp_px[comp.start..comp.start + comp.len]
                            .iter()
                            .any(|&li| d2(to_xy(li), e) < 20.0 * 20.0)
                    });
                    comp.mass
                        * if near_entry || entry.is_none() {
                            1.0
                        } else {
                            0.5
                        }
                };
                let mut scored: Vec<(usize, f64)> = s
                    .comps
                    .iter()
                    .enumerate()
                    .map(|(k, c)| (k, score(c)))
                    .collect();
                scored.sort_by(|a, b| b.1.total_cmp(&a.1));
                let Some(&(k, top)) = scored.first() else {
                    return;
                };
                let second = scored.get(1).map_or(0.0, |x| x.1);
                let ratio = if top > 0.0 { second / top } else { 1.0 };
                (k, (1.0 - ratio * ratio).clamp(0.0, 1.0))
            }
        };
        let Some(&comp) = s.comps.get(best) else {
            return;
        };
        // Keep the wire's own strength: pixels much fainter than the component's typical seed-level
        // response (a faint distractor line crossing the wire) are cut off before the geodesic pass.
        let label = best as u32 + 1;
        let mut cut_px = 0usize;
        {
            let px = &s.comp_px[comp.start..comp.start + comp.len];
            s.bg.clear();
            s.bg.extend(
                px.iter()
                    .map(|&li| s.resp[li as usize] as f32)
                    .filter(|&r| r >= seed as f32),
            );
            let strong = if s.bg.is_empty() {
                seed as f32
            } else {
                let m = s.bg.len() / 2;
                s.bg.select_nth_unstable_by(m, f32::total_cmp);
                s.bg[m]
            };
            let cut = (self.cfg.relative_grow * strong).max(grow as f32);
            for &li in px {
                if (s.resp[li as usize] as f32) < cut {
                    s.label[li as usize] = 0;
                    cut_px += 1;
                }
            }
        }
        // Bridge gaps: components that come within `GAP_PX` of the wire (where two strands of a
        // folded wire run close, the probes see the other strand and the response dips) join it
        // through a straight line of pixels.
        s.merged.clear();
        s.merged
            .extend_from_slice(&s.comp_px[comp.start..comp.start + comp.len]);
        let bbox = |px: &[u32]| {
            let mut b = [usize::MAX, usize::MAX, 0usize, 0usize];
            for &li in px {
                let (x, y) = (li as usize % rw, li as usize / rw);
                b = [b[0].min(x), b[1].min(y), b[2].max(x), b[3].max(y)];
            }
            b
        };
        let comp_mean = comp.mass / comp.len as f64;
        let img = frame.pixels();
        let raw = |li: u32| img[(y0 + li as usize / rw) * w + x0 + li as usize % rw];
        // The relative cut can split the wire's own component: a knot (the wire crossing itself
        // several times) images as a blob wider than a strand, its line response falls under the
        // cut, and the wire beyond it would be lost. Its pieces are joined across such a knot (a
        // component the cut left whole is one piece: nothing to join).
        if cut_px > 0 {
            join_pieces(
                &s.comp_px[comp.start..comp.start + comp.len],
                &s.resp,
                0.8 * comp_mean,
                &mut s.label,
                label,
                rw,
                rh,
                &raw,
                &mut s.pieces,
                &mut s.stack,
                &mut s.merged,
            );
        }
        let mut grown = true;
        let mut joined = vec![false; s.comps.len()];
        joined[best] = true;
        while grown {
            grown = false;
            let wb = bbox(&s.merged);
            for (k, other) in s.comps.iter().enumerate() {
                if joined[k] {
                    continue;
                }
                let opx = &s.comp_px[other.start..other.start + other.len];
                // Only as strong as the wire itself (not a faint distractor line).
                if other.mass / (other.len as f64) < 0.8 * comp_mean {
                    continue;
                }
                if boxes_apart(bbox(opx), wb, KNOT_GAP_PX) {
                    continue;
                }
                let (dd, pa, pb) = closest_pair(opx, &s.merged, rw);
                // Farther than `GAP_PX`, only across a knot (see [`dark_between`]).
                if dd > KNOT_GAP_PX * KNOT_GAP_PX
                    || (dd > GAP_PX * GAP_PX && !dark_between(pa, pb, rw, &raw))
                {
                    continue;
                }
                joined[k] = true;
                grown = true;
                for &li in opx {
                    s.label[li as usize] = label;
                    s.merged.push(li);
                }
                for li in line_px(pa, pb, rw) {
                    if s.label[li] != label {
                        s.label[li] = label;
                        s.merged.push(li as u32);
                    }
                }
            }
        }
        let px = &s.merged;
        // Roots of the geodesic transform: the proximal end.
        s.stack.clear();
        match around {
            Some(_) => {
                for &li in px {
                    let (lx, ly) = (li as usize % rw, li as usize / rw);
                    if s.label[li as usize] == label
                        && (lx == 0 || ly == 0 || lx + 1 == rw || ly + 1 == rh)
                    {
                        s.stack.push(li);
                    }
                }
            }
            None => {
                if let Some(e) = entry
                    && let Some(&li) = px
                        .iter()
                        .filter(|&&li| s.label[li as usize] == label)
                        .min_by(|&&a, &&b| d2(to_xy(a), e).total_cmp(&d2(to_xy(b), e)))
                {
                    s.stack.push(li);
                }
            }
        }
        if s.stack.is_empty() {
            // No entry known (or the whole wire lies inside the region): start from one end, found
            // by a double sweep, choosing the end farther from the last tip, if any.
            let Some(&any) = px.iter().find(|&&li| s.label[li as usize] == label) else {
                return;
            };
            let a = geodesic(&mut s.geo, &[any], rw, rh, &s.label, label);
            let b = geodesic(&mut s.geo, &[a], rw, rh, &s.label, label);
            let root = match around {
                Some(c) if d2(to_xy(a), c) < d2(to_xy(b), c) => b,
                _ => a,
            };
            s.stack.push(root);
        }
        let roots = std::mem::take(&mut s.stack);
        let tip_li = geodesic(&mut s.geo, &roots, rw, rh, &s.label, label);
        let mut end_found = false;
        let mut ambiguity = 1.0;
        s.stack = roots;
        // The wire: the pixels the geodesic pass reached from the root.
        for &li in px {
            if s.geo.dist[li as usize] == u32::MAX {
                s.label[li as usize] = 0;
            }
        }
        let reached = px
            .iter()
            .filter(|&&li| s.geo.dist[li as usize] != u32::MAX)
            .count();
        // The tip is a wire *end*: among the geodesic local maxima, by decreasing distance, the first
        // whose nearby wire pixels all lie to one side. (Where a looped wire's fronts meet, the
        // farthest pixel has wire on both sides; where the tip crosses the shaft, the true end is
        // geodesically near the root.)
        let tip_li = {
            let mut cands: Vec<(u32, u32)> = Vec::new();
            for &li in px {
                let d = s.geo.dist[li as usize];
                if d == u32::MAX || d == 0 {
                    continue;
                }
                let (x, y) = (li as usize % rw, li as usize / rw);
                let mut is_max = true;
                'nb: for dy in [-1isize, 0, 1] {
                    for dx in [-1isize, 0, 1] {
                        let (xx, yy) = (x as isize + dx, y as isize + dy);
                        if xx < 0 || yy < 0 || xx >= rw as isize || yy >= rh as isize {
                            continue;
                        }
                        let j = yy as usize * rw + xx as usize;
                        if s.label[j] == label && s.geo.dist[j] != u32::MAX && s.geo.dist[j] > d {
                            is_max = false;
                            break 'nb;
                        }
                    }
                }
                if is_max {
                    cands.push((d, li));
                }
            }
            cands.sort_by(|a, b| b.0.cmp(&a.0).then(a.1.cmp(&b.1)));
            let border_ok = |li: u32| {
                let (lx, ly) = (li as usize % rw, li as usize / rw);
                let m = 3;
                !((lx < m && x0 > 0)
                    || (ly < m && y0 > 0)
                    || (lx + m >= rw && x1 < w)
                    || (ly + m >= rh && y1 < h))
            };
            let dall = s.geo.dist[tip_li as usize];
            let mut ends: Vec<(u32, u32)> = Vec::new();
            for &(d, li) in cands.iter() {
                if ends.len() >= 6 || d * 4 < dall {
                    break;
                }
                let p = to_xy(li);
                if ends.iter().any(|&(_, e)| d2(to_xy(e), p) < 64.0) {
                    continue;
                }
                if border_ok(li)
                    && endness(li, rw, rh, &s.label, label, &s.geo.dist) >= END_THRESHOLD
                    && !fork(li, rw, rh, &s.label, label, &s.geo.dist)
                    && !continues(li, rw, rh, &s.label, label, &s.geo.dist)
                {
                    ends.push((d, li));
                }
            }
            let chosen = match around {
                Some(c) => ends
                    .iter()
                    .copied()
                    .min_by(|a, b| d2(to_xy(a.1), c).total_cmp(&d2(to_xy(b.1), c))),
                None => ends.first().copied(),
            };
            match chosen {
                Some((dc, li)) => {
                    end_found = true;
                    let rivals = ends.iter().any(|&(d, e)| {
                        e != li
                            && match around {
                                Some(c) => d2(to_xy(e), c) < self.cfg.max_track_jump_px.powi(2),
                                None => 2 * d >= dc,
                            }
                    });
                    if rivals {
                        ambiguity = 0.4;
                    }
                    li
                }
                None => tip_li,
            }
        };
        let dmax = s.geo.dist[tip_li as usize];
        let tip_xy = to_xy(tip_li);
        if let Some(c) = around {
            let (lx, ly) = (tip_li as usize % rw, tip_li as usize / rw);
            let margin = 2;
            let on_border = (lx < margin && x0 > 0)
                || (ly < margin && y0 > 0)
                || (lx + margin >= rw && x1 < w)
                || (ly + margin >= rh && y1 < h);
            if on_border || d2(tip_xy, c) > self.cfg.max_track_jump_px.powi(2) {
                return;
            }
        }
        // Distal principal axis.
        let fit = (self.cfg.tip_fit_px * ORTHO as f64) as u32;
        let axis = weighted_axis(
            px,
            &s.geo.dist,
            &s.resp,
            dmax.saturating_sub(fit),
            dmax,
            &to_xy,
        );
        let Some((c, mut u)) = axis else { return };
        let toward = [tip_xy[0] - c[0], tip_xy[1] - c[1]];
        if u[0] * toward[0] + u[1] * toward[1] < 0.0 {
            u = [-u[0], -u[1]];
        }
        let back = weighted_axis(
            px,
            &s.geo.dist,
            &s.resp,
            dmax.saturating_sub(2 * fit),
            dmax.saturating_sub(fit),
            &to_xy,
        );
        let sample = |p: [f64; 2]| bilinear(&s.resp, rw, rh, p[0] - x0 as f64, p[1] - y0 as f64);
        let n = [-u[1], u[0]];
        // Across profile at the distal centroid: peak and half width at half maximum.
        let mut peak = 0.0f64;
        let mut prof = [0.0f64; 33];
        for (k, v) in prof.iter_mut().enumerate() {
            let t = (k as f64 - 16.0) * 0.25;
            *v = sample([c[0] + n[0] * t, c[1] + n[1] * t]);
            peak = peak.max(*v);
        }
        if peak <= 0.0 {
            return;
        }
        let half = 0.5 * peak;
        let kpk = prof
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1))
            .map_or(16, |(k, _)| k);
        let cross = |from: usize, step: isize| -> f64 {
            let mut k = from as isize;
            while k + step >= 0 && ((k + step) as usize) < prof.len() {
                let (a, b) = (prof[k as usize], prof[(k + step) as usize]);
                if b < half {
                    let f = if a > b { (a - half) / (a - b) } else { 0.0 };
                    return ((k - from as isize) as f64 + f * step as f64).abs() * 0.25;
                }
                k += step;
            }
            4.0
        };
        let hwhm = 0.5 * (cross(kpk, 1) + cross(kpk, -1));
        // Centre the axis on the ridge.
        let shift = (kpk as f64 - 16.0) * 0.25;
        let c = [c[0] + n[0] * shift, c[1] + n[1] * shift];
        // Along the axis: where the response falls under half the peak, past the tip pixel.
        let t_tip = (tip_xy[0] - c[0]) * u[0] + (tip_xy[1] - c[1]) * u[1];
        let ridge = |t: f64| {
            let p = [c[0] + u[0] * t, c[1] + u[1] * t];
            let mut m = 0.0f64;
            for sft in [-0.75, -0.25, 0.25, 0.75] {
                m = m.max(sample([p[0] + n[0] * sft, p[1] + n[1] * sft]));
            }
            m
        };
        let mut t = (t_tip - 2.0).max(0.0);
        let mut prev = ridge(t);
        let mut end_t = None;
        let t_stop = t_tip + 8.0;
        while t < t_stop {
            let t2 = t + 0.25;
            let v = ridge(t2);
            if v < half {
                let f = if prev > v {
                    (prev - half) / (prev - v)
                } else {
                    0.0
                };
                end_t = Some(t + 0.25 * f.clamp(0.0, 1.0));
                break;
            }
            prev = v;
            t = t2;
        }
        let sharp_end = end_t.is_some();
        let end_t = end_t.unwrap_or(t_tip);
        let tip_t = (end_t - hwhm).max(0.0);
        let tip_px = [c[0] + u[0] * tip_t, c[1] + u[1] * tip_t];
        // Bend: the turn from the proximal band's direction to the distal one.
        let (bend_px, turn_rad) = match back {
            Some((cb, _)) => {
                let bd = [c[0] - cb[0], c[1] - cb[1]];
                let bn = (bd[0] * bd[0] + bd[1] * bd[1]).sqrt();
                if bn > 1e-6 {
                    let bd = [bd[0] / bn, bd[1] / bn];
                    let crs = bd[0] * u[1] - bd[1] * u[0];
                    let dot = bd[0] * u[0] + bd[1] * u[1];
                    let turn = crs.atan2(dot);
                    let b = if turn.abs() >= self.cfg.min_bend_turn_deg.to_radians() {
                        let sg = turn.signum();
                        Some([sg * n[0], sg * n[1]])
                    } else {
                        None
                    };
                    (b, turn.abs())
                } else {
                    (None, 0.0)
                }
            }
            None => (None, 0.0),
        };
        // Background response statistics (a strided sample outside the component).
        s.bg.clear();
        let stride = ((rw * rh) / 4096).max(1) | 1;
        let mut i = 0;
        while i < rw * rh {
            let inside = prior.is_none_or(|p| p.mask[(y0 + i / rw) * w + x0 + i % rw] != 0);
            if s.label[i] != label && inside {
                s.bg.push(s.resp[i] as f32);
            }
            i += stride;
        }
        let (mu, sd) = mean_sd(&s.bg);
        let peak_resp = peak / 255.0;
        // Signal: the median response over the wire's pixels (a chance alignment of noise reaches
        // the thresholds at a few pixels; a wire holds its response along its whole length).
        s.bg.clear();
        s.bg.extend(
            px.iter()
                .filter(|&&li| s.geo.dist[li as usize] != u32::MAX)
                .map(|&li| s.resp[li as usize] as f32),
        );
        let median = if s.bg.is_empty() {
            0.0
        } else {
            let m = s.bg.len() / 2;
            s.bg.select_nth_unstable_by(m, f32::total_cmp);
            s.bg[m] as f64
        };
        let snr = (median - mu) / sd.max(2.0);
        let cfgc = &self.cfg;
        let contrast_term = ((snr - cfgc.zero_confidence_snr)
            / (cfgc.full_confidence_snr - cfgc.zero_confidence_snr))
            .clamp(0.0, 1.0);
        let length_term = (reached as f64 / (2.0 * cfgc.min_wire_px as f64)).min(1.0);
        let end_term = if sharp_end && end_found { 1.0 } else { 0.3 };
        let mut confidence =
            (contrast_term * length_term * end_term * consistency * ambiguity).clamp(0.0, 1.0);
        // Centreline: centroids of geodesic bands, tip first.
        let step = (cfgc.centreline_step_px * ORTHO as f64).max(1.0) as u32;
        let nb = (dmax / step) as usize + 1;
        s.bands.clear();
        s.bands.resize(nb, [0.0; 4]);
        s.band_box.clear();
        s.band_box.resize(
            nb,
            [
                f64::INFINITY,
                f64::INFINITY,
                f64::NEG_INFINITY,
                f64::NEG_INFINITY,
            ],
        );
        for &li in px {
            let d = s.geo.dist[li as usize];
            if d == u32::MAX {
                continue;
            }
            let b = ((dmax - d.min(dmax)) / step) as usize;
            let p = to_xy(li);
            let wgt = s.resp[li as usize] as f64;
            let band = &mut s.bands[b.min(nb - 1)];
            band[0] += p[0] * wgt;
            band[1] += p[1] * wgt;
            band[2] += wgt;
            band[3] += 1.0;
            let bx = &mut s.band_box[b.min(nb - 1)];
            *bx = [
                bx[0].min(p[0]),
                bx[1].min(p[1]),
                bx[2].max(p[0]),
                bx[3].max(p[1]),
            ];
        }
        // Two strands at one distance along the wire (a loop or a fold after a crossing): bands whose
        // extent spans more than one cross-section.
        let one_extent = (1.7 * (2.0 * hwhm + 1.0 + cfgc.centreline_step_px)).max(9.0);
        // Only the distal wire matters: a loop far behind the tip does not hide it.
        let distal = ((FOLD_WINDOW_PX / cfgc.centreline_step_px).ceil() as usize).clamp(1, nb);
        // A fold or loop whose strands all lie farther back than `near` bands, behind a clean
        // single strand that ends sharply in the one end found, does not hide that end (a knot or
        // a crossing on the shaft behind the tip).
        let near = ((FOLD_NEAR_PX / cfgc.centreline_step_px).ceil() as usize).max(1);
        let clean_end = sharp_end && end_found && ambiguity >= 1.0;
        let is_split = |b: &[f64; 4]| {
            b[2] >= b[0] && ((b[2] - b[0]).powi(2) + (b[3] - b[1]).powi(2)).sqrt() > one_extent
        };
        let split_bands = s.band_box[..distal].iter().filter(|b| is_split(b)).count();
        let first_split = s.band_box[..distal].iter().position(is_split);
        let split_near = !clean_end || first_split.is_some_and(|b| b < near);
        if split_bands >= 2 && split_near && !det.folded {
            confidence *= 0.3;
            det.folded = true;
        }
        // Folded or looped wire: where two strands share geodesic distances (a hairpin whose tip
        // lies back along the shaft, a loop), bands hold more than one cross-section and the tip
        // found may be the fold. Such a frame is not trusted.
        let last = (nb - 1).min(distal);
        if last >= 4 {
            s.bg.clear();
            s.bg.extend(s.bands[1..last].iter().map(|b| b[3] as f32));
            let m = s.bg.len() / 2;
            s.bg.select_nth_unstable_by(m, f32::total_cmp);
            // The reference: one cross-section (the measured width times the band's length), or the
            // median band where that is smaller; the median alone doubles when a loop fills the view.
            let one = (2.0 * hwhm + 1.0) * cfgc.centreline_step_px;
            let med = (s.bg[m] as f64).min(one).max(1.0);
            let excess: f64 = s.bands[1..last]
                .iter()
                .map(|b| (b[3] - MULTI_STRAND_BAND * med).max(0.0))
                .sum();
            let first_wide = s.bands[1..last]
                .iter()
                .position(|b| b[3] > MULTI_STRAND_BAND * med)
                .map(|b| b + 1);
            let wide_near = !clean_end || first_wide.is_some_and(|b| b < near);
            if excess > MULTI_STRAND_EXCESS * med && wide_near {
                confidence *= 0.3;
                det.folded = true;
            }
        }
        // A loop near the tip: the distal wire (with any shaft crossing its box) encloses background.
        // The farthest end of a looped wire is often the loop's apex or a stub past the crossing,
        // and band widths miss a loop whose strands cross at a steep angle.
        if !det.folded {
            let lo = dmax.saturating_sub((FOLD_WINDOW_PX * ORTHO as f64) as u32);
            // The most a loop of the distal window's wire can enclose (a circle of that perimeter);
            // a larger hole is closed far back along the shaft, behind the tip.
            let max_loop_px =
                (FOLD_WINDOW_PX * FOLD_WINDOW_PX / (4.0 * std::f64::consts::PI)) as usize;
            let tip_local = [tip_px[0] - x0 as f64, tip_px[1] - y0 as f64];
            let (holes, near) = enclosed_px(
                px,
                &s.geo.dist,
                lo,
                rw,
                rh,
                tip_local,
                &mut s.hole,
                &mut s.stack,
            );
            det.hole_px = holes;
            det.hole_tip_px = near;
            if (MIN_HOLE_PX..=max_loop_px).contains(&holes) && near <= HOLE_TIP_PX {
                confidence *= 0.3;
                det.folded = true;
            }
        }
        det.centreline_px.push(tip_px);
        for band in s.bands.iter().skip(1) {
            if band[2] > 0.0 {
                det.centreline_px
                    .push([band[0] / band[2], band[1] / band[2]]);
            }
        }
        for &li in px {
            let li = li as usize;
            if s.geo.dist[li] == u32::MAX {
                continue;
            }
            let fi = (y0 + li / rw) * w + x0 + li % rw;
            det.mask[fi] = 1;
            s.mask_set.push(fi as u32);
        }
        det.wire_px = reached;
        det.tip = Some(TipPx {
            tip_px,
            dir_px: u,
            bend_px,
            turn_rad,
        });
        det.confidence = confidence;
        det.strength = comp.mass / comp.len as f64;
        det.contrast = peak_resp;
        det.snr = snr;
    }
}

/// Background pixels enclosed by the wire in the box of its distal pixels (geodesic distance
/// `>= lo`): the box (grown by one pixel, within the region) is flood-filled 4-connected from its
/// border through non-wire pixels; what the fill does not reach lies inside a loop of the wire.
/// Returns the count and the distance from `tip` (region coordinates, px) to the nearest enclosed
/// pixel centre (infinite when none). `box_buf` and `stack` are scratch (`stack` is left empty).
// Indexing: `box_buf` is resized to the box (`bw * bh`), box coordinates stay inside `rw x rh`,
// and `dist` is `rw * rh`; the flood fill's inner loop. The arguments are the component, its
// region and two scratch buffers, as for `components`.
#[allow(clippy::indexing_slicing, clippy::too_many_arguments)]
fn enclosed_px(
    px: &[u32],
    dist: &[u32],
    lo: u32,
    rw: usize,
    rh: usize,
    tip: [f64; 2],
    box_buf: &mut Vec<u8>,
    stack: &mut Vec<u32>,
) -> (usize, f64) {
    let mut b = [usize::MAX, usize::MAX, 0usize, 0usize];
    for &li in px {
        let d = dist[li as usize];
        if d == u32::MAX || d < lo {
            continue;
        }
        let (x, y) = (li as usize % rw, li as usize / rw);
        b = [b[0].min(x), b[1].min(y), b[2].max(x), b[3].max(y)];
    }
    if b[0] > b[2] {
        return (0, f64::INFINITY);
    }
    let (bx0, by0) = (b[0].saturating_sub(1), b[1].saturating_sub(1));
    let (bx1, by1) = ((b[2] + 2).min(rw), (b[3] + 2).min(rh));
    let (bw, bh) = (bx1 - bx0, by1 - by0);
    box_buf.clear();
    box_buf.resize(bw * bh, 0);
    for &li in px {
        if dist[li as usize] == u32::MAX {
            continue;
        }
        let (x, y) = (li as usize % rw, li as usize / rw);
        if (bx0..bx1).contains(&x) && (by0..by1).contains(&y) {
            box_buf[(y - by0) * bw + (x - bx0)] = 1;
        }
    }
    stack.clear();
    for y in 0..bh {
        for x in 0..bw {
            if (x == 0 || y == 0 || x + 1 == bw || y + 1 == bh) && box_buf[y * bw + x] == 0 {
                box_buf[y * bw + x] = 2;
                stack.push((y * bw + x) as u32);
            }
        }
    }
    while let Some(i) = stack.pop() {
        let (x, y) = (i as usize % bw, i as usize / bw);
        let mut visit = |j: usize| {
            if box_buf[j] == 0 {
                box_buf[j] = 2;
                stack.push(j as u32);
            }
        };
        if x > 0 {
            visit(i as usize - 1);
        }
        if x + 1 < bw {
            visit(i as usize + 1);
        }
        if y > 0 {
            visit(i as usize - bw);
        }
        if y + 1 < bh {
            visit(i as usize + bw);
        }
    }
    let (mut n, mut near) = (0usize, f64::INFINITY);
    for (i, _) in box_buf.iter().enumerate().filter(|(_, v)| **v == 0) {
        n += 1;
        let (x, y) = ((bx0 + i % bw) as f64 + 0.5, (by0 + i / bw) as f64 + 0.5);
        near = near.min(((x - tip[0]).powi(2) + (y - tip[1]).powi(2)).sqrt());
    }
    (n, near)
}

/// The pixels of the straight line from `a` to `b` (region indices), ends excluded.
fn line_px(a: u32, b: u32, rw: usize) -> impl Iterator<Item = usize> {
    let (ax, ay) = ((a as usize % rw) as f64, (a as usize / rw) as f64);
    let (bx, by) = ((b as usize % rw) as f64, (b as usize / rw) as f64);
    let steps = ((ax - bx).abs().max((ay - by).abs())).ceil() as usize;
    (1..steps).map(move |t| {
        let f = t as f64 / steps as f64;
        let (x, y) = (
            (ax + (bx - ax) * f).round() as usize,
            (ay + (by - ay) * f).round() as usize,
        );
        y * rw + x
    })
}

/// Whether two boxes `[x0, y0, x1, y1]` (inclusive) are farther than `gap` apart on either axis.
fn boxes_apart(a: [usize; 4], b: [usize; 4], gap: usize) -> bool {
    a[0] > b[2] + gap || b[0] > a[2] + gap || a[1] > b[3] + gap || b[1] > a[3] + gap
}

/// The closest pair of pixels (region indices) of `a` and `b`: `(squared distance, from a, from b)`;
/// `usize::MAX` when either is empty.
fn closest_pair(a: &[u32], b: &[u32], rw: usize) -> (usize, u32, u32) {
    let mut closest = (usize::MAX, 0u32, 0u32);
    for &pa in a {
        let (ax, ay) = ((pa as usize % rw) as isize, (pa as usize / rw) as isize);
        for &pb in b {
            let (bx, by) = ((pb as usize % rw) as isize, (pb as usize / rw) as isize);
            let dd = ((ax - bx).pow(2) + (ay - by).pow(2)) as usize;
            if dd < closest.0 {
                closest = (dd, pa, pb);
            }
        }
    }
    closest
}

/// Whether every pixel on the straight line between the wire pixels `a` and `b` is at most
/// [`KNOT_DARK_MARGIN`] gray levels brighter than the brighter of them (`raw`: the frame's gray
/// level of a region pixel). Overlapping passes of the wire image darker than one, so a knot
/// between two pieces is dark throughout; background between a wire and another line is brighter.
fn dark_between(a: u32, b: u32, rw: usize, raw: &impl Fn(u32) -> u8) -> bool {
    let ends = raw(a).max(raw(b)) as u16 + KNOT_DARK_MARGIN;
    line_px(a, b, rw).all(|li| raw(li as u32) as u16 <= ends)
}

/// Joins the 8-connected pieces of one component (`px`, those still labelled `label` after the
/// relative cut) as strong as the wire (mean line response `resp` at least `min_mean`) that come
/// within [`KNOT_GAP_PX`] of each other across dark pixels ([`dark_between`]: a knot or a dip of
/// the response along the wire, not background): the line between them is labelled and pushed to
/// `merged`. `marks` (`rw * rh`, zero outside this call) and `stack`
/// are scratch.
// Indexing: `px` holds region indices (`< rw * rh`), `labels`, `marks` and `resp` are `rw * rh`,
// neighbours are bounds-checked against `rw`, `rh`, line pixels lie between two region pixels, and
// piece ids are at most `MAX_PIECES` (`root` has `n + 1` entries).
#[allow(clippy::indexing_slicing, clippy::too_many_arguments)]
fn join_pieces(
    px: &[u32],
    resp: &[u8],
    min_mean: f64,
    labels: &mut [u32],
    label: u32,
    rw: usize,
    rh: usize,
    raw: &impl Fn(u32) -> u8,
    marks: &mut Vec<u8>,
    stack: &mut Vec<u32>,
    merged: &mut Vec<u32>,
) {
    const MAX_PIECES: u8 = 16;
    if marks.len() != rw * rh {
        marks.clear();
        marks.resize(rw * rh, 0);
    }
    // Piece ids 1..=MAX_PIECES; pieces of fewer than 3 px are left alone.
    let mut pieces: Vec<(u8, [usize; 4])> = Vec::new();
    let mut n = 0u8;
    let mut too_many = false;
    for &start in px {
        let start = start as usize;
        if labels[start] != label || marks[start] != 0 {
            continue;
        }
        if n == MAX_PIECES {
            too_many = true;
            break;
        }
        n += 1;
        marks[start] = n;
        stack.clear();
        stack.push(start as u32);
        let mut b = [usize::MAX, usize::MAX, 0usize, 0usize];
        let mut count = 0;
        let mut sum = 0.0;
        while let Some(i) = stack.pop() {
            let i = i as usize;
            let (x, y) = (i % rw, i / rw);
            b = [b[0].min(x), b[1].min(y), b[2].max(x), b[3].max(y)];
            count += 1;
            sum += resp[i] as f64;
            for dy in -1isize..=1 {
                for dx in -1isize..=1 {
                    let (xx, yy) = (x as isize + dx, y as isize + dy);
                    if xx < 0 || yy < 0 || xx >= rw as isize || yy >= rh as isize {
                        continue;
                    }
                    let j = yy as usize * rw + xx as usize;
                    if labels[j] == label && marks[j] == 0 {
                        marks[j] = n;
                        stack.push(j as u32);
                    }
                }
            }
        }
        if count >= 3 && sum / count as f64 >= min_mean {
            pieces.push((n, b));
        }
    }
    if !too_many && pieces.len() >= 2 {
        // The component's pixels grouped by piece (a counting sort into `stack`), so that the
        // closest-pair search of two pieces visits only their own pixels.
        let mut start = [0usize; MAX_PIECES as usize + 2];
        for &li in px {
            start[marks[li as usize] as usize + 1] += 1;
        }
        for k in 1..start.len() {
            start[k] += start[k - 1];
        }
        let mut fill = start;
        stack.clear();
        stack.resize(px.len(), 0);
        for &li in px {
            let m = marks[li as usize] as usize;
            stack[fill[m]] = li;
            fill[m] += 1;
        }
        let piece = |id: u8| &stack[start[id as usize]..start[id as usize + 1]];
        // Union-find over piece ids.
        let mut root: Vec<u8> = (0..=n).collect();
        fn find(root: &mut [u8], mut i: u8) -> u8 {
            while root[i as usize] != i {
                root[i as usize] = root[root[i as usize] as usize];
                i = root[i as usize];
            }
            i
        }
        for i in 0..pieces.len() {
            for j in i + 1..pieces.len() {
                let ((pi, bi), (pj, bj)) = (pieces[i], pieces[j]);
                if find(&mut root, pi) == find(&mut root, pj) || boxes_apart(bi, bj, KNOT_GAP_PX) {
                    continue;
                }
                let (dd, pa, pb) = closest_pair(piece(pi), piece(pj), rw);
                if dd > KNOT_GAP_PX * KNOT_GAP_PX || !dark_between(pa, pb, rw, raw) {
                    continue;
                }
                let (ri, rj) = (find(&mut root, pi), find(&mut root, pj));
                root[ri as usize] = rj;
                for li in line_px(pa, pb, rw) {
                    if labels[li] != label {
                        labels[li] = label;
                        merged.push(li as u32);
                    }
                }
            }
        }
    }
    for &li in px {
        marks[li as usize] = 0;
    }
}

fn mean_sd(v: &[f32]) -> (f64, f64) {
    if v.is_empty() {
        return (0.0, 1.0);
    }
    let n = v.len() as f64;
    let m = v.iter().map(|&x| x as f64).sum::<f64>() / n;
    let var = v.iter().map(|&x| (x as f64 - m).powi(2)).sum::<f64>() / n;
    (m, var.sqrt())
}

/// Bilinear sample of a `w x h` u8 image at pixel coordinates (centres at `i + 0.5`); 0 outside.
fn bilinear(img: &[u8], w: usize, h: usize, x: f64, y: f64) -> f64 {
    let (fx, fy) = (x - 0.5, y - 0.5);
    if !(fx >= 0.0 && fy >= 0.0 && fx < (w - 1) as f64 && fy < (h - 1) as f64) {
        return 0.0;
    }
    let (ix, iy) = (fx as usize, fy as usize);
    let (tx, ty) = (fx - ix as f64, fy - iy as f64);
    let i = iy * w + ix;
    let (Some(&[a, b]), Some(&[c, d])) = (img.get(i..i + 2), img.get(i + w..i + w + 2)) else {
        return 0.0;
    };
    let (a, b, c, d) = (a as f64, b as f64, c as f64, d as f64);
    let top = a + (b - a) * tx;
    let bot = c + (d - c) * tx;
    top + (bot - top) * ty
}

/// Runs `[x_start, x_end)` of nonzero values of a row-major `mask` of width `w`, per row.
fn mask_runs(mask: &[u8], w: usize) -> Vec<Vec<[u32; 2]>> {
    if w == 0 {
        return Vec::new();
    }
    mask.chunks(w)
        .map(|row| {
            let mut runs = Vec::new();
            let mut start = None;
            for (x, &m) in row.iter().enumerate() {
                match (m != 0, start) {
                    (true, None) => start = Some(x),
                    (false, Some(a)) => {
                        runs.push([a as u32, x as u32]);
                        start = None;
                    }
                    _ => {}
                }
            }
            if let Some(a) = start {
                runs.push([a as u32, row.len() as u32]);
            }
            runs
        })
        .collect()
}

/// The response `255 * (1 - I / b)` over `region` of `frame` into `out` (region-sized, row-major);
/// 0 within `d` of the frame edge and outside the prior (given as its per-row runs, see
/// [`mask_runs`]; only the pixels inside a run are computed).
// Indexing: rows `y ± d` and columns `x ± d` stay inside the frame (`lo..w - hi`, `lo..h - hi`
// with `hi, lo >= d, dd`), runs are clamped to those columns, `out` is region-sized; the per-pixel
// kernel.
#[allow(clippy::indexing_slicing)]
fn line_response(
    frame: &GrayFrame<'_>,
    region: [usize; 4],
    d: usize,
    prior_runs: Option<&[Vec<[u32; 2]>]>,
    out: &mut Vec<u8>,
) {
    let (w, h) = (frame.width(), frame.height());
    let px = frame.pixels();
    let [x0, y0, x1, y1] = region;
    let rw = x1 - x0;
    out.clear();
    out.resize(rw * (y1 - y0), 0);
    let dd = ((d as f64) / std::f64::consts::SQRT_2).round().max(1.0) as usize;
    let (lo, hi) = (d.max(dd), d.max(dd));
    if w <= 2 * hi || h <= 2 * hi {
        return;
    }
    let xs = x0.max(lo);
    let xe = x1.min(w - hi);
    if xs >= xe {
        return;
    }
    let full = [[xs as u32, xe as u32]];
    for y in y0.max(lo)..y1.min(h - hi) {
        let row = |yy: usize| &px[yy * w..(yy + 1) * w];
        let (c, up, dn, u2, d2) = (row(y), row(y - d), row(y + d), row(y - dd), row(y + dd));
        let runs: &[[u32; 2]] = match prior_runs {
            Some(r) => r.get(y).map_or(&[], Vec::as_slice),
            None => &full,
        };
        for &[a, b] in runs {
            let (a, b) = ((a as usize).max(xs), (b as usize).min(xe));
            if a >= b {
                continue;
            }
            let o = &mut out[(y - y0) * rw + (a - x0)..(y - y0) * rw + (b - x0)];
            for (k, ov) in o.iter_mut().enumerate() {
                let x = a + k;
                let hz = c[x - d].min(c[x + d]);
                let vt = up[x].min(dn[x]);
                let g1 = u2[x - dd].min(d2[x + dd]);
                let g2 = u2[x + dd].min(d2[x - dd]);
                let b = hz.max(vt).max(g1).max(g2) as f32;
                let v = c[x] as f32;
                let r = if b > v { 255.0 * (1.0 - v / b) } else { 0.0 };
                *ov = r as u8;
            }
        }
    }
}

/// Hysteresis components of `resp` (`rw x rh`): seeds `>= seed`, grown 8-connected through
/// `>= grow`; components under `min_px` pixels are dropped (their pixels keep label 0).
///
/// `label` is kept between frames and is zero except where the last frame labelled: the pixels of
/// its components (`comp_px`) and of its gap bridges (`merged`). Those are cleared here, not the
/// whole buffer: a full frame's label buffer is 1 MiB, its wire a few hundred pixels.
// Indexing: `label` is resized to `rw * rh` (the length of `resp`) and neighbours are bounds-
// checked against `rw`, `rh`; the per-pixel flood fill.
#[allow(clippy::too_many_arguments, clippy::indexing_slicing)]
fn components(
    resp: &[u8],
    rw: usize,
    rh: usize,
    seed: u8,
    grow: u8,
    min_px: usize,
    label: &mut Vec<u32>,
    comps: &mut Vec<Comp>,
    comp_px: &mut Vec<u32>,
    stack: &mut Vec<u32>,
    merged: &[u32],
    dropped: &mut Vec<u32>,
) {
    let s = Scratch2 {
        label,
        comps,
        comp_px,
        stack,
    };
    for &li in s.comp_px.iter().chain(merged) {
        s.label[li as usize] = 0;
    }
    if s.label.len() < rw * rh {
        s.label.resize(rw * rh, 0);
    }
    s.comps.clear();
    s.comp_px.clear();
    dropped.clear();
    const VISITED: u32 = u32::MAX;
    for i in 0..rw * rh {
        if resp[i] < seed || s.label[i] != 0 {
            continue;
        }
        let start = s.comp_px.len();
        let id = s.comps.len() as u32 + 1;
        s.stack.clear();
        s.stack.push(i as u32);
        s.label[i] = id;
        let mut mass = 0.0;
        while let Some(li) = s.stack.pop() {
            let li = li as usize;
            s.comp_px.push(li as u32);
            mass += resp[li] as f64;
            let (x, y) = (li % rw, li / rw);
            for dy in [-1isize, 0, 1] {
                let yy = y as isize + dy;
                if yy < 0 || yy >= rh as isize {
                    continue;
                }
                for dx in [-1isize, 0, 1] {
                    let xx = x as isize + dx;
                    if xx < 0 || xx >= rw as isize {
                        continue;
                    }
                    let j = yy as usize * rw + xx as usize;
                    if s.label[j] == 0 && resp[j] >= grow {
                        s.label[j] = id;
                        s.stack.push(j as u32);
                    }
                }
            }
        }
        let len = s.comp_px.len() - start;
        if len >= min_px {
            s.comps.push(Comp { start, len, mass });
        } else {
            for k in start..s.comp_px.len() {
                s.label[s.comp_px[k] as usize] = VISITED;
            }
            dropped.extend_from_slice(&s.comp_px[start..]);
            s.comp_px.truncate(start);
        }
    }
    // Kept components have ids 1..=k in order (a dropped one's id is reused by the next one, its
    // pixels having been marked visited); visited pixels of dropped components become 0.
    for &li in dropped.iter() {
        s.label[li as usize] = 0;
    }
}

struct Scratch2<'a> {
    label: &'a mut Vec<u32>,
    comps: &'a mut Vec<Comp>,
    comp_px: &'a mut Vec<u32>,
    stack: &'a mut Vec<u32>,
}

/// The geodesic pass's buffers, kept between frames.
#[derive(Debug, Default, Clone)]
struct Geodesic {
    /// Distance per region pixel; `u32::MAX` except at the indices in `dist_set`.
    dist: Vec<u32>,
    /// Indices of `dist` written by the last pass.
    dist_set: Vec<u32>,
    buckets: Vec<Vec<u32>>,
}

/// Chamfer (5-7) geodesic distance over the pixels labelled `label` from `roots`, into `s.geo.dist`;
/// returns the farthest pixel. `dist` is `u32::MAX` except at the indices in `dist_set` (the last
/// pass's), which are reset here rather than the whole buffer (1 MiB for a full frame, up to three
/// passes per frame).
// Indexing: `dist` is resized to `rw * rh` (the length of `labels`), roots and neighbours are
// region pixels, bucket indices are taken mod `NB` (the buckets' count); the per-pixel pass.
#[allow(clippy::indexing_slicing)]
fn geodesic(
    g: &mut Geodesic,
    roots: &[u32],
    rw: usize,
    rh: usize,
    labels: &[u32],
    label: u32,
) -> u32 {
    let Geodesic {
        dist,
        dist_set,
        buckets,
    } = g;
    for &li in dist_set.iter() {
        dist[li as usize] = u32::MAX;
    }
    dist_set.clear();
    if dist.len() < rw * rh {
        dist.resize(rw * rh, u32::MAX);
    }
    const NB: usize = 8;
    if buckets.len() != NB {
        *buckets = vec![Vec::new(); NB];
    }
    for b in buckets.iter_mut() {
        b.clear();
    }
    for &r in roots {
        dist[r as usize] = 0;
        dist_set.push(r);
        buckets[0].push(r);
    }
    let mut far = roots.first().copied().unwrap_or(0);
    let mut cur = 0u32;
    let mut pending = roots.len();
    while pending > 0 {
        let bi = (cur as usize) % NB;
        while let Some(li) = buckets[bi].pop() {
            pending -= 1;
            let d = dist[li as usize];
            if d != cur {
                continue;
            }
            if d > dist[far as usize] || dist[far as usize] == u32::MAX {
                far = li;
            }
            let (x, y) = ((li as usize) % rw, (li as usize) / rw);
            for dy in [-1isize, 0, 1] {
                let yy = y as isize + dy;
                if yy < 0 || yy >= rh as isize {
                    continue;
                }
                for dx in [-1isize, 0, 1] {
                    if dx == 0 && dy == 0 {
                        continue;
                    }
                    let xx = x as isize + dx;
                    if xx < 0 || xx >= rw as isize {
                        continue;
                    }
                    let j = yy as usize * rw + xx as usize;
                    if labels[j] != label {
                        continue;
                    }
                    let nd = d + if dx != 0 && dy != 0 { DIAG } else { ORTHO };
                    if nd < dist[j] {
                        if dist[j] == u32::MAX {
                            dist_set.push(j as u32);
                        }
                        dist[j] = nd;
                        buckets[(nd as usize) % NB].push(j as u32);
                        pending += 1;
                    }
                }
            }
        }
        cur += 1;
    }
    far
}

/// Least one-sidedness of the wire around a tip candidate.
const END_THRESHOLD: f64 = 0.6;

/// One-sidedness of the reached wire pixels within 5 px of `li` and within 10 px of it along the
/// wire (geodesically): `|sum(q - p)| / sum|q - p|` (about 1 at a line's end, about 0 in its
/// middle). Wire that is near in the image but far along the wire (the shaft beside the end of a
/// tip curled back onto it) does not make an end a middle.
// Indexing: neighbours are bounds-checked against `rw`, `rh`; `labels` and `dist` are `rw * rh`.
#[allow(clippy::indexing_slicing)]
fn endness(li: u32, rw: usize, rh: usize, labels: &[u32], label: u32, dist: &[u32]) -> f64 {
    const R: isize = 5;
    let d0 = dist[li as usize];
    let (x, y) = ((li as usize % rw) as isize, (li as usize / rw) as isize);
    let (mut sx, mut sy, mut sn) = (0.0, 0.0, 0.0);
    for dy in -R..=R {
        let yy = y + dy;
        if yy < 0 || yy >= rh as isize {
            continue;
        }
        for dx in -R..=R {
            let xx = x + dx;
            if xx < 0 || xx >= rw as isize || (dx == 0 && dy == 0) || dx * dx + dy * dy > R * R {
                continue;
            }
            let j = yy as usize * rw + xx as usize;
            if labels[j] == label
                && dist[j] != u32::MAX
                && dist[j].saturating_add(2 * R as u32 * ORTHO) >= d0
            {
                let (fx, fy) = (dx as f64, dy as f64);
                sx += fx;
                sy += fy;
                sn += (fx * fx + fy * fy).sqrt();
            }
        }
    }
    if sn <= 0.0 {
        return 0.0;
    }
    (sx * sx + sy * sy).sqrt() / sn
}

/// Whether the wire runs on past `li`: a reached pixel within 8 px lies more than 3 px farther
/// along the wire. The outer rim of a sharp turn (a hairpin's U, whose strands merge near the
/// apex so that the geodesic crosses between them) can hold a local maximum of the chamfer
/// distance that looks like an end from its neighbourhood, while the wire goes on round the turn
/// and back; a true end has no wire beyond it.
// Indexing: neighbours are bounds-checked against `rw`, `rh`; `labels` and `dist` are `rw * rh`.
#[allow(clippy::indexing_slicing)]
fn continues(li: u32, rw: usize, rh: usize, labels: &[u32], label: u32, dist: &[u32]) -> bool {
    const R: isize = 8;
    let d0 = dist[li as usize];
    let (x, y) = ((li as usize % rw) as isize, (li as usize / rw) as isize);
    for dy in -R..=R {
        let yy = y + dy;
        if yy < 0 || yy >= rh as isize {
            continue;
        }
        for dx in -R..=R {
            let xx = x + dx;
            if xx < 0 || xx >= rw as isize || dx * dx + dy * dy > R * R {
                continue;
            }
            let j = yy as usize * rw + xx as usize;
            if labels[j] == label && dist[j] != u32::MAX && dist[j] > d0 + 3 * ORTHO {
                return true;
            }
        }
    }
    false
}

/// Whether the geodesic fronts reaching `li` come from two strands: the reached pixels 5 to 7 px
/// back along the geodesic, within 9 px of `li`, spread over more than one cross-section of the
/// wire (a loop's meeting point rather than an end).
// Indexing: neighbours are bounds-checked against `rw`, `rh` (`labels`, `dist` are `rw * rh`) and
// `band` is filled only while `n < band.len()`.
#[allow(clippy::indexing_slicing)]
fn fork(li: u32, rw: usize, rh: usize, labels: &[u32], label: u32, dist: &[u32]) -> bool {
    const R: isize = 11;
    let d0 = dist[li as usize];
    let (x, y) = ((li as usize % rw) as isize, (li as usize / rw) as isize);
    let mut band: [(isize, isize); 64] = [(0, 0); 64];
    let mut n = 0;
    for dy in -R..=R {
        let yy = y + dy;
        if yy < 0 || yy >= rh as isize {
            continue;
        }
        for dx in -R..=R {
            let xx = x + dx;
            if xx < 0 || xx >= rw as isize {
                continue;
            }
            let j = yy as usize * rw + xx as usize;
            if labels[j] != label || dist[j] == u32::MAX || dist[j] > d0 {
                continue;
            }
            let back = d0 - dist[j];
            if (6 * ORTHO..=8 * ORTHO).contains(&back) && n < band.len() {
                band[n] = (xx, yy);
                n += 1;
            }
        }
    }
    let mut extent = 0isize;
    for i in 0..n {
        for j in i + 1..n {
            let (a, b) = (band[i], band[j]);
            extent = extent.max((a.0 - b.0).pow(2) + (a.1 - b.1).pow(2));
        }
    }
    extent > 10 * 10
}

/// Response-weighted centroid and principal axis of the component pixels with geodesic distance in
/// `[lo, hi]`.
fn weighted_axis(
    px: &[u32],
    dist: &[u32],
    resp: &[u8],
    lo: u32,
    hi: u32,
    to_xy: &dyn Fn(u32) -> [f64; 2],
) -> Option<([f64; 2], [f64; 2])> {
    let (mut sw, mut sx, mut sy) = (0.0, 0.0, 0.0);
    let mut pts = 0usize;
    for &li in px {
        let (Some(&d), Some(&r)) = (dist.get(li as usize), resp.get(li as usize)) else {
            continue;
        };
        if d < lo || d > hi {
            continue;
        }
        let p = to_xy(li);
        let wgt = r as f64 + 1.0;
        sw += wgt;
        sx += wgt * p[0];
        sy += wgt * p[1];
        pts += 1;
    }
    if pts < 2 || sw <= 0.0 {
        return None;
    }
    let c = [sx / sw, sy / sw];
    let (mut cxx, mut cxy, mut cyy) = (0.0, 0.0, 0.0);
    for &li in px {
        let (Some(&d), Some(&r)) = (dist.get(li as usize), resp.get(li as usize)) else {
            continue;
        };
        if d < lo || d > hi {
            continue;
        }
        let p = to_xy(li);
        let wgt = r as f64 + 1.0;
        let (dx, dy) = (p[0] - c[0], p[1] - c[1]);
        cxx += wgt * dx * dx;
        cxy += wgt * dx * dy;
        cyy += wgt * dy * dy;
    }
    let theta = 0.5 * (2.0 * cxy).atan2(cxx - cyy);
    Some((c, [theta.cos(), theta.sin()]))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The prior's runs give exactly the full response with the pixels outside the mask zeroed
    /// (the response is computed only inside the runs, a speed-up that must not change a value).
    #[test]
    fn line_response_over_prior_runs_equals_the_masked_full_response() {
        let (w, h) = (97usize, 61usize);
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        let px: Vec<u8> = (0..w * h).map(|_| (next() % 256) as u8).collect();
        // Blobs and stripes, touching the frame edges, plus isolated pixels.
        let mask: Vec<u8> = (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as i64, (i / w) as i64);
                let blob = (x - 30).pow(2) + (y - 20).pow(2) < 300;
                let stripe = (x + 2 * y) % 23 < 4;
                let dot = next() % 50 == 0;
                u8::from(blob || stripe || dot || x == 0 || x == w as i64 - 1)
            })
            .collect();
        let frame = GrayFrame::new(w, h, &px).unwrap();
        let runs = mask_runs(&mask, w);
        for region in [[0, 0, w, h], [10, 5, 60, 40], [80, 50, w, h], [0, 0, 3, 3]] {
            for d in [1usize, 3, 5] {
                let (mut full, mut fast) = (Vec::new(), Vec::new());
                line_response(&frame, region, d, None, &mut full);
                line_response(&frame, region, d, Some(&runs), &mut fast);
                let [x0, y0, x1, _] = region;
                let rw = x1 - x0;
                for (k, v) in full.iter_mut().enumerate() {
                    let (x, y) = (x0 + k % rw, y0 + k / rw);
                    if mask[y * w + x] == 0 {
                        *v = 0;
                    }
                }
                assert_eq!(full, fast, "region {region:?}, d {d}");
            }
        }
        assert_eq!(
            mask_runs(&[0, 1, 1, 0, 1, 0, 0, 1], 4),
            vec![vec![[1, 3]], vec![[0, 1], [3, 4]]]
        );
        assert!(mask_runs(&[], 0).is_empty());
    }

    /// A synthetic frame: a bright noisy field, a dark wire (a smooth random curve from the left
    /// edge), a second strand close to it where `fold` (a gap to bridge), and small dark specks
    /// (components dropped as too small).
    /// Draws a 2x2 px wire dot (gray 70) with its corner at (`x`, `y`), clipped to the frame.
    /// A fresh pipeline's full-frame detection of `px` (`w x h`) under a vessel prior that allows
    /// every pixel, the wire entering at `entry`.
    fn detect_full(px: &[u8], w: usize, h: usize, entry: [f64; 2]) -> Detection {
        let mut p = Pipeline::new(PerceptionConfig::default()).unwrap();
        p.set_prior(VesselPrior {
            width: w,
            height: h,
            mask: vec![1; w * h],
            entry_px: Some(entry),
        })
        .unwrap();
        p.process_full_frame(&GrayFrame::new(w, h, px).unwrap())
            .unwrap()
            .clone()
    }

    fn darken(px: &mut [u8], w: usize, h: usize, x: f64, y: f64) {
        for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
            let (xi, yi) = (x as i64 + dx, y as i64 + dy);
            if xi >= 0 && yi >= 0 && (xi as usize) < w && (yi as usize) < h {
                px[yi as usize * w + xi as usize] = 70;
            }
        }
    }

    fn wire_frame(w: usize, h: usize, seed: u64, fold: bool) -> Vec<u8> {
        let mut state = seed | 1;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        let mut px: Vec<u8> = (0..w * h).map(|_| 190 + (next() % 20) as u8).collect();
        let dark = |px: &mut Vec<u8>, x: f64, y: f64| darken(px, w, h, x, y);
        let (mut x, mut y, mut a) = (1.0f64, h as f64 / 2.0, 0.0f64);
        let len = 40 + (next() % 80) as usize;
        let mut path = Vec::new();
        for _ in 0..len {
            a += ((next() % 1000) as f64 / 1000.0 - 0.5) * 0.3;
            x += a.cos();
            y += a.sin();
            dark(&mut px, x, y);
            path.push((x, y));
        }
        if fold {
            for &(x, y) in path.iter().rev().take(25).skip(3) {
                dark(&mut px, x, y + 4.0);
            }
        }
        for _ in 0..6 {
            let (sx, sy) = ((next() % w as u64) as f64, (next() % h as u64) as f64);
            dark(&mut px, sx, sy);
        }
        px
    }

    /// The label and distance buffers are kept between frames and only the pixels the last frame
    /// touched are cleared: a pipeline reused over frames of different regions (full frames and
    /// tracked ones) must give exactly what a fresh pipeline gives on the same frame and track.
    #[test]
    fn a_reused_pipeline_detects_exactly_as_a_fresh_one() {
        let (w, h) = (160usize, 120usize);
        let prior = VesselPrior {
            width: w,
            height: h,
            mask: vec![1; w * h],
            entry_px: Some([1.5, h as f64 / 2.0]),
        };
        let fresh = || {
            let mut p = Pipeline::new(PerceptionConfig::default()).unwrap();
            p.set_prior(prior.clone()).unwrap();
            p
        };
        let mut reused = fresh();
        let mut tracked_frames = 0;
        for k in 0..24u64 {
            let a = wire_frame(w, h, 0x51_7cc1_b727_220a ^ k, k % 3 == 0);
            let b = wire_frame(w, h, 0x2545_f491_4f6c_dd1d ^ k, k % 4 == 1);
            let fa = GrayFrame::new(w, h, &a).unwrap();
            let fb = GrayFrame::new(w, h, &b).unwrap();
            let got = format!("{:?}", reused.process_full_frame(&fa).unwrap());
            let mut f1 = fresh();
            let want = format!("{:?}", f1.process_full_frame(&fa).unwrap());
            assert_eq!(got, want, "full frame {k}");
            // Then a frame processed with the track (a region when tracking, else in full).
            let got = reused.process(&fb).unwrap().clone();
            tracked_frames += usize::from(got.mode == DetectionMode::Tracked);
            let want = format!("{:?}", f1.process(&fb).unwrap());
            assert_eq!(format!("{got:?}"), want, "frame {k} after the full frame");
        }
        assert!(
            tracked_frames > 0,
            "no frame was tracked: the test would not cover regions"
        );
    }

    /// Marks the pixels of `pts` in a `rw x rh` component with geodesic distance `d(i)` (index in
    /// `pts`); the rest unreached.
    fn component(rw: usize, rh: usize, pts: &[(usize, usize)]) -> (Vec<u32>, Vec<u32>) {
        let mut dist = vec![u32::MAX; rw * rh];
        let mut px = Vec::new();
        for (i, &(x, y)) in pts.iter().enumerate() {
            let li = y * rw + x;
            if dist[li] == u32::MAX {
                px.push(li as u32);
            }
            dist[li] = (i as u32 + 1) * ORTHO;
        }
        (px, dist)
    }

    /// A wire with a small loop 40 px behind its end (a knot of the shaft): the band tests see two
    /// strands there, but behind a clean strand that ends sharply in the one end found, so the end
    /// stays confident.
    #[test]
    fn a_loop_far_behind_a_clean_end_does_not_lower_it() {
        let (w, h) = (120usize, 60usize);
        let mut px = vec![200u8; w * h];
        let mut dark = |x: f64, y: f64| darken(&mut px, w, h, x, y);
        for i in 2..50 {
            dark(i as f64, 40.0);
        }
        for k in 0..=300 {
            let a = std::f64::consts::FRAC_PI_2 - k as f64 / 300.0 * std::f64::consts::TAU;
            dark(50.0 + 6.0 * a.cos(), 34.0 + 6.0 * a.sin());
        }
        for i in 50..92 {
            dark(i as f64, 40.0);
        }
        let det = detect_full(&px, w, h, [2.5, 40.5]);
        let tip = det.tip.expect("a wire").tip_px;
        assert!(
            (tip[0] - 93.0).abs() < 2.0 && (tip[1] - 41.0).abs() < 2.0,
            "{tip:?}"
        );
        assert!(
            det.confidence >= 0.5,
            "confidence {} folded {}",
            det.confidence,
            det.folded
        );
    }

    /// Two pieces of one component, 10 px apart along y = 5 (the relative cut removed the knot
    /// between them): joined across dark pixels, not across bright ones, and not when one piece is
    /// weaker than the wire.
    #[test]
    fn pieces_are_joined_across_a_knot_only() {
        let (rw, rh) = (40usize, 12usize);
        let run = |label: &mut Vec<u32>| -> Vec<u32> {
            let mut px = Vec::new();
            for x in (2..12).chain(22..36) {
                let li = 5 * rw + x;
                label[li] = 1;
                px.push(li as u32);
            }
            px
        };
        let resp = |weak: bool| -> Vec<u8> {
            (0..rw * rh)
                .map(|i| if weak && i % rw >= 22 { 40 } else { 120 })
                .collect()
        };
        for (gap_gray, weak, joined) in
            [(30u8, false, true), (180, false, false), (30, true, false)]
        {
            let mut label = vec![0u32; rw * rh];
            let px = run(&mut label);
            let img: Vec<u8> = (0..rw * rh)
                .map(|i| {
                    let x = i % rw;
                    if i / rw == 5 && (12..22).contains(&x) {
                        gap_gray
                    } else if label[i] == 1 {
                        60
                    } else {
                        200
                    }
                })
                .collect();
            let raw = |li: u32| img[li as usize];
            let (mut marks, mut stack, mut merged) = (Vec::new(), Vec::new(), Vec::new());
            join_pieces(
                &px,
                &resp(weak),
                0.8 * 120.0,
                &mut label,
                1,
                rw,
                rh,
                &raw,
                &mut marks,
                &mut stack,
                &mut merged,
            );
            let bridged = (12..22).all(|x| label[5 * rw + x] == 1);
            assert_eq!(bridged, joined, "gap gray {gap_gray}, weak {weak}");
            assert_eq!(merged.len(), if joined { 10 } else { 0 });
            assert!(marks.iter().all(|&m| m == 0));
        }
    }

    /// A hairpin whose distances run along it (a shaft along y = 10 leftwards, a U of radius 2,
    /// back along y = 14): its apex looks like an end from its neighbourhood (all the wire to one
    /// side), but the wire runs on past it, farther along; the true end does not continue.
    #[test]
    fn a_hairpin_apex_continues_and_the_true_end_does_not() {
        let (rw, rh) = (50usize, 24usize);
        let mut path: Vec<(usize, usize)> = (10..=40).rev().map(|x| (x, 10)).collect();
        for k in 1..8 {
            let a = std::f64::consts::FRAC_PI_2 + k as f64 / 8.0 * std::f64::consts::PI;
            path.push((
                (10.0 + 2.0 * a.cos()).round() as usize,
                (12.0 - 2.0 * a.sin()).round() as usize,
            ));
        }
        path.extend((10..=30).map(|x| (x, 14)));
        let (_, dist) = component(rw, rh, &path);
        let labels: Vec<u32> = dist.iter().map(|&d| u32::from(d != u32::MAX)).collect();
        let apex = (12 * rw + 8) as u32;
        let end = (14 * rw + 30) as u32;
        assert!(dist[apex as usize] != u32::MAX && dist[end as usize] != u32::MAX);
        assert!(endness(apex, rw, rh, &labels, 1, &dist) >= END_THRESHOLD);
        assert!(continues(apex, rw, rh, &labels, 1, &dist));
        assert!(endness(end, rw, rh, &labels, 1, &dist) >= END_THRESHOLD);
        assert!(!continues(end, rw, rh, &labels, 1, &dist));
    }

    /// A ring of wire encloses its inside; an open arc encloses nothing; the distance from a point
    /// on the ring to the nearest enclosed pixel is about one pixel; a loop closed only by wire
    /// behind `lo` (outside the distal box) is not counted.
    #[test]
    fn enclosed_px_counts_the_inside_of_a_loop_only() {
        let (rw, rh) = (40usize, 40usize);
        let ring: Vec<(usize, usize)> = (0..400)
            .map(|k| {
                let a = k as f64 / 400.0 * std::f64::consts::TAU;
                (
                    (20.0 + 8.0 * a.cos()).round() as usize,
                    (20.0 + 8.0 * a.sin()).round() as usize,
                )
            })
            .collect();
        let (px, dist) = component(rw, rh, &ring);
        let (mut buf, mut stack) = (Vec::new(), Vec::new());
        let (n, near) = enclosed_px(&px, &dist, 0, rw, rh, [28.5, 20.5], &mut buf, &mut stack);
        // A disc of radius about 7.5 px inside the ring.
        assert!((150..=200).contains(&n), "{n}");
        assert!(near <= 1.5, "{near}");
        assert!(stack.is_empty());
        // An open arc (three quarters of the ring).
        let (px, dist) = component(rw, rh, &ring[..300]);
        let (n, near) = enclosed_px(&px, &dist, 0, rw, rh, [28.5, 20.5], &mut buf, &mut stack);
        assert_eq!(n, 0);
        assert!(near.is_infinite());
        // The whole ring is wire, but only its last quarter is distal: its box holds no hole.
        let (px, dist) = component(rw, rh, &ring);
        let lo = 300 * ORTHO;
        let (n, _) = enclosed_px(&px, &dist, lo, rw, rh, [20.5, 12.5], &mut buf, &mut stack);
        assert_eq!(n, 0);
    }

    /// A frame of a shaft along y = 40 that ends in a loop of radius `r` (centred above the
    /// shaft), whose returning strand crosses the shaft and ends `stub` px past it. Returns the
    /// frame and the true end.
    fn looped_frame(w: usize, h: usize, r: f64, stub: f64) -> (Vec<u8>, [f64; 2]) {
        let mut px = vec![200u8; w * h];
        let mut dark = |x: f64, y: f64| darken(&mut px, w, h, x, y);
        for i in 2..70 {
            dark(i as f64, 40.0);
        }
        let (cx, cy) = (70.0, 40.0 - r);
        let mut last = [70.0, 40.0];
        for k in 0..=300 {
            let a = std::f64::consts::FRAC_PI_2 - k as f64 / 300.0 * (0.9 * std::f64::consts::TAU);
            last = [cx + r * a.cos(), cy + r * a.sin()];
            dark(last[0], last[1]);
        }
        let n = (2.0 * ((40.0 - last[1]) + stub)) as usize;
        for k in 0..n {
            dark(last[0], last[1] + k as f64 * 0.5);
        }
        (px, [last[0], 40.0 + stub])
    }

    /// A tip curled back until it lies just beside its own shaft (a gap of two rows, not
    /// touching): the shaft is within the end test's radius, but far along the wire, so the end is
    /// still an end, and it is found with confidence (before the end test counted only wire pixels
    /// near along the wire, the shaft made it a middle and the frame fell under 0.5).
    #[test]
    fn a_tip_curled_back_beside_its_shaft_is_still_an_end() {
        let (w, h) = (120usize, 80usize);
        let mut px = vec![200u8; w * h];
        let mut dark = |x: f64, y: f64| darken(&mut px, w, h, x, y);
        for i in 2..70 {
            dark(i as f64, 40.0);
        }
        let r = 9.0;
        let (cx, cy) = (70.0, 40.0 - r);
        let mut end = [70.0, 40.0];
        for k in 0..=300 {
            let a = std::f64::consts::FRAC_PI_2 - k as f64 / 300.0 * (0.85 * std::f64::consts::TAU);
            end = [cx + r * a.cos(), cy + r * a.sin()];
            dark(end[0], end[1]);
        }
        assert!(
            (36.0..37.0).contains(&end[1]),
            "the end lies 3-4 px above the shaft: {end:?}"
        );
        let det = detect_full(&px, w, h, [2.5, 40.5]);
        let tip = det.tip.expect("a wire").tip_px;
        // The 2 x 2 stamp covers pixels floor(x) and floor(x) + 1: its centre lies up to a pixel
        // right of and below the curve's point.
        let c = [end[0] + 1.0, end[1] + 1.0];
        assert!(
            (tip[0] - c[0]).hypot(tip[1] - c[1]) < 2.0,
            "{tip:?} {end:?}"
        );
        assert!(
            det.confidence >= 0.5,
            "confidence {} {det:?}",
            det.confidence
        );
    }

    /// A loop whose returning strand crosses the shaft and ends just past it: the end found lies
    /// on the loop, off the true end, and the fold tests (the hole test: the distal wire encloses
    /// background that reaches the tip found; or the band tests) tell; the frame is not confident.
    /// With a longer stub past the crossing the end found is the stub's, away from the hole, and
    /// stays confident.
    #[test]
    fn a_tip_found_on_a_loop_is_not_confident_but_a_stub_past_it_is() {
        let (w, h) = (120usize, 80usize);
        let (px, end) = looped_frame(w, h, 9.0, 4.0);
        let det = detect_full(&px, w, h, [2.5, 40.5]);
        let tip = det.tip.expect("a wire").tip_px;
        assert!(
            (tip[0] - end[0]).hypot(tip[1] - end[1]) > 4.0,
            "the end found is off the true end: {tip:?} {end:?}"
        );
        // The fold tests lower it: the hole test (enclosed background at the tip found) or, where
        // the end found is elsewhere on the loop, the band tests (which skip the hole test).
        assert!(
            det.folded && (det.hole_tip_px <= HOLE_TIP_PX || det.hole_px == 0),
            "{:?} {} {}",
            det.tip,
            det.hole_px,
            det.hole_tip_px
        );
        assert!(det.confidence < 0.5, "confidence {}", det.confidence);
        let (px, end) = looped_frame(w, h, 9.0, 8.0);
        let det = detect_full(&px, w, h, [2.5, 40.5]);
        let tip = det.tip.expect("a wire").tip_px;
        assert!(
            (tip[0] - end[0]).hypot(tip[1] - end[1]) < 3.0,
            "{tip:?} {end:?}"
        );
        assert!(det.hole_px > 0 && det.hole_tip_px > HOLE_TIP_PX);
        assert!(det.confidence >= 0.5, "confidence {}", det.confidence);
    }
}
