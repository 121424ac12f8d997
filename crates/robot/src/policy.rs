//! The policy runtime: the exported actor MLP (`vlpr_bridge.policy_io`, safetensors) evaluated in
//! Rust, deterministically (the mean action, squashed as the file says).
//!
//! File format (format `vlpr-policy`, `format_version` 1): tensors `layers.{k}.weight` [out, in] and
//! `layers.{k}.bias` [out], f32, k = 0..num_layers-1; hidden layers `act(W x + b)` with
//! `activation` ∈ {relu, tanh}, the last one `out(W x + b)` with `output` ∈ {tanh, clip}. The
//! metadata's `layout_version`, `obs_dim` and `obs_names` must equal this build's feature layout
//! ([`vlpr_sim::features`]), `action_dim` must be 2; anything else is a typed [`PolicyError`].

use safetensors::{Dtype, SafeTensors};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use vlpr_sim::features::{LAYOUT_VERSION, OBS_DIM, OBS_NAMES};

/// Format name in the metadata.
pub const FORMAT: &str = "vlpr-policy";
/// Supported format version.
pub const FORMAT_VERSION: u32 = 1;

/// Why a policy could not be loaded or run.
#[derive(Debug, thiserror::Error)]
pub enum PolicyError {
    /// The file could not be read.
    #[error("policy {path}: {source}")]
    Io {
        /// Path.
        path: PathBuf,
        /// Cause.
        source: std::io::Error,
    },
    /// Not a safetensors file.
    #[error("policy {path}: not a safetensors file: {message}")]
    Format {
        /// Path.
        path: PathBuf,
        /// Cause.
        message: String,
    },
    /// A metadata key is missing or has the wrong value.
    #[error("policy {path}: metadata {key}: {message}")]
    Metadata {
        /// Path.
        path: PathBuf,
        /// Key.
        key: &'static str,
        /// What is wrong.
        message: String,
    },
    /// The observation layout differs from this build's.
    #[error("policy {path}: observation layout {got} does not match this build's ({expected})")]
    Layout {
        /// Path.
        path: PathBuf,
        /// The file's layout.
        got: String,
        /// This build's.
        expected: String,
    },
    /// A tensor is missing, of the wrong dtype or shape.
    #[error("policy {path}: tensor {name}: {message}")]
    Tensor {
        /// Path.
        path: PathBuf,
        /// Tensor name.
        name: String,
        /// What is wrong.
        message: String,
    },
    /// An input has the wrong length or is not finite.
    #[error("policy input: {0}")]
    Input(String),
}

/// Hidden-layer activation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Activation {
    /// max(0, x).
    Relu,
    /// tanh(x).
    Tanh,
}

/// Output squashing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OutputMap {
    /// tanh(x).
    Tanh,
    /// clamp(x, -1, 1).
    Clip,
}

#[derive(Debug, Clone)]
struct Layer {
    w: Vec<f32>, // [out, in], row-major
    b: Vec<f32>,
    n_in: usize,
    n_out: usize,
}

/// A loaded policy.
#[derive(Debug, Clone)]
pub struct Policy {
    layers: Vec<Layer>,
    activation: Activation,
    output: OutputMap,
    /// Action scale: insertion at |a0| = 1, mm.
    pub max_translate_mm: f64,
    /// Action scale: rotation at |a1| = 1, degrees.
    pub max_rotate_deg: f64,
    /// All metadata strings.
    pub metadata: HashMap<String, String>,
    scratch: [Vec<f32>; 2],
}

impl Policy {
    /// Loads and validates an exported policy.
    pub fn load(path: impl AsRef<Path>) -> Result<Self, PolicyError> {
        let path = path.as_ref();
        let bytes = std::fs::read(path).map_err(|source| PolicyError::Io {
            path: path.into(),
            source,
        })?;
        Self::from_bytes(&bytes, path)
    }

    /// Loads from the bytes of a file (`path` names it in errors).
    pub fn from_bytes(bytes: &[u8], path: &Path) -> Result<Self, PolicyError> {
        let p = || path.to_path_buf();
        let (_, meta) = SafeTensors::read_metadata(bytes).map_err(|e| PolicyError::Format {
            path: p(),
            message: e.to_string(),
        })?;
        let md: HashMap<String, String> = meta.metadata().clone().unwrap_or_default();
        let get = |key: &'static str| {
            md.get(key).cloned().ok_or_else(|| PolicyError::Metadata {
                path: p(),
                key,
                message: "missing".into(),
            })
        };
        let format = get("format")?;
        if format != FORMAT {
            return Err(PolicyError::Metadata {
                path: p(),
                key: "format",
                message: format!("{format:?}, expected {FORMAT:?}"),
            });
        }
        let fv = get("format_version")?;
        if fv != FORMAT_VERSION.to_string() {
            return Err(PolicyError::Metadata {
                path: p(),
                key: "format_version",
                message: format!("{fv}, this runtime reads {FORMAT_VERSION}"),
            });
        }
        let lv = get("layout_version")?;
        let names: Vec<String> =
            serde_json::from_str(&get("obs_names")?).map_err(|e| PolicyError::Metadata {
                path: p(),
                key: "obs_names",
                message: e.to_string(),
            })?;
        let obs_dim = get("obs_dim")?;
        if lv != LAYOUT_VERSION.to_string()
            || obs_dim != OBS_DIM.to_string()
            || names
                .iter()
                .map(String::as_str)
                .ne(OBS_NAMES.iter().copied())
        {
            return Err(PolicyError::Layout {
                path: p(),
                got: format!("v{lv}, {obs_dim} entries"),
                expected: format!("v{LAYOUT_VERSION}, {OBS_DIM} entries"),
            });
        }
        let ad = get("action_dim")?;
        if ad != "2" {
            return Err(PolicyError::Metadata {
                path: p(),
                key: "action_dim",
                message: format!("{ad}, expected 2"),
            });
        }
        let activation = match get("activation")?.as_str() {
            "relu" => Activation::Relu,
            "tanh" => Activation::Tanh,
            other => {
                return Err(PolicyError::Metadata {
                    path: p(),
                    key: "activation",
                    message: format!("{other:?} (expected relu or tanh)"),
                });
            }
        };
        let output = match get("output")?.as_str() {
            "tanh" => OutputMap::Tanh,
            "clip" => OutputMap::Clip,
            other => {
                return Err(PolicyError::Metadata {
                    path: p(),
                    key: "output",
                    message: format!("{other:?} (expected tanh or clip)"),
                });
            }
        };
        let scale: serde_json::Value =
            serde_json::from_str(&get("action_scale")?).map_err(|e| PolicyError::Metadata {
                path: p(),
                key: "action_scale",
                message: e.to_string(),
            })?;
        let scale_of = |k: &str| {
            scale
                .get(k)
                .and_then(serde_json::Value::as_f64)
                .filter(|v| v.is_finite() && *v > 0.0)
                .ok_or_else(|| PolicyError::Metadata {
                    path: p(),
                    key: "action_scale",
                    message: format!("{k} missing or not a positive number"),
                })
        };
        let max_translate_mm = scale_of("max_translate_mm")?;
        let max_rotate_deg = scale_of("max_rotate_deg")?;
        let n_layers: usize =
            get("num_layers")?
                .parse()
                .map_err(|e: std::num::ParseIntError| PolicyError::Metadata {
                    path: p(),
                    key: "num_layers",
                    message: e.to_string(),
                })?;
        if n_layers == 0 || n_layers > 16 {
            return Err(PolicyError::Metadata {
                path: p(),
                key: "num_layers",
                message: format!("{n_layers} (expected 1..=16)"),
            });
        }
        let st = SafeTensors::deserialize(bytes).map_err(|e| PolicyError::Format {
            path: p(),
            message: e.to_string(),
        })?;
        let mut layers = Vec::with_capacity(n_layers);
        let mut n_prev = OBS_DIM;
        for k in 0..n_layers {
            let wname = format!("layers.{k}.weight");
            let bname = format!("layers.{k}.bias");
            let (w, wshape) = read_f32(&st, &wname, path)?;
            let (b, bshape) = read_f32(&st, &bname, path)?;
            if wshape.len() != 2 || wshape[1] != n_prev {
                return Err(PolicyError::Tensor {
                    path: p(),
                    name: wname,
                    message: format!("shape {wshape:?}, expected [_, {n_prev}]"),
                });
            }
            let n_out = wshape[0];
            if bshape != [n_out] {
                return Err(PolicyError::Tensor {
                    path: p(),
                    name: bname,
                    message: format!("shape {bshape:?}, expected [{n_out}]"),
                });
            }
            if !w.iter().chain(&b).all(|v| v.is_finite()) {
                return Err(PolicyError::Tensor {
                    path: p(),
                    name: wname,
                    message: "contains NaN or infinity".into(),
                });
            }
            layers.push(Layer {
                w,
                b,
                n_in: n_prev,
                n_out,
            });
            n_prev = n_out;
        }
        if n_prev != 2 {
            return Err(PolicyError::Tensor {
                path: p(),
                name: format!("layers.{}.weight", n_layers - 1),
                message: format!("maps to {n_prev} outputs, expected 2"),
            });
        }
        let width = layers.iter().map(|l| l.n_out).max().unwrap_or(2);
        Ok(Self {
            layers,
            activation,
            output,
            max_translate_mm,
            max_rotate_deg,
            metadata: md,
            scratch: [vec![0.0; width], vec![0.0; width]],
        })
    }

    /// The deterministic action a ∈ [-1, 1]² for one observation of [`OBS_DIM`] floats.
    /// Allocation-free.
    pub fn act(&mut self, obs: &[f32]) -> Result<[f32; 2], PolicyError> {
        if obs.len() != OBS_DIM {
            return Err(PolicyError::Input(format!(
                "observation has {} floats, expected {OBS_DIM}",
                obs.len()
            )));
        }
        if let Some(i) = obs.iter().position(|v| !v.is_finite()) {
            return Err(PolicyError::Input(format!(
                "observation entry {i} ({}) is not finite",
                OBS_NAMES[i]
            )));
        }
        let [s0, s1] = &mut self.scratch;
        let n = self.layers.len();
        let mut cur: &mut Vec<f32> = s0;
        let mut nxt: &mut Vec<f32> = s1;
        cur[..OBS_DIM].copy_from_slice(obs);
        for (k, l) in self.layers.iter().enumerate() {
            let x = &cur[..l.n_in];
            for (o, (row, b)) in nxt[..l.n_out]
                .iter_mut()
                .zip(l.w.chunks_exact(l.n_in).zip(&l.b))
            {
                *o = dot(row, x) + b;
            }
            let y = &mut nxt[..l.n_out];
            if k + 1 < n {
                match self.activation {
                    Activation::Relu => y.iter_mut().for_each(|v| *v = v.max(0.0)),
                    Activation::Tanh => y.iter_mut().for_each(|v| *v = v.tanh()),
                }
            } else {
                match self.output {
                    OutputMap::Tanh => y.iter_mut().for_each(|v| *v = v.tanh()),
                    OutputMap::Clip => y.iter_mut().for_each(|v| *v = v.clamp(-1.0, 1.0)),
                }
            }
            std::mem::swap(&mut cur, &mut nxt);
        }
        let a = [cur[0], cur[1]];
        if !a.iter().all(|v| v.is_finite()) {
            return Err(PolicyError::Input("policy output is not finite".into()));
        }
        Ok(a)
    }

    /// Actions for `n` observations, row-major [n, OBS_DIM] → [n, 2].
    pub fn act_batch(&mut self, obs: &[f32]) -> Result<Vec<f32>, PolicyError> {
        if !obs.len().is_multiple_of(OBS_DIM) {
            return Err(PolicyError::Input(format!(
                "{} floats is not a multiple of {OBS_DIM}",
                obs.len()
            )));
        }
        let mut out = Vec::with_capacity(obs.len() / OBS_DIM * 2);
        for row in obs.chunks_exact(OBS_DIM) {
            out.extend_from_slice(&self.act(row)?);
        }
        Ok(out)
    }
}

/// f32 dot product with four partial sums (vectorises; the order differs from torch's BLAS by
/// rounding only, ~1e-7 relative).
#[inline]
fn dot(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0f32; 8];
    let ca = a.chunks_exact(8);
    let cb = b.chunks_exact(8);
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for i in 0..8 {
            acc[i] += x[i] * y[i];
        }
    }
    let mut s = acc.iter().sum::<f32>();
    for (x, y) in ra.iter().zip(rb) {
        s += x * y;
    }
    s
}

fn read_f32(
    st: &SafeTensors<'_>,
    name: &str,
    path: &Path,
) -> Result<(Vec<f32>, Vec<usize>), PolicyError> {
    let t = st.tensor(name).map_err(|e| PolicyError::Tensor {
        path: path.into(),
        name: name.into(),
        message: e.to_string(),
    })?;
    if t.dtype() != Dtype::F32 {
        return Err(PolicyError::Tensor {
            path: path.into(),
            name: name.into(),
            message: format!("dtype {:?}, expected F32", t.dtype()),
        });
    }
    let v = t
        .data()
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    Ok((v, t.shape().to_vec()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shipped() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../policies/sac-oracle-mixed/policy.safetensors")
    }

    #[test]
    fn loads_the_shipped_policy_and_acts_in_range() {
        let mut p = Policy::load(shipped()).unwrap();
        assert_eq!(p.max_translate_mm, 3.0);
        let a = p.act(&[0.1; OBS_DIM]).unwrap();
        assert!(a.iter().all(|v| v.abs() <= 1.0));
        assert!(p.act(&[0.0; 3]).is_err());
        let mut bad = [0.0; OBS_DIM];
        bad[5] = f32::NAN;
        assert!(matches!(p.act(&bad), Err(PolicyError::Input(_))));
    }

    #[test]
    fn refuses_a_wrong_layout_version_and_a_wrong_shape() {
        let bytes = std::fs::read(shipped()).unwrap();
        let st = SafeTensors::deserialize(&bytes).unwrap();
        let (_, meta) = SafeTensors::read_metadata(&bytes).unwrap();
        let md = meta.metadata().clone().unwrap();
        let tensors: Vec<(String, safetensors::tensor::TensorView<'_>)> =
            st.tensors().into_iter().collect();
        let write =
            |md: HashMap<String, String>,
             tensors: Vec<(String, safetensors::tensor::TensorView<'_>)>| {
                safetensors::serialize(tensors, Some(md)).unwrap()
            };
        let mut m1 = md.clone();
        m1.insert("layout_version".into(), "999".into());
        let b1 = write(m1, tensors.clone());
        assert!(matches!(
            Policy::from_bytes(&b1, Path::new("x")),
            Err(PolicyError::Layout { .. })
        ));
        // Drop the last layer: the output is then not 2-dimensional.
        let n: usize = md["num_layers"].parse().unwrap();
        let mut m2 = md.clone();
        m2.insert("num_layers".into(), (n - 1).to_string());
        let b2 = write(m2, tensors.clone());
        assert!(matches!(
            Policy::from_bytes(&b2, Path::new("x")),
            Err(PolicyError::Tensor { .. })
        ));
        let mut m3 = md.clone();
        m3.insert("format".into(), "other".into());
        assert!(matches!(
            Policy::from_bytes(&write(m3, tensors), Path::new("x")),
            Err(PolicyError::Metadata { .. })
        ));
        assert!(matches!(
            Policy::from_bytes(b"garbage", Path::new("x")),
            Err(PolicyError::Format { .. })
        ));
    }
}
