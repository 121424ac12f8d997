//! The policy runtime: the exported actor MLP (`vlpr_bridge.policy_io`, safetensors) evaluated in
//! Rust, deterministically (the mean action, squashed as the file says).
//!
//! File format (format `vlpr-policy`, `format_version` 1): tensors `layers.{k}.weight` [out, in] and
//! `layers.{k}.bias` [out], f32, k = 0..num_layers-1; hidden layers `act(W x + b)` with
//! `activation` ∈ {relu, tanh}, the last one `out(W x + b)` with `output` ∈ {tanh, clip}. The
//! metadata's `layout` names the observation mode the policy was trained on (`route` | `local`;
//! files written before it existed are `route`); its `layout_version`, `obs_dim` and `obs_names`
//! must equal this build's layout of that mode ([`vlpr_sim::layout`]), `action_dim` must be 2;
//! anything else is a typed [`PolicyError`]. [`Policy::obs_mode`] tells the daemon which
//! observation to compute.

use safetensors::{Dtype, SafeTensors};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use vlpr_sim::features::ObsMode;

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
    mode: ObsMode,
    names: Vec<&'static str>,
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
        let mode: ObsMode = match md.get("layout") {
            None => ObsMode::Route,
            Some(l) => l.parse().map_err(|e: vlpr_sim::features::UnknownObsMode| {
                PolicyError::Metadata {
                    path: p(),
                    key: "layout",
                    message: e.to_string(),
                }
            })?,
        };
        let (want_version, want_dim, want_names) =
            (mode.layout_version(), mode.dim(), mode.names());
        let lv = get("layout_version")?;
        let names: Vec<String> =
            serde_json::from_str(&get("obs_names")?).map_err(|e| PolicyError::Metadata {
                path: p(),
                key: "obs_names",
                message: e.to_string(),
            })?;
        let obs_dim = get("obs_dim")?;
        if lv != want_version
            || obs_dim != want_dim.to_string()
            || names
                .iter()
                .map(String::as_str)
                .ne(want_names.iter().copied())
        {
            return Err(PolicyError::Layout {
                path: p(),
                got: format!("{mode} layout {lv}, {obs_dim} entries"),
                expected: format!("{mode} layout {want_version}, {want_dim} entries"),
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
        let mut n_prev = want_dim;
        for k in 0..n_layers {
            let wname = format!("layers.{k}.weight");
            let bname = format!("layers.{k}.bias");
            let (w, wshape) = read_f32(&st, &wname, path)?;
            let (b, bshape) = read_f32(&st, &bname, path)?;
            let n_out = match *wshape.as_slice() {
                [n_out, n_in] if n_in == n_prev => n_out,
                _ => {
                    return Err(PolicyError::Tensor {
                        path: p(),
                        name: wname,
                        message: format!("shape {wshape:?}, expected [_, {n_prev}]"),
                    });
                }
            };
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
            mode,
            names: want_names,
            scratch: [
                vec![0.0; width.max(want_dim)],
                vec![0.0; width.max(want_dim)],
            ],
        })
    }

    /// The observation mode (layout) the policy was trained on and takes.
    pub fn obs_mode(&self) -> ObsMode {
        self.mode
    }

    /// Length of the observation the policy takes.
    pub fn obs_dim(&self) -> usize {
        self.names.len()
    }

    /// The deterministic action a ∈ [-1, 1]² for one observation of [`Policy::obs_dim`] floats
    /// (the layout of [`Policy::obs_mode`]). Allocation-free.
    pub fn act(&mut self, obs: &[f32]) -> Result<[f32; 2], PolicyError> {
        let dim = self.obs_dim();
        if obs.len() != dim {
            return Err(PolicyError::Input(format!(
                "observation has {} floats, the {} policy takes {dim}",
                obs.len(),
                self.mode
            )));
        }
        if let Some(i) = obs.iter().position(|v| !v.is_finite()) {
            return Err(PolicyError::Input(format!(
                "observation entry {i} ({}) is not finite",
                self.names.get(i).copied().unwrap_or("?")
            )));
        }
        let [s0, s1] = &mut self.scratch;
        let n = self.layers.len();
        let mut cur: &mut Vec<f32> = s0;
        let mut nxt: &mut Vec<f32> = s1;
        // The scratch buffers hold the widest layer (`load`); `obs` has `dim` floats.
        for (c, &o) in cur.iter_mut().zip(obs) {
            *c = o;
        }
        for (k, l) in self.layers.iter().enumerate() {
            let x = cur.get(..l.n_in).unwrap_or_default();
            for (o, (row, b)) in nxt
                .iter_mut()
                .take(l.n_out)
                .zip(l.w.chunks_exact(l.n_in).zip(&l.b))
            {
                *o = dot(row, x) + b;
            }
            let y = nxt.get_mut(..l.n_out).unwrap_or_default();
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
        let &[a0, a1, ..] = cur.as_slice() else {
            return Err(PolicyError::Input(
                "policy output has under 2 floats".into(),
            ));
        };
        let a = [a0, a1];
        if !a.iter().all(|v| v.is_finite()) {
            return Err(PolicyError::Input("policy output is not finite".into()));
        }
        Ok(a)
    }

    /// Actions for `n` observations, row-major [n, obs_dim] → [n, 2].
    pub fn act_batch(&mut self, obs: &[f32]) -> Result<Vec<f32>, PolicyError> {
        let dim = self.obs_dim();
        if !obs.len().is_multiple_of(dim) {
            return Err(PolicyError::Input(format!(
                "{} floats is not a multiple of {dim}",
                obs.len()
            )));
        }
        let mut out = Vec::with_capacity(obs.len() / dim * 2);
        for row in obs.chunks_exact(dim) {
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
    let (ca, ra) = a.as_chunks::<8>();
    let (cb, rb) = b.as_chunks::<8>();
    for (x, y) in ca.iter().zip(cb) {
        for ((s, xi), yi) in acc.iter_mut().zip(x).zip(y) {
            *s += xi * yi;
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
    let (words, _) = t.data().as_chunks::<4>();
    let v = words.iter().map(|&c| f32::from_le_bytes(c)).collect();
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
        assert_eq!(p.obs_mode(), ObsMode::Route);
        let a = p.act(&[0.1; vlpr_sim::features::OBS_DIM]).unwrap();
        assert!(a.iter().all(|v| v.abs() <= 1.0));
        assert!(p.act(&[0.0; 3]).is_err());
        let mut bad = [0.0; vlpr_sim::features::OBS_DIM];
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
            Policy::from_bytes(&write(m3, tensors.clone()), Path::new("x")),
            Err(PolicyError::Metadata { .. })
        ));
        assert!(matches!(
            Policy::from_bytes(b"garbage", Path::new("x")),
            Err(PolicyError::Format { .. })
        ));
        // A route policy labelled local has the route layout's version: refused.
        let mut m4 = md.clone();
        m4.insert("layout".into(), "local".into());
        assert!(matches!(
            Policy::from_bytes(&write(m4, tensors.clone()), Path::new("x")),
            Err(PolicyError::Layout { .. })
        ));
        let mut m5 = md.clone();
        m5.insert("layout".into(), "panorama".into());
        assert!(matches!(
            Policy::from_bytes(&write(m5, tensors), Path::new("x")),
            Err(PolicyError::Metadata { key: "layout", .. })
        ));
    }

    /// A one-layer policy of observation mode `mode`: a0 = tanh(obs[0]), a1 = tanh(-obs[1]).
    fn linear_policy(mode: ObsMode, md_of: impl Fn(&mut HashMap<String, String>)) -> Vec<u8> {
        let d = mode.dim();
        let mut w = vec![0f32; 2 * d];
        w[0] = 1.0;
        w[d + 1] = -1.0;
        let wb: Vec<u8> = w.iter().flat_map(|v| v.to_le_bytes()).collect();
        let bb: Vec<u8> = [0f32; 2].iter().flat_map(|v| v.to_le_bytes()).collect();
        let tw = safetensors::tensor::TensorView::new(Dtype::F32, vec![2, d], &wb).unwrap();
        let tb = safetensors::tensor::TensorView::new(Dtype::F32, vec![2], &bb).unwrap();
        let mut md: HashMap<String, String> = [
            ("format", FORMAT.to_string()),
            ("format_version", FORMAT_VERSION.to_string()),
            ("layout", mode.as_str().to_string()),
            ("layout_version", mode.layout_version()),
            ("obs_dim", d.to_string()),
            ("obs_names", serde_json::to_string(&mode.names()).unwrap()),
            ("action_dim", "2".into()),
            ("activation", "relu".into()),
            ("output", "tanh".into()),
            (
                "action_scale",
                r#"{"max_translate_mm": 3.0, "max_rotate_deg": 30.0}"#.into(),
            ),
            ("num_layers", "1".into()),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect();
        md_of(&mut md);
        safetensors::serialize(
            vec![
                ("layers.0.weight".to_string(), tw),
                ("layers.0.bias".into(), tb),
            ],
            Some(md),
        )
        .unwrap()
    }

    #[test]
    fn accepts_route_and_local_policies_each_with_its_own_layout() {
        for mode in ObsMode::ALL {
            let mut p = Policy::from_bytes(&linear_policy(mode, |_| {}), Path::new("x")).unwrap();
            assert_eq!(p.obs_mode(), mode);
            assert_eq!(p.obs_dim(), mode.dim());
            let mut obs = vec![0f32; mode.dim()];
            obs[0] = 0.5;
            obs[1] = 0.25;
            let a = p.act(&obs).unwrap();
            assert!((a[0] - 0.5f32.tanh()).abs() < 1e-6);
            assert!((a[1] + 0.25f32.tanh()).abs() < 1e-6);
            let other = ObsMode::ALL.into_iter().find(|m| *m != mode).unwrap();
            assert!(matches!(
                p.act(&vec![0f32; other.dim()]),
                Err(PolicyError::Input(_))
            ));
        }
        // A local file claiming the route layout's version (or another mode's names) is refused.
        let b = linear_policy(ObsMode::Local, |md| {
            md.insert("layout_version".into(), ObsMode::Route.layout_version());
        });
        assert!(matches!(
            Policy::from_bytes(&b, Path::new("x")),
            Err(PolicyError::Layout { .. })
        ));
        // Without a `layout` key a file is a route policy: a local-sized one is refused.
        let b = linear_policy(ObsMode::Local, |md| {
            md.remove("layout");
        });
        assert!(matches!(
            Policy::from_bytes(&b, Path::new("x")),
            Err(PolicyError::Layout { .. })
        ));
    }
}
