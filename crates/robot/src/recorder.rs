//! MCAP log of every episode, written with the Foxglove SDK so that the Foxglove app shows a run
//! with no configuration (its well-known schemas, protobuf encoded; JSON channels carry a JSON
//! schema).
//!
//! Channels:
//! - `/camera/image` `foxglove.RawImage` (mono8), the frames the daemon acted on;
//! - `/perception/tip` `foxglove.ImageAnnotations`: the tip estimate on the image (circle, with
//!   its confidence as text);
//! - `/scene` `foxglove.SceneUpdate` in frame `world`: the registered vessel tree (line strips,
//!   once per episode), the target, the estimated tip and the wire as the estimated tip's path
//!   from the insertion point (a guidewire lies along where its tip has been);
//! - `/robot/state` JSON: `t_ns`, `gripper_closed` (two booleans), `insertion_mm`,
//!   `rotation_deg`, `carriage_mm`, `axial_force_n`, `last_command_seq`;
//! - `/control/step` JSON: the per-step scalars (action, filtered and executed action, ξ,
//!   confidence, latency per stage);
//! - `/daemon/events` JSON: rejections, holds, episode start and end.
//!
//! Chunked writing: the writer ends the current chunk and flushes the file after every control
//! step ([`Recorder::flush`]), so a killed daemon leaves a file readable up to its last chunk.

use crate::protocol::{CameraFrame, RobotState};
use foxglove::messages::{
    CircleAnnotation, Color, ImageAnnotations, LinePrimitive, Point2, Point3, Pose, Quaternion,
    RawImage, SceneEntity, SceneUpdate, SpherePrimitive, TextAnnotation, Timestamp, Vector3,
};
use foxglove::{
    Channel, Context, McapCompression, McapWriteOptions, PartialMetadata, RawChannel, Schema,
};
use nalgebra::Vector3 as V3;
use serde::Serialize;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use vlpr_sim::anatomy::{Anatomy, TargetPath};

/// A recorder failure.
#[derive(Debug, thiserror::Error)]
pub enum RecorderError {
    /// Creating, writing or closing the file failed.
    #[error("mcap {path}: {message}")]
    Write {
        /// File.
        path: PathBuf,
        /// Cause.
        message: String,
    },
}

type Sink = foxglove::McapWriterHandle<BufWriter<File>>;

/// The per-episode MCAP writer.
pub struct Recorder {
    ctx: Arc<Context>,
    image: Channel<RawImage>,
    tip: Channel<ImageAnnotations>,
    scene: Channel<SceneUpdate>,
    state: Arc<RawChannel>,
    step: Arc<RawChannel>,
    events: Arc<RawChannel>,
    sink: Option<(Sink, PathBuf)>,
    trail: Vec<Point3>,
    json: Vec<u8>,
}

impl std::fmt::Debug for Recorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recorder")
            .field("path", &self.sink.as_ref().map(|s| &s.1))
            .finish_non_exhaustive()
    }
}

const STATE_SCHEMA: &str = r#"{"type":"object","title":"vlpr.RobotState","properties":{"t_ns":{"type":"integer"},"gripper_closed":{"type":"array","items":{"type":"boolean"}},"insertion_mm":{"type":"number"},"rotation_deg":{"type":"number"},"carriage_mm":{"type":"array","items":{"type":"number"}},"axial_force_n":{"type":"number"},"last_command_seq":{"type":"integer"}}}"#;
const STEP_SCHEMA: &str = r#"{"type":"object","title":"vlpr.ControlStep","properties":{"t_ns":{"type":"integer"},"step":{"type":"integer"},"frame_index":{"type":"integer"},"action":{"type":"array","items":{"type":"number"}},"filtered_action":{"type":"array","items":{"type":"number"}},"executed_action":{"type":"array","items":{"type":"number"}},"held":{"type":"boolean"},"xi":{"type":"number"},"confidence":{"type":"number"},"tip_mm":{"type":"array","items":{"type":"number"}},"progress_mm":{"type":"number"},"deviation_mm":{"type":"number"},"latency_ms":{"type":"object"}}}"#;
const EVENT_SCHEMA: &str = r#"{"type":"object","title":"vlpr.DaemonEvent","properties":{"t_ns":{"type":"integer"},"kind":{"type":"string"},"detail":{"type":"string"}}}"#;

fn json_channel(
    ctx: &Arc<Context>,
    topic: &str,
    name: &str,
    schema: &'static str,
) -> Result<Arc<RawChannel>, RecorderError> {
    ctx.channel_builder(topic)
        .message_encoding("json")
        .schema(Schema::new(name, "jsonschema", schema.as_bytes()))
        .build_raw()
        .map_err(|e| RecorderError::Write {
            path: PathBuf::from(topic),
            message: e.to_string(),
        })
}

fn ts(t_ns: u64) -> Option<Timestamp> {
    Some(Timestamp::new(
        (t_ns / 1_000_000_000) as u32,
        (t_ns % 1_000_000_000) as u32,
    ))
}

fn p3(v: &V3<f64>) -> Point3 {
    Point3 {
        x: v.x,
        y: v.y,
        z: v.z,
    }
}

fn color(r: f64, g: f64, b: f64, a: f64) -> Option<Color> {
    Some(Color { r, g, b, a })
}

fn identity() -> Option<Pose> {
    Some(Pose {
        position: Some(Vector3 {
            x: 0.0,
            y: 0.0,
            z: 0.0,
        }),
        orientation: Some(Quaternion {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        }),
    })
}

/// The robot state as logged on `/robot/state`.
#[derive(Debug, Serialize)]
struct StateJson {
    t_ns: u64,
    gripper_closed: [bool; 2],
    insertion_mm: f64,
    rotation_deg: f64,
    carriage_mm: [f64; 2],
    axial_force_n: f64,
    last_command_seq: u64,
}

impl Recorder {
    /// A recorder with its channels, writing nothing until [`Recorder::open`].
    pub fn new() -> Result<Self, RecorderError> {
        let ctx = Context::new();
        let image = ctx.channel_builder("/camera/image").build::<RawImage>();
        let tip = ctx
            .channel_builder("/perception/tip")
            .build::<ImageAnnotations>();
        let scene = ctx.channel_builder("/scene").build::<SceneUpdate>();
        let state = json_channel(&ctx, "/robot/state", "vlpr.RobotState", STATE_SCHEMA)?;
        let step = json_channel(&ctx, "/control/step", "vlpr.ControlStep", STEP_SCHEMA)?;
        let events = json_channel(&ctx, "/daemon/events", "vlpr.DaemonEvent", EVENT_SCHEMA)?;
        Ok(Self {
            ctx,
            image,
            tip,
            scene,
            state,
            step,
            events,
            sink: None,
            trail: Vec::with_capacity(1024),
            json: Vec::with_capacity(4096),
        })
    }

    /// Starts a new file (closing any open one). Chunks are lz4-compressed.
    pub fn open(
        &mut self,
        path: &Path,
        metadata: BTreeMap<String, String>,
    ) -> Result<(), RecorderError> {
        self.close()?;
        let err = |message: String| RecorderError::Write {
            path: path.into(),
            message,
        };
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(|e| err(e.to_string()))?;
        }
        if path.exists() {
            std::fs::remove_file(path).map_err(|e| err(e.to_string()))?;
        }
        let opts = McapWriteOptions::new()
            .compression(Some(McapCompression::Lz4))
            .chunk_size(Some(4 << 20));
        let sink = self
            .ctx
            .mcap_writer_with_options(opts)
            .create_new_buffered_file(path)
            .map_err(|e| err(e.to_string()))?;
        sink.write_metadata("vlpr", metadata)
            .map_err(|e| err(e.to_string()))?;
        self.sink = Some((sink, path.into()));
        self.trail.clear();
        Ok(())
    }

    /// The open file.
    pub fn path(&self) -> Option<&Path> {
        self.sink.as_ref().map(|s| s.1.as_path())
    }

    /// Finishes the open file (summary and footer); returns its path.
    pub fn close(&mut self) -> Result<Option<PathBuf>, RecorderError> {
        match self.sink.take() {
            None => Ok(None),
            Some((sink, path)) => {
                sink.close().map_err(|e| RecorderError::Write {
                    path: path.clone(),
                    message: e.to_string(),
                })?;
                Ok(Some(path))
            }
        }
    }

    /// Ends the current chunk and flushes it to the file.
    pub fn flush(&self) -> Result<(), RecorderError> {
        if let Some((sink, path)) = &self.sink {
            sink.flush().map_err(|e| RecorderError::Write {
                path: path.clone(),
                message: e.to_string(),
            })?;
        }
        Ok(())
    }

    /// The registered vessel tree and target path (once per episode; no lifetime).
    pub fn log_map(&self, anatomy: &Anatomy, path: &TargetPath, t_ns: u64) {
        let mut lines: Vec<LinePrimitive> = anatomy
            .branches
            .iter()
            .map(|b| LinePrimitive {
                r#type: 0,
                pose: identity(),
                thickness: 2.0 * b.radii_mm.iter().copied().fold(0.0, f64::max).max(0.5),
                scale_invariant: false,
                points: b.points_mm.iter().map(p3).collect(),
                color: color(0.8, 0.2, 0.2, 0.35),
                colors: vec![],
                indices: vec![],
            })
            .collect();
        lines.push(LinePrimitive {
            r#type: 0,
            pose: identity(),
            thickness: 0.4,
            scale_invariant: false,
            points: path.points_mm.iter().map(p3).collect(),
            color: color(0.2, 0.8, 0.2, 0.9),
            colors: vec![],
            indices: vec![],
        });
        let target = path.points_mm.last().copied().unwrap_or_else(V3::zeros);
        let msg = SceneUpdate {
            deletions: vec![],
            entities: vec![SceneEntity {
                timestamp: ts(t_ns),
                frame_id: "world".into(),
                id: "vessels".into(),
                lifetime: None,
                frame_locked: true,
                lines,
                spheres: vec![SpherePrimitive {
                    pose: Some(Pose {
                        position: Some(Vector3 {
                            x: target.x,
                            y: target.y,
                            z: target.z,
                        }),
                        orientation: identity().and_then(|p| p.orientation),
                    }),
                    size: Some(Vector3 {
                        x: 3.0,
                        y: 3.0,
                        z: 3.0,
                    }),
                    color: color(0.1, 0.9, 0.1, 0.6),
                }],
                ..SceneEntity::default()
            }],
        };
        self.scene.log_with_time(&msg, t_ns);
    }

    /// The frame the daemon acted on.
    pub fn log_frame(&self, f: &CameraFrame, t_ns: u64) {
        let msg = RawImage {
            timestamp: ts(f.capture_ns),
            frame_id: "camera".into(),
            width: f.width_px,
            height: f.height_px,
            encoding: "mono8".into(),
            step: f.width_px,
            data: foxglove::bytes::Bytes::copy_from_slice(f.image()),
        };
        self.image.log_with_time(&msg, t_ns);
    }

    /// The tip estimate on the image and in 3D (with the wire as the tip's path).
    pub fn log_tip(
        &mut self,
        capture_ns: u64,
        tip_px: Option<[f64; 2]>,
        confidence: f64,
        tip_mm: Option<&V3<f64>>,
        insertion_mm: &V3<f64>,
        t_ns: u64,
    ) {
        let mut ann = ImageAnnotations {
            timestamp: ts(capture_ns),
            ..ImageAnnotations::default()
        };
        if let Some([x, y]) = tip_px {
            let c = if confidence >= 0.5 {
                color(0.1, 1.0, 0.1, 1.0)
            } else {
                color(1.0, 0.6, 0.0, 1.0)
            };
            ann.circles.push(CircleAnnotation {
                timestamp: ts(capture_ns),
                position: Some(Point2 { x, y }),
                diameter: 12.0,
                thickness: 2.0,
                fill_color: color(0.0, 0.0, 0.0, 0.0),
                outline_color: c,
                metadata: vec![],
            });
            ann.texts.push(TextAnnotation {
                timestamp: ts(capture_ns),
                position: Some(Point2 {
                    x: x + 8.0,
                    y: y - 8.0,
                }),
                text: format!("tip {confidence:.2}"),
                font_size: 12.0,
                text_color: c,
                background_color: color(0.0, 0.0, 0.0, 0.5),
                metadata: vec![],
            });
        }
        self.tip.log_with_time(&ann, t_ns);
        if let Some(tip) = tip_mm {
            if self.trail.is_empty() {
                self.trail.push(p3(insertion_mm));
            }
            self.trail.push(p3(tip));
            let msg = SceneUpdate {
                deletions: vec![],
                entities: vec![SceneEntity {
                    timestamp: ts(capture_ns),
                    frame_id: "world".into(),
                    id: "wire".into(),
                    lifetime: None,
                    frame_locked: true,
                    lines: vec![LinePrimitive {
                        r#type: 0,
                        pose: identity(),
                        thickness: 0.5,
                        scale_invariant: false,
                        points: self.trail.clone(),
                        color: color(0.9, 0.9, 0.9, 1.0),
                        colors: vec![],
                        indices: vec![],
                    }],
                    spheres: vec![SpherePrimitive {
                        pose: Some(Pose {
                            position: Some(Vector3 {
                                x: tip.x,
                                y: tip.y,
                                z: tip.z,
                            }),
                            orientation: identity().and_then(|p| p.orientation),
                        }),
                        size: Some(Vector3 {
                            x: 1.5,
                            y: 1.5,
                            z: 1.5,
                        }),
                        color: color(1.0, 1.0, 0.0, 1.0),
                    }],
                    ..SceneEntity::default()
                }],
            };
            self.scene.log_with_time(&msg, t_ns);
        }
    }

    /// `/robot/state`.
    pub fn log_state(&mut self, s: &RobotState, t_ns: u64) {
        let j = StateJson {
            t_ns: s.header.timestamp_ns,
            gripper_closed: [s.gripper_closed[0] != 0, s.gripper_closed[1] != 0],
            insertion_mm: s.insertion_mm,
            rotation_deg: s.rotation_deg,
            carriage_mm: s.carriage_mm,
            axial_force_n: s.axial_force_n,
            last_command_seq: s.last_command_seq,
        };
        self.log_json(Topic::State, &j, t_ns);
    }

    /// `/control/step` (any serialisable record).
    pub fn log_step<T: Serialize>(&mut self, record: &T, t_ns: u64) {
        self.log_json(Topic::Step, record, t_ns);
    }

    /// `/daemon/events`.
    pub fn log_event(&mut self, kind: &str, detail: &str, t_ns: u64) {
        #[derive(Serialize)]
        struct E<'a> {
            t_ns: u64,
            kind: &'a str,
            detail: &'a str,
        }
        self.log_json(Topic::Events, &E { t_ns, kind, detail }, t_ns);
    }

    fn log_json<T: Serialize>(&mut self, topic: Topic, v: &T, t_ns: u64) {
        self.json.clear();
        if serde_json::to_writer(&mut self.json, v).is_ok() {
            let ch = match topic {
                Topic::State => &self.state,
                Topic::Step => &self.step,
                Topic::Events => &self.events,
            };
            ch.log_with_meta(&self.json, PartialMetadata::with_log_time(t_ns));
        }
    }
}

enum Topic {
    State,
    Step,
    Events,
}
