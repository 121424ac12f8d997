//! A learned check of the tip found: a small convolutional network looks at the frame around the
//! tip, in the tip's own frame (the tip direction pointing right), and scores whether the tip is
//! there.

use crate::frame::GrayFrame;

/// Crop side, px (the crop is `CROP x CROP`).
pub const CROP: usize = 32;
/// Columns of the crop ahead of the tip; the rest lie behind it, along the shaft.
pub const CROP_AHEAD: usize = 8;

/// Samples the `CROP x CROP` patch around `tip_px` in the tip's frame into `out` (row-major, rows
/// across the wire, columns along it: column `CROP - CROP_AHEAD` is the tip, larger columns lie
/// ahead of it), bilinearly, one pixel per sample, normalised to zero mean and unit spread (a flat
/// patch stays zero). Samples outside the frame take the nearest edge pixel's value.
pub fn tip_crop(frame: &GrayFrame<'_>, tip_px: [f64; 2], dir_px: [f64; 2], out: &mut [f32]) {
    let (w, h) = (frame.width(), frame.height());
    let px = frame.pixels();
    let norm = (dir_px[0] * dir_px[0] + dir_px[1] * dir_px[1]).sqrt();
    let (ux, uy) = if norm > 1e-9 {
        (dir_px[0] / norm, dir_px[1] / norm)
    } else {
        (1.0, 0.0)
    };
    // Across the wire: the direction turned a quarter clockwise in image coordinates (y down).
    let (vx, vy) = (-uy, ux);
    let at = |x: f64, y: f64| -> f64 {
        // Pixel centres sit at i + 0.5.
        let fx = (x - 0.5).clamp(0.0, (w.max(1) - 1) as f64);
        let fy = (y - 0.5).clamp(0.0, (h.max(1) - 1) as f64);
        let (x0, y0) = (fx.floor() as usize, fy.floor() as usize);
        let (x1, y1) = (
            (x0 + 1).min(w.saturating_sub(1)),
            (y0 + 1).min(h.saturating_sub(1)),
        );
        let (ax, ay) = (fx - x0 as f64, fy - y0 as f64);
        let g = |xx: usize, yy: usize| px.get(yy * w + xx).copied().unwrap_or(0) as f64;
        (g(x0, y0) * (1.0 - ax) + g(x1, y0) * ax) * (1.0 - ay)
            + (g(x0, y1) * (1.0 - ax) + g(x1, y1) * ax) * ay
    };
    let tip_col = (CROP - CROP_AHEAD) as f64;
    let half = CROP as f64 / 2.0;
    let mut sum = 0.0;
    let mut sum2 = 0.0;
    for (k, o) in out.iter_mut().take(CROP * CROP).enumerate() {
        let (r, c) = ((k / CROP) as f64, (k % CROP) as f64);
        let along = c - tip_col;
        let across = r - half + 0.5;
        let v = at(
            tip_px[0] + along * ux + across * vx,
            tip_px[1] + along * uy + across * vy,
        );
        *o = v as f32;
        sum += v;
        sum2 += v * v;
    }
    let n = (CROP * CROP) as f64;
    let mean = sum / n;
    let sd = (sum2 / n - mean * mean).max(0.0).sqrt();
    let scale = if sd > 1e-6 { 1.0 / sd } else { 0.0 };
    for o in out.iter_mut().take(CROP * CROP) {
        *o = ((*o as f64 - mean) * scale) as f32;
    }
}

/// The verifier's weights that ship with the crate (`docs/perception.md`, "The learned tip check";
/// trained by `python -m vlpr_bridge.tip_verifier`).
pub const SHIPPED: &[u8] = include_bytes!("../models/tip_verifier.safetensors");

/// One 3x3 convolution (padding 1), followed by ReLU and 2x2 max pooling.
#[derive(Debug, Clone)]
struct Conv {
    /// `[c_out][c_in][3][3]`, row-major.
    w: Vec<f32>,
    b: Vec<f32>,
    c_in: usize,
    c_out: usize,
}

/// A fully connected layer, `[n_out][n_in]`.
#[derive(Debug, Clone)]
struct Dense {
    w: Vec<f32>,
    b: Vec<f32>,
    n_in: usize,
    n_out: usize,
}

/// A small convolutional network scoring whether the tip found is wrong (more than 2 mm from the
/// wire's end): three 3x3 convolutions with ReLU and 2x2 max pooling on the [`tip_crop`] patch,
/// then two dense layers and a logistic output.
#[derive(Debug, Clone)]
pub struct TipVerifier {
    convs: Vec<Conv>,
    dense: Vec<Dense>,
    /// Scratch: two activation buffers (no allocation per frame).
    buf: [Vec<f32>; 2],
    /// Scratch: one channel of a convolution before pooling.
    full: Vec<f32>,
    crop: Vec<f32>,
}

/// Why verifier weights were refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum VerifierError {
    /// Not a safetensors file.
    #[error("tip verifier weights: not a safetensors file: {0}")]
    Format(String),
    /// A tensor is missing, of the wrong type or shape, or not finite.
    #[error("tip verifier weights: tensor {name:?}: {message}")]
    Tensor {
        /// The tensor's name.
        name: String,
        /// What is wrong with it.
        message: String,
    },
}

fn tensor(
    st: &safetensors::SafeTensors<'_>,
    name: &str,
    shape: &[usize],
) -> Result<Vec<f32>, VerifierError> {
    let bad = |message: String| VerifierError::Tensor {
        name: name.into(),
        message,
    };
    let t = st.tensor(name).map_err(|e| bad(e.to_string()))?;
    if t.dtype() != safetensors::Dtype::F32 {
        return Err(bad(format!("dtype {:?}, expected F32", t.dtype())));
    }
    if t.shape() != shape {
        return Err(bad(format!("shape {:?}, expected {shape:?}", t.shape())));
    }
    let v: Vec<f32> = t
        .data()
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes(<[u8; 4]>::try_from(c).unwrap_or([0; 4])))
        .collect();
    if !v.iter().all(|x| x.is_finite()) {
        return Err(bad("contains NaN or infinity".into()));
    }
    Ok(v)
}

impl TipVerifier {
    /// The verifier shipped with the crate.
    pub fn shipped() -> Result<Self, VerifierError> {
        Self::from_safetensors(SHIPPED)
    }

    /// Loads weights saved from the torch module (`f.0`, `f.3`, `f.6` the convolutions, `h.1`,
    /// `h.3` the dense layers; any channel counts, one input channel, one output).
    pub fn from_safetensors(bytes: &[u8]) -> Result<Self, VerifierError> {
        let st = safetensors::SafeTensors::deserialize(bytes)
            .map_err(|e| VerifierError::Format(e.to_string()))?;
        let dims = |name: &str| -> Result<Vec<usize>, VerifierError> {
            st.tensor(name)
                .map(|t| t.shape().to_vec())
                .map_err(|e| VerifierError::Tensor {
                    name: name.into(),
                    message: e.to_string(),
                })
        };
        let mut convs = Vec::new();
        let mut c_in = 1;
        for k in [0, 3, 6] {
            let wn = format!("f.{k}.weight");
            let c_out = *dims(&wn)?.first().unwrap_or(&0);
            if c_out == 0 {
                return Err(VerifierError::Tensor {
                    name: wn,
                    message: "no output channels".into(),
                });
            }
            convs.push(Conv {
                w: tensor(&st, &wn, &[c_out, c_in, 3, 3])?,
                b: tensor(&st, &format!("f.{k}.bias"), &[c_out])?,
                c_in,
                c_out,
            });
            c_in = c_out;
        }
        let side = CROP >> convs.len();
        let mut dense = Vec::new();
        let mut n_in = c_in * side * side;
        for (i, k) in [1, 3].into_iter().enumerate() {
            let wn = format!("h.{k}.weight");
            let n_out = if i == 1 {
                1
            } else {
                *dims(&wn)?.first().unwrap_or(&0)
            };
            dense.push(Dense {
                w: tensor(&st, &wn, &[n_out, n_in])?,
                b: tensor(&st, &format!("h.{k}.bias"), &[n_out])?,
                n_in,
                n_out,
            });
            n_in = n_out;
        }
        let width = (convs.iter().map(|c| c.c_out).max().unwrap_or(1) * CROP * CROP)
            .max(dense.iter().map(|d| d.n_out).max().unwrap_or(1));
        Ok(Self {
            convs,
            dense,
            buf: [vec![0.0; width], vec![0.0; width]],
            full: vec![0.0; CROP * CROP],
            crop: vec![0.0; CROP * CROP],
        })
    }

    /// The probability that the tip found at `tip_px` (direction `dir_px`) is wrong.
    pub fn p_wrong(&mut self, frame: &GrayFrame<'_>, tip_px: [f64; 2], dir_px: [f64; 2]) -> f64 {
        let mut crop = std::mem::take(&mut self.crop);
        tip_crop(frame, tip_px, dir_px, &mut crop);
        let p = self.p_wrong_crop(&crop);
        self.crop = crop;
        p
    }

    /// The same for a patch already sampled by [`tip_crop`] (`CROP * CROP` values; a shorter one
    /// is padded with zeros).
    // Indexing: the buffers hold the widest layer (`max c_out * CROP * CROP`), the loader checked
    // every tensor's shape against its neighbours', and `side` halves with each pooling.
    #[allow(clippy::indexing_slicing)]
    pub fn p_wrong_crop(&mut self, crop: &[f32]) -> f64 {
        let [a, b] = &mut self.buf;
        let n = (CROP * CROP).min(crop.len());
        a.iter_mut().for_each(|v| *v = 0.0);
        a[..n].copy_from_slice(&crop[..n]);
        let mut side = CROP;
        for conv in &self.convs {
            conv_relu_pool(conv, a, b, &mut self.full, side);
            std::mem::swap(a, b);
            side /= 2;
        }
        let last = self.dense.len();
        for (i, d) in self.dense.iter().enumerate() {
            for (o, bo) in b[..d.n_out].iter_mut().enumerate() {
                let row = &d.w[o * d.n_in..(o + 1) * d.n_in];
                let s: f32 = row
                    .iter()
                    .zip(&a[..d.n_in])
                    .map(|(w, v)| w * v)
                    .sum::<f32>()
                    + d.b[o];
                *bo = if i + 1 < last { s.max(0.0) } else { s };
            }
            std::mem::swap(a, b);
        }
        let logit = f64::from(a[0]);
        1.0 / (1.0 + (-logit).exp())
    }
}

/// `out` = maxpool2(relu(conv3x3(inp))) for an `side x side` input of `conv.c_in` channels.
// Indexing: `inp` holds `c_in * side * side` values and `out` `c_out * (side / 2)^2` (the caller's
// buffers), the weights `c_out * c_in * 9`; rows and columns are bounds-checked against `side`.
#[allow(clippy::indexing_slicing)]
fn conv_relu_pool(conv: &Conv, inp: &[f32], out: &mut [f32], full: &mut [f32], side: usize) {
    let half = side / 2;
    let full = &mut full[..side * side];
    for o in 0..conv.c_out {
        full.iter_mut().for_each(|v| *v = conv.b[o]);
        for c in 0..conv.c_in {
            let w = &conv.w[(o * conv.c_in + c) * 9..(o * conv.c_in + c) * 9 + 9];
            let src = &inp[c * side * side..(c + 1) * side * side];
            for y in 0..side {
                for ky in 0..3 {
                    let yy = y as isize + ky as isize - 1;
                    if yy < 0 || yy >= side as isize {
                        continue;
                    }
                    let srow = &src[yy as usize * side..yy as usize * side + side];
                    let drow = &mut full[y * side..y * side + side];
                    let (w0, w1, w2) = (w[ky * 3], w[ky * 3 + 1], w[ky * 3 + 2]);
                    for x in 0..side {
                        let mut s = w1 * srow[x];
                        if x > 0 {
                            s += w0 * srow[x - 1];
                        }
                        if x + 1 < side {
                            s += w2 * srow[x + 1];
                        }
                        drow[x] += s;
                    }
                }
            }
        }
        let dst = &mut out[o * half * half..(o + 1) * half * half];
        for y in 0..half {
            for x in 0..half {
                let m = full[2 * y * side + 2 * x]
                    .max(full[2 * y * side + 2 * x + 1])
                    .max(full[(2 * y + 1) * side + 2 * x])
                    .max(full[(2 * y + 1) * side + 2 * x + 1]);
                dst[y * half + x] = m.max(0.0);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The shipped file's `check.input` and the score torch gave it (written by the trainer).
    fn check_vector() -> (Vec<f32>, f32) {
        let st = safetensors::SafeTensors::deserialize(SHIPPED).unwrap();
        let f = |n: &str| -> Vec<f32> {
            st.tensor(n)
                .unwrap()
                .data()
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
                .collect()
        };
        (f("check.input"), f("check.p_wrong")[0])
    }

    #[test]
    fn the_shipped_verifier_scores_its_check_crop_as_torch_did() {
        let mut v = TipVerifier::shipped().unwrap();
        let (x, want) = check_vector();
        assert_eq!(x.len(), CROP * CROP);
        let got = v.p_wrong_crop(&x);
        assert!(
            (got - f64::from(want)).abs() < 1e-4,
            "{got} vs torch {want}"
        );
    }

    #[test]
    fn bad_weights_are_refused_with_the_tensor_named() {
        assert!(matches!(
            TipVerifier::from_safetensors(&SHIPPED[..SHIPPED.len() / 2]),
            Err(VerifierError::Format(_))
        ));
        // A NaN in a convolution's weights.
        let st = safetensors::SafeTensors::deserialize(SHIPPED).unwrap();
        let mut tensors: Vec<(String, Vec<usize>, Vec<u8>)> = st
            .tensors()
            .into_iter()
            .map(|(n, t)| (n, t.shape().to_vec(), t.data().to_vec()))
            .collect();
        let (_, _, data) = tensors.iter_mut().find(|t| t.0 == "f.3.weight").unwrap();
        data[..4].copy_from_slice(&f32::NAN.to_le_bytes());
        let views: Vec<(String, safetensors::tensor::TensorView<'_>)> = tensors
            .iter()
            .map(|(n, s, d)| {
                (
                    n.clone(),
                    safetensors::tensor::TensorView::new(safetensors::Dtype::F32, s.clone(), d)
                        .unwrap(),
                )
            })
            .collect();
        let bytes = safetensors::serialize(views, None).unwrap();
        match TipVerifier::from_safetensors(&bytes) {
            Err(VerifierError::Tensor { name, message }) => {
                assert_eq!(name, "f.3.weight");
                assert!(message.contains("NaN"), "{message}");
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn the_crop_puts_the_tip_at_its_column_with_the_shaft_behind() {
        // A dark horizontal wire from x = 10 to the tip at x = 40 (pointing right), on a bright field.
        let (w, h) = (64usize, 64usize);
        let mut px = vec![200u8; w * h];
        for x in 10..40 {
            for y in 31..33 {
                px[y * w + x] = 60;
            }
        }
        let frame = GrayFrame::new(w, h, &px).unwrap();
        let mut crop = vec![0f32; CROP * CROP];
        tip_crop(&frame, [40.0, 32.0], [1.0, 0.0], &mut crop);
        let at = |r: usize, c: usize| crop[r * CROP + c];
        let tip_col = CROP - CROP_AHEAD;
        // On the wire's row: dark behind the tip, bright ahead of it.
        let mid = CROP / 2;
        assert!(at(mid, tip_col - 6) < -1.0 && at(mid, tip_col + 4) > 0.0);
        // Off the wire: bright.
        assert!(at(2, tip_col - 6) > 0.0);
        // The same wire pointing left, seen with its direction: the same crop.
        let mut flipped = vec![200u8; w * h];
        for x in 24..54 {
            for y in 31..33 {
                flipped[y * w + x] = 60;
            }
        }
        let f2 = GrayFrame::new(w, h, &flipped).unwrap();
        let mut crop2 = vec![0f32; CROP * CROP];
        tip_crop(&f2, [24.0, 32.0], [-1.0, 0.0], &mut crop2);
        let diff: f32 = crop
            .iter()
            .zip(&crop2)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f32::max);
        assert!(diff < 1e-3, "{diff}");
    }
}
