//! `vlpr_bridge.perception`: the Rust perception pipeline (`vlpr-perception`) for Python. Frames are
//! copied out of NumPy first, then detection and registration run with the GIL released.

use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray2, PyReadonlyArray3};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use vlpr_perception::{
    CameraModel, DetectionMode, GrayFrame, PerceptionConfig, PerceptionError, Pipeline,
    Registration, RegistrationConfig, RobotState, XrayPreprocess,
};
use vlpr_sim::render::Renderer;

use crate::anatomy::PyAnatomy;
use crate::config::PyRenderConfig;
use crate::errors::{BridgeError, detached};

fn err(e: PerceptionError) -> BridgeError {
    match e {
        PerceptionError::InvalidConfig { .. }
        | PerceptionError::InvalidCamera(_)
        | PerceptionError::TargetOutOfRange { .. }
        | PerceptionError::NoAnatomy(_) => BridgeError::Config(e.to_string()),
        _ => BridgeError::Input(e.to_string()),
    }
}

/// Perception of one anatomy seen by the renderer's camera, toward one target: detection with
/// tracking, then registration to a `TipState` and the policy observation.
#[pyclass(module = "vlpr_bridge._native", name = "Perception")]
pub struct PyPerception {
    pipeline: Pipeline,
    registration: Registration,
    size_px: usize,
    /// The camera's renderer: its projection and crop spacing cut the classifier's crop from a frame.
    renderer: Renderer,
    /// The anatomy and target, for the classifier's vessel-map cues (s_map) of the lifted tip.
    anatomy: std::sync::Arc<vlpr_sim::anatomy::Anatomy>,
    target: usize,
    /// The simulator's defaults: the wire preset's radius and distal segment of those cues.
    sim: vlpr_sim::SimConfig,
}

#[pymethods]
impl PyPerception {
    #[new]
    #[pyo3(signature = (anatomy, target, *, render_config=None, config_toml=None, registration_toml=None))]
    fn new(
        anatomy: PyRef<'_, PyAnatomy>,
        target: usize,
        render_config: Option<PyRef<'_, PyRenderConfig>>,
        config_toml: Option<&str>,
        registration_toml: Option<&str>,
    ) -> PyResult<Self> {
        let rc = render_config.map(|r| r.inner.clone()).unwrap_or_default();
        let cfg: PerceptionConfig = match config_toml {
            Some(t) => toml_config(t)?,
            None => PerceptionConfig::default(),
        };
        let renderer = Renderer::new(&anatomy.inner, &rc).map_err(BridgeError::from)?;
        let cam = CameraModel::from_renderer(&renderer).map_err(err)?;
        let reg_cfg: RegistrationConfig = match registration_toml {
            Some(t) => toml::from_str(t)
                .map_err(|e| BridgeError::Config(format!("registration config: {e}")))?,
            None => RegistrationConfig::default(),
        };
        let registration = Registration::new(&anatomy.inner, cam, target, reg_cfg).map_err(err)?;
        let mut pipeline = Pipeline::new(cfg).map_err(err)?;
        pipeline
            .set_prior(registration.vessel_prior())
            .map_err(err)?;
        Ok(Self {
            pipeline,
            registration,
            size_px: renderer.image_size_px(),
            renderer,
            anatomy: anatomy.inner.clone(),
            target,
            sim: vlpr_sim::SimConfig::default(),
        })
    }

    /// Forgets the track (image and topology).
    fn reset(&mut self) {
        self.pipeline.reset();
        self.registration.reset();
    }

    /// Side of the frames this view expects, px.
    #[getter]
    fn image_size_px(&self) -> usize {
        self.size_px
    }

    /// Detects and lifts the tip in a uint8 [H, W] frame. Returns dict(confidence, mode
    /// ('full_frame' | 'tracked'), detected, tip_px (x, y) or None, dir_px, centreline_px float64 [K, 2],
    /// mask uint8 [H, W], tip_mm [3], tip_dir [3], bend_dir [3], progress_mm, deviation_mm, measured,
    /// obs float32 [obs_dim] of observation mode `obs`, `"route"` or `"local"`). `last_action`
    /// defaults to (0, 0). With `classifier=True` also `classifier`: the procedural classifier's
    /// inputs from the perceived state, dict(image uint8 [crop, crop] cut from this frame around the
    /// detected tip (the lifted tip's projection when none is detected), s_pose, g_goal, s_geo
    /// float32).
    #[pyo3(signature = (pixels, *, inserted_mm, rotation_deg=0.0, last_action=None, obs="route", classifier=false))]
    #[allow(clippy::too_many_arguments)]
    fn process<'py>(
        &mut self,
        py: Python<'py>,
        pixels: PyReadonlyArray2<'py, u8>,
        inserted_mm: f64,
        rotation_deg: f64,
        last_action: Option<(f64, f64)>,
        obs: &str,
        classifier: bool,
    ) -> PyResult<Bound<'py, PyDict>> {
        let mode: vlpr_sim::features::ObsMode = obs
            .parse()
            .map_err(|e: vlpr_sim::features::UnknownObsMode| BridgeError::Config(e.to_string()))?;
        let last_action = last_action.unwrap_or((0.0, 0.0));
        let (h, w) = pixels.as_array().dim();
        let buf: Vec<u8> = pixels.as_array().iter().copied().collect();
        let robot = RobotState {
            inserted_mm,
            rotation_deg,
            last_action: [last_action.0, last_action.1],
        };
        let (pipeline, registration, renderer) =
            (&mut self.pipeline, &mut self.registration, &self.renderer);
        let (anatomy, target, sim) = (&self.anatomy, self.target, &self.sim);
        let out = detached(py, move || {
            let frame = GrayFrame::new(w, h, &buf).map_err(err)?;
            let det = pipeline.process(&frame).map_err(err)?;
            let lifted = registration.lift(det, &robot).map_err(err)?;
            let o = registration.observation(&lifted, mode);
            let cls = if classifier {
                let centre = det
                    .tip
                    .map(|t| t.tip_px)
                    .unwrap_or_else(|| renderer.world_to_pixel(&lifted.tip.tip_mm));
                let mut crop = Vec::new();
                renderer
                    .crop_from_frame(&buf, centre, &mut crop)
                    .map_err(BridgeError::from)?;
                let map = sim
                    .map_cues(&lifted.tip, anatomy, target)
                    .map_err(BridgeError::from)?;
                Some((crop, o.s_pose, o.g_goal, o.s_geo, map))
            } else {
                None
            };
            let obs = o.to_flat();
            Ok((det.clone(), lifted, obs, cls))
        })?;
        let (det, lifted, obs, cls) = out;
        let d = PyDict::new(py);
        d.set_item("confidence", det.confidence)?;
        d.set_item(
            "mode",
            match det.mode {
                DetectionMode::FullFrame => "full_frame",
                DetectionMode::Tracked => "tracked",
            },
        )?;
        d.set_item("detected", det.tip.is_some())?;
        d.set_item("tip_px", det.tip.map(|t| (t.tip_px[0], t.tip_px[1])))?;
        d.set_item("dir_px", det.tip.map(|t| (t.dir_px[0], t.dir_px[1])))?;
        let cl: Vec<f64> = det.centreline_px.iter().flatten().copied().collect();
        let k = det.centreline_px.len();
        d.set_item(
            "centreline_px",
            numpy::ndarray::Array2::from_shape_vec((k, 2), cl)
                .map_err(|e| BridgeError::Panic(e.to_string()))?
                .into_pyarray(py),
        )?;
        d.set_item(
            "mask",
            numpy::ndarray::Array2::from_shape_vec((h, w), det.mask)
                .map_err(|e| BridgeError::Panic(e.to_string()))?
                .into_pyarray(py),
        )?;
        let v3 = |v: nalgebra::Vector3<f64>| vec![v.x, v.y, v.z];
        d.set_item("tip_mm", PyArray1::from_vec(py, v3(lifted.tip.tip_mm)))?;
        d.set_item("tip_dir", PyArray1::from_vec(py, v3(lifted.tip.tip_dir)))?;
        d.set_item("bend_dir", PyArray1::from_vec(py, v3(lifted.tip.bend_dir)))?;
        d.set_item("progress_mm", lifted.progress_mm)?;
        d.set_item("deviation_mm", lifted.deviation_mm)?;
        d.set_item("measured", lifted.measured)?;
        d.set_item("lift_confidence", lifted.confidence)?;
        d.set_item("obs", PyArray1::from_vec(py, obs))?;
        if let Some((crop, pose, goal, geo, map)) = cls {
            let c = self.renderer.config().crop_size_px;
            let ci = PyDict::new(py);
            ci.set_item(
                "image",
                numpy::ndarray::Array2::from_shape_vec((c, c), crop)
                    .map_err(|e| BridgeError::Panic(e.to_string()))?
                    .into_pyarray(py),
            )?;
            ci.set_item("s_pose", PyArray1::from_slice(py, &pose))?;
            ci.set_item("g_goal", PyArray1::from_slice(py, &goal))?;
            ci.set_item("s_geo", PyArray1::from_slice(py, &geo))?;
            ci.set_item("s_map", PyArray1::from_slice(py, &map))?;
            d.set_item("classifier", ci)?;
        }
        Ok(d)
    }

    /// The camera's viewing direction (unit 3-vector, world): the depth axis one view cannot see.
    #[getter]
    fn view_dir(&self) -> (f64, f64, f64) {
        let v = self.registration.camera().view_dir();
        (v.x, v.y, v.z)
    }

    /// The policy observation (float32, in mode ``obs``) of any tip state on this map: ``tip_mm``,
    /// ``tip_dir`` and ``bend_dir`` (3-vectors, world mm; directions normalised here), the robot's
    /// ``inserted_mm`` and ``last_action``, the path projection searched near
    /// ``progress_hint_mm`` when given. What a policy would see if the estimate were that tip:
    /// diagnostics swap parts of an estimate with it. A non-finite value or a zero-length direction
    /// raises ``InvalidInput``.
    #[pyo3(signature = (tip_mm, tip_dir, bend_dir, *, inserted_mm, last_action=None, obs="route", progress_hint_mm=None))]
    #[allow(clippy::too_many_arguments)]
    fn observation_for<'py>(
        &self,
        py: Python<'py>,
        tip_mm: [f64; 3],
        tip_dir: [f64; 3],
        bend_dir: [f64; 3],
        inserted_mm: f64,
        last_action: Option<(f64, f64)>,
        obs: &str,
        progress_hint_mm: Option<f64>,
    ) -> PyResult<Bound<'py, PyArray1<f32>>> {
        let mode: vlpr_sim::features::ObsMode = obs
            .parse()
            .map_err(|e: vlpr_sim::features::UnknownObsMode| BridgeError::Config(e.to_string()))?;
        let la = last_action.unwrap_or((0.0, 0.0));
        let tip = vlpr_sim::features::TipState {
            tip_mm: nalgebra::Vector3::from(tip_mm),
            tip_dir: nalgebra::Vector3::from(tip_dir),
            bend_dir: nalgebra::Vector3::from(bend_dir),
            inserted_mm,
            last_action: [la.0, la.1],
        };
        let o = self
            .registration
            .observation_for(&tip, progress_hint_mm, mode)
            .map_err(err)?;
        Ok(PyArray1::from_vec(py, o.to_flat()))
    }
}

fn toml_config(text: &str) -> PyResult<PerceptionConfig> {
    let cfg: PerceptionConfig =
        toml::from_str(text).map_err(|e| BridgeError::Config(format!("perception config: {e}")))?;
    cfg.validate().map_err(err)?;
    Ok(cfg)
}

/// RGB camera frame uint8 [H, W, 3] → X-ray-like gray frame uint8 [H, W] (gray, inverted,
/// contrast-normalised).
#[pyfunction]
#[pyo3(signature = (rgb, *, invert=true))]
pub fn preprocess_rgb<'py>(
    py: Python<'py>,
    rgb: PyReadonlyArray3<'py, u8>,
    invert: bool,
) -> PyResult<Bound<'py, PyArray2<u8>>> {
    let (h, w, c) = rgb.as_array().dim();
    if c != 3 {
        return Err(BridgeError::Input(format!("expected [H, W, 3] RGB, got {c} channels")).into());
    }
    let buf: Vec<u8> = rgb.as_array().iter().copied().collect();
    let pre = XrayPreprocess {
        invert,
        ..XrayPreprocess::default()
    };
    let out = detached(py, move || {
        let mut out = Vec::new();
        pre.apply(w, h, &buf, &mut out).map_err(err)?;
        Ok(out)
    })?;
    Ok(numpy::ndarray::Array2::from_shape_vec((h, w), out)
        .map_err(|e| BridgeError::Panic(e.to_string()))?
        .into_pyarray(py))
}

/// Registers the perception classes.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyPerception>()?;
    m.add_function(wrap_pyfunction!(preprocess_rgb, m)?)?;
    Ok(())
}
