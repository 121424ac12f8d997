//! The wire protocol between a robot driver (the twin, or a real robot) and the daemon.
//!
//! Every service carries one fixed-size `#[repr(C)]` payload type ([`ZeroCopySend`]); every payload
//! starts with a [`MsgHeader`] (protocol version, message kind, sequence number, timestamp). The
//! layouts here are the contract that `docs/protocol.md` specifies for drivers written in C++ or
//! Python: field order, sizes and padding are explicit, and `layout_tests` pins every size and
//! offset.
//!
//! Conventions: lengths in mm, angles in degrees, forces in N, times in ns of `CLOCK_REALTIME`
//! (Unix epoch). Booleans are `u8` (0 or 1). Arrays of two are indexed by gripper (0 = proximal,
//! 1 = distal).

use iceoryx2::prelude::ZeroCopySend;

/// Version of every layout in this module; a payload with another version is rejected on arrival.
pub const PROTOCOL_VERSION: u32 = 2;

/// Largest camera frame side, px. Frames are square or rectangular up to this size.
pub const FRAME_MAX_SIDE_PX: usize = 512;
/// Bytes of the pixel buffer of a [`CameraFrame`] (mono8).
pub const FRAME_MAX_BYTES: usize = FRAME_MAX_SIDE_PX * FRAME_MAX_SIDE_PX;
/// Most strokes in one [`ActuatorCommand`].
pub const MAX_STROKES: usize = 8;
/// Bytes of the free-text reason in [`EstopEvent`] and [`DaemonStatus`].
pub const REASON_BYTES: usize = 64;

/// Message kinds (the `kind` field of [`MsgHeader`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum MsgKind {
    /// [`CameraFrame`].
    CameraFrame = 1,
    /// [`RobotState`].
    RobotState = 2,
    /// [`ActuatorCommand`].
    ActuatorCommand = 3,
    /// [`DaemonStatus`].
    DaemonStatus = 4,
    /// [`EstopEvent`].
    EstopEvent = 5,
    /// [`Procedure`].
    Procedure = 6,
    /// [`TipTruth`] (twin only, privileged).
    TipTruth = 7,
}

/// The header every payload starts with (24 bytes).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("vlpr::MsgHeader")]
pub struct MsgHeader {
    /// [`PROTOCOL_VERSION`] of the sender.
    pub version: u32,
    /// [`MsgKind`] as `u32`.
    pub kind: u32,
    /// Per-publisher sequence number, starting at 1, +1 per message.
    pub sequence: u64,
    /// Publish time, ns since the Unix epoch (`CLOCK_REALTIME`).
    pub timestamp_ns: u64,
}

/// A payload type of this protocol.
///
/// # Safety
/// Implementors are `#[repr(C)]` plain data for which the all-zero bit pattern is a valid value
/// (integers, floats, `u8` arrays; no references, no enums, no `bool`). [`crate::ipc`] relies on
/// this to initialise a loaned sample in place before the fields are written.
#[allow(unsafe_code)]
pub unsafe trait Payload: ZeroCopySend + core::fmt::Debug + Copy + 'static {
    /// The message kind.
    const KIND: MsgKind;
    /// Service name below the namespace, e.g. `camera/frame`.
    const SERVICE: &'static str;
    /// Subscriber queue depth (older samples are overwritten).
    const QUEUE: usize;
    /// The header.
    fn header(&self) -> &MsgHeader;
    /// The header, mutable.
    fn header_mut(&mut self) -> &mut MsgHeader;
}

macro_rules! payload {
    ($t:ty, $kind:expr, $svc:expr, $queue:expr) => {
        // SAFETY: every field of the type is an integer, a float or an array of them (checked by
        // the layout tests below), so the zero bit pattern is a valid value.
        #[allow(unsafe_code)]
        unsafe impl Payload for $t {
            const KIND: MsgKind = $kind;
            const SERVICE: &'static str = $svc;
            const QUEUE: usize = $queue;
            fn header(&self) -> &MsgHeader {
                &self.header
            }
            fn header_mut(&mut self) -> &mut MsgHeader {
                &mut self.header
            }
        }
    };
}

/// A camera frame, mono8, row-major, top row first (service `camera/frame`).
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("vlpr::CameraFrame")]
pub struct CameraFrame {
    /// Header; `timestamp_ns` is the publish time.
    pub header: MsgHeader,
    /// The episode the frame belongs to ([`Procedure::episode_id`]).
    pub episode_id: u64,
    /// Frame counter of the camera, from 0 per episode.
    pub frame_index: u64,
    /// Exposure (capture) time, ns since the Unix epoch.
    pub capture_ns: u64,
    /// Width, px (≤ [`FRAME_MAX_SIDE_PX`]).
    pub width_px: u32,
    /// Height, px (≤ [`FRAME_MAX_SIDE_PX`]).
    pub height_px: u32,
    /// Pixels: the first `width_px * height_px` bytes are valid.
    pub pixels: [u8; FRAME_MAX_BYTES],
}
payload!(CameraFrame, MsgKind::CameraFrame, "camera/frame", 2);

impl CameraFrame {
    /// The valid pixels (empty when the size fields are out of range).
    pub fn image(&self) -> &[u8] {
        let n = self.width_px as usize * self.height_px as usize;
        self.pixels.get(..n).unwrap_or(&[])
    }
}

/// The robot's measured state (service `robot/state`), published after every executed command and
/// at the camera rate as a heartbeat.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("vlpr::RobotState")]
pub struct RobotState {
    /// Header.
    pub header: MsgHeader,
    /// The episode ([`Procedure::episode_id`]).
    pub episode_id: u64,
    /// Wire advanced by the grippers since the episode start plus the initial insertion, mm
    /// (the robot's encoder count: a slipping grip is not seen here).
    pub insertion_mm: f64,
    /// Accumulated wire rotation applied by the grippers, degrees.
    pub rotation_deg: f64,
    /// Carriage positions on their rails, mm, in `[0, carriage_travel_mm]`.
    pub carriage_mm: [f64; 2],
    /// Travel of each carriage, mm.
    pub carriage_travel_mm: f64,
    /// Axial load measured at the holding gripper, N.
    pub axial_force_n: f64,
    /// Sequence number of the last command executed (0 = none yet).
    pub last_command_seq: u64,
    /// Wire insertion the last command executed, by the encoder, mm.
    pub executed_insert_mm: f64,
    /// Rotation the last command executed, degrees.
    pub executed_rotate_deg: f64,
    /// Gripper closed (1) or open (0).
    pub gripper_closed: [u8; 2],
    /// 1 while a command is being executed.
    pub busy: u8,
    /// Padding (zero).
    pub reserved: u8,
    /// Commands the robot has taken up in this episode (holds and preempted strokes included):
    /// its own step counter, which fault schedules and reports count in (protocol version 2).
    pub commands_executed: u32,
    /// Wire advance during the last command measured on the wire itself at the robot's entry
    /// port (a wire-motion sensor, not the grippers' encoders), mm: a slipping grip shows here as
    /// less than `executed_insert_mm` (protocol version 2).
    pub wire_motion_mm: f64,
}
payload!(RobotState, MsgKind::RobotState, "robot/state", 4);

/// One stroke: the grippers' state during it, each carriage's motion and the rotation applied by
/// the holding gripper. Strokes run one after another.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("vlpr::Stroke")]
pub struct Stroke {
    /// Gripper closed (1) or open (0) during the stroke (switched at its start).
    pub gripper_closed: [u8; 2],
    /// Padding (zero).
    pub reserved: [u8; 6],
    /// Motion of each carriage during the stroke, mm (+ = toward the patient).
    pub carriage_delta_mm: [f64; 2],
    /// Rotation applied by the one closed gripper during the stroke, degrees (0 when both hold).
    pub rotate_deg: f64,
}

/// Command modes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum CommandMode {
    /// Hold: keep the closed grippers closed, move nothing.
    Hold = 0,
    /// Execute the strokes.
    Strokes = 1,
}

/// An actuator command (service `robot/command`).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("vlpr::ActuatorCommand")]
pub struct ActuatorCommand {
    /// Header; `sequence` identifies the command in [`RobotState::last_command_seq`].
    pub header: MsgHeader,
    /// The episode ([`Procedure::episode_id`]).
    pub episode_id: u64,
    /// The camera frame this command was computed from.
    pub frame_index: u64,
    /// [`CommandMode`] as `u32`.
    pub mode: u32,
    /// Valid entries of `strokes`.
    pub n_strokes: u32,
    /// Wire insertion the strokes realise, mm.
    pub insert_mm: f64,
    /// Rotation the strokes realise, degrees.
    pub rotate_deg: f64,
    /// The strokes.
    pub strokes: [Stroke; MAX_STROKES],
}
payload!(
    ActuatorCommand,
    MsgKind::ActuatorCommand,
    "robot/command",
    8
);

impl ActuatorCommand {
    /// The valid strokes (empty when `n_strokes` is out of range).
    pub fn strokes(&self) -> &[Stroke] {
        self.strokes.get(..self.n_strokes as usize).unwrap_or(&[])
    }
}

/// Daemon states in [`DaemonStatus::state`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum DaemonState {
    /// Waiting for a procedure.
    Idle = 0,
    /// Running the policy.
    Running = 1,
    /// Holding (no motion commanded) for the reason in `reason`.
    Hold = 2,
    /// Latched emergency stop.
    Estop = 3,
}

/// The daemon's status (service `daemon/status`), once per control step and at least every 100 ms.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("vlpr::DaemonStatus")]
pub struct DaemonStatus {
    /// Header.
    pub header: MsgHeader,
    /// The episode.
    pub episode_id: u64,
    /// Control steps done in this episode.
    pub step: u64,
    /// [`DaemonState`] as `u32`.
    pub state: u32,
    /// 0 = perception state, 1 = ground-truth state (debugging).
    pub state_source: u32,
    /// Control rate over the last second, Hz.
    pub control_rate_hz: f64,
    /// Frame-to-command latency of the last step, ms.
    pub latency_ms: f64,
    /// Perception confidence of the last step, in [0, 1].
    pub confidence: f64,
    /// Messages rejected on arrival so far.
    pub rejected: u64,
    /// Why the daemon holds (UTF-8, zero padded).
    pub reason: [u8; REASON_BYTES],
}
payload!(DaemonStatus, MsgKind::DaemonStatus, "daemon/status", 4);

/// E-stop actions in [`EstopEvent::action`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum EstopAction {
    /// Stop: hold, latched.
    Stop = 1,
    /// Reset the latch.
    Reset = 2,
}

/// An emergency-stop event (service `safety/estop`).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("vlpr::EstopEvent")]
pub struct EstopEvent {
    /// Header.
    pub header: MsgHeader,
    /// [`EstopAction`] as `u32`.
    pub action: u32,
    /// Padding (zero).
    pub reserved: u32,
    /// Who sent it (UTF-8, zero padded).
    pub reason: [u8; REASON_BYTES],
}
payload!(EstopEvent, MsgKind::EstopEvent, "safety/estop", 8);

/// The procedure the operator runs (service `procedure`): which target of the registered vessel
/// map to reach. `active = 0` ends the episode (the operator stops).
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
#[type_name("vlpr::Procedure")]
pub struct Procedure {
    /// Header.
    pub header: MsgHeader,
    /// Episode identifier (new value = new episode).
    pub episode_id: u64,
    /// Target index in the registered anatomy.
    pub target_index: u32,
    /// 1 while the episode runs, 0 once it is over.
    pub active: u32,
}
payload!(Procedure, MsgKind::Procedure, "procedure", 8);

/// Privileged simulator state of the tip (service `twin/tip_truth`, published by the twin only).
/// The daemon reads it only with `--state ground-truth`, for debugging; the perception path never
/// opens this service.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("vlpr::TipTruth")]
pub struct TipTruth {
    /// Header.
    pub header: MsgHeader,
    /// The episode.
    pub episode_id: u64,
    /// The camera frame captured in this state.
    pub frame_index: u64,
    /// Tip position, mm, world.
    pub tip_mm: [f64; 3],
    /// Unit tip direction, world.
    pub tip_dir: [f64; 3],
    /// Unit bend direction, world.
    pub bend_dir: [f64; 3],
    /// True inserted length, mm.
    pub inserted_mm: f64,
}
payload!(TipTruth, MsgKind::TipTruth, "twin/tip_truth", 4);

/// Now, ns since the Unix epoch.
pub fn now_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

/// Copies a string into a fixed reason buffer (truncated at a char boundary, zero padded).
pub fn write_reason(buf: &mut [u8; REASON_BYTES], text: &str) {
    *buf = [0; REASON_BYTES];
    let mut n = text.len().min(REASON_BYTES);
    while !text.is_char_boundary(n) {
        n -= 1;
    }
    if let (Some(dst), Some(src)) = (buf.get_mut(..n), text.as_bytes().get(..n)) {
        dst.copy_from_slice(src);
    }
}

/// The text of a reason buffer.
pub fn read_reason(buf: &[u8; REASON_BYTES]) -> String {
    let n = buf.iter().position(|&b| b == 0).unwrap_or(REASON_BYTES);
    String::from_utf8_lossy(buf.get(..n).unwrap_or_default()).into_owned()
}

#[cfg(test)]
mod layout_tests {
    use super::*;
    use core::mem::{offset_of, size_of};

    #[test]
    fn sizes_and_offsets_are_the_documented_ones() {
        assert_eq!(size_of::<MsgHeader>(), 24);
        assert_eq!(offset_of!(CameraFrame, episode_id), 24);
        assert_eq!(offset_of!(CameraFrame, width_px), 48);
        assert_eq!(offset_of!(CameraFrame, pixels), 56);
        assert_eq!(size_of::<CameraFrame>(), 56 + FRAME_MAX_BYTES);
        assert_eq!(offset_of!(RobotState, gripper_closed), 104);
        assert_eq!(offset_of!(RobotState, commands_executed), 108);
        assert_eq!(offset_of!(RobotState, wire_motion_mm), 112);
        assert_eq!(size_of::<RobotState>(), 120);
        assert_eq!(size_of::<Stroke>(), 32);
        assert_eq!(offset_of!(ActuatorCommand, strokes), 64);
        assert_eq!(size_of::<ActuatorCommand>(), 64 + 32 * MAX_STROKES);
        assert_eq!(size_of::<DaemonStatus>(), 80 + REASON_BYTES);
        assert_eq!(size_of::<EstopEvent>(), 32 + REASON_BYTES);
        assert_eq!(size_of::<Procedure>(), 40);
        assert_eq!(size_of::<TipTruth>(), 120);
    }

    #[test]
    fn reason_roundtrip_truncates_on_char_boundary() {
        let mut b = [0u8; REASON_BYTES];
        write_reason(&mut b, "stale camera");
        assert_eq!(read_reason(&b), "stale camera");
        let long = "é".repeat(40);
        write_reason(&mut b, &long);
        assert_eq!(read_reason(&b).chars().count(), 32);
    }
}
