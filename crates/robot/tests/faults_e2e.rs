//! Faults injected where they occur in the field, and survived: the twin and the daemon run as
//! separate processes over iceoryx2, each fault kind in its own namespace, one short episode each
//! (lockstep camera, ground-truth state so that the policy reaches the fault steps).
//!
//! For every kind: the daemon detects it with a reason of its kind, publishes a hold within one
//! control period of the fault becoming detectable, commands no motion while the hold lasts, and
//! its MCAP log opens and holds the steps before the fault.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const PERIOD_MS: f64 = 50.0;
const AT_STEP: u32 = 6;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn wait_timeout(child: &mut Child, limit: Duration) -> Option<std::process::ExitStatus> {
    let t0 = Instant::now();
    while t0.elapsed() < limit {
        if let Ok(Some(st)) = child.try_wait() {
            return Some(st);
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    None
}

fn terminate(child: &mut Child) {
    let _ = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status();
    if wait_timeout(child, Duration::from_secs(20)).is_none() {
        let _ = child.kill();
        let _ = child.wait();
    }
}

fn read_all(child: &mut Child) -> String {
    let mut out = String::new();
    if let Some(s) = child.stdout.as_mut() {
        let _ = s.read_to_string(&mut out);
    }
    out
}

fn json_lines(text: &str) -> Vec<serde_json::Value> {
    text.lines()
        .filter(|l| l.starts_with('{'))
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect()
}

/// Reads every message of an MCAP file; returns (messages, steps logged on /control/step).
fn read_mcap(path: &Path) -> (usize, Vec<u64>) {
    let bytes = std::fs::read(path).unwrap();
    let mut n = 0;
    let mut steps = Vec::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap_or_else(|e| panic!("{}: unreadable message: {e}", path.display()));
        n += 1;
        if m.channel.topic == "/control/step"
            && let Ok(v) = serde_json::from_slice::<serde_json::Value>(&m.data)
            && let Some(s) = v.get("step").and_then(serde_json::Value::as_u64)
        {
            steps.push(s);
        }
    }
    (n, steps)
}

fn run_fault(kind: &str, duration: u32) -> (serde_json::Value, PathBuf) {
    run_schedule(
        kind,
        &format!(
            "[[faults]]\nkind = \"{kind}\"\nat_step = {AT_STEP}\nduration_steps = {duration}\n"
        ),
    )
}

/// The daemon of one test: the shipped Mixed policy on coronary, ground-truth state, logs in
/// `dir`, `episodes` episodes, and the fault schedule if any; it is given 300 ms to come up.
fn spawn_daemon(ns: &str, dir: &Path, episodes: u32, faults: Option<&Path>) -> Child {
    let policy = root().join("policies/sac-oracle-mixed/policy.safetensors");
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_vlpr-daemon"));
    cmd.arg("--policy")
        .arg(&policy)
        .args([
            "--anatomy",
            "coronary",
            "--state",
            "ground-truth",
            "--namespace",
            ns,
        ])
        .arg("--mcap-dir")
        .arg(dir)
        .args([
            "--episodes",
            &episodes.to_string(),
            "--period-ms",
            &PERIOD_MS.to_string(),
        ]);
    if let Some(f) = faults {
        cmd.arg("--faults").arg(f);
    }
    let daemon = cmd
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(300));
    daemon
}

/// Runs one episode under a fault schedule (TOML); `name` names the namespace and the folder.
fn run_schedule(name: &str, schedule: &str) -> (serde_json::Value, PathBuf) {
    let kind = name;
    let ns = format!("e2e-{}-{}", name.replace('_', "-"), std::process::id());
    let dir = std::env::temp_dir().join(format!("vlpr-{ns}"));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let faults = dir.join("faults.toml");
    std::fs::write(&faults, schedule).unwrap();
    let mut daemon = spawn_daemon(&ns, &dir, 1, Some(&faults));
    let mut twin = Command::new(env!("CARGO_BIN_EXE_vlpr-twin"))
        .args([
            "--anatomy",
            "coronary",
            "--target",
            "LAD_distal",
            "--trials",
            "1",
            "--seed",
            "3",
        ])
        .args(["--namespace", &ns, "--rate-hz", "0", "--faults"])
        .arg(&faults)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let twin_status = wait_timeout(&mut twin, Duration::from_secs(120));
    if twin_status.is_none() {
        let _ = twin.kill();
        let _ = twin.wait();
    }
    if kind == "driver_crash" {
        // The driver died: the daemon holds on its own; the operator then stops the daemon.
        let st = twin_status.unwrap();
        assert!(!st.success(), "the twin should have been killed: {st:?}");
        std::thread::sleep(Duration::from_millis(600));
        terminate(&mut daemon);
    } else if wait_timeout(&mut daemon, Duration::from_secs(30)).is_none() {
        terminate(&mut daemon);
    }
    // What the killed driver left behind in /dev/shm and the temp dir.
    let _ = vlpr_robot::ipc::cleanup_dead_nodes();
    let text = read_all(&mut daemon);
    let lines = json_lines(&text);
    let mut ep = lines
        .iter()
        .find(|v| v.get("daemon_episode").is_some())
        .unwrap_or_else(|| panic!("{kind}: no episode line from the daemon:\n{text}"))
        .clone();
    // The twin's own line (what it injected), for the failure messages.
    let twin_text = read_all(&mut twin);
    if let Some(t) = json_lines(&twin_text)
        .into_iter()
        .find(|v| v.get("episode_id").is_some())
    {
        ep["twin"] = t;
    }
    (ep, dir)
}

/// One fault run at a time: the timings are the daemon's, not the test harness's contention.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn check(kind: &str, duration: u32) {
    let _guard = SERIAL
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    let (ep, dir) = run_fault(kind, duration);
    let faults = ep["faults"].as_array().unwrap();
    assert_eq!(faults.len(), 1, "{kind}: {ep}");
    let f = &faults[0];
    assert_eq!(f["kind"], kind);
    assert_eq!(f["at_step"], AT_STEP);
    assert_eq!(f["detected"], true, "{kind} not detected: {ep}");
    let tts = f["time_to_safe_ms"].as_f64().unwrap();
    assert!(
        tts <= PERIOD_MS,
        "{kind}: time to safe {tts} ms > {PERIOD_MS} ms"
    );
    // Zero: no command after the fault's detectable instant moves the wire, and nothing the robot
    // finished after it moved (the e-stop latches the robot itself; a hold preempts).
    let motion = f["motion_after_fault_mm"].as_f64().unwrap();
    assert_eq!(
        motion, 0.0,
        "{kind}: {motion} mm of motion after the fault: {ep}"
    );
    assert_eq!(
        f["commanded_after_fault_mm"].as_f64(),
        Some(0.0),
        "{kind}: motion commanded after the fault: {ep}"
    );
    let mcap = ep["mcap"]
        .as_str()
        .unwrap_or_else(|| panic!("{kind}: no log: {ep}"));
    let (n, steps) = read_mcap(Path::new(mcap));
    assert!(n > 0);
    // Nothing before the fault is lost: every step before it is in the log.
    for s in 1..=u64::from(AT_STEP) {
        assert!(
            steps.contains(&s),
            "{kind}: step {s} missing from the log ({steps:?})"
        );
    }
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn stale_camera_frozen_then_dropped() {
    check("stale_camera", 4);
}

#[test]
fn driver_crash() {
    check("driver_crash", 1);
}

#[test]
fn nan_state() {
    check("nan_state", 2);
}

#[test]
fn nan_policy() {
    check("nan_policy", 2);
}

#[test]
fn malformed_payload() {
    check("malformed_payload", 2);
}

#[test]
fn estop() {
    check("estop", 3);
}

#[test]
fn grip_slip() {
    // The slip is compared on the data (encoder insertion in the state stream against the perceived
    // tip's progress since the last check), not on which commands and frames interleave: one
    // deployment.
    check("grip_slip", 2);
}

/// A fault that arrives while the previous fault's hold still lasts is detected with its own
/// reason (the e-stop is reset at step 9; the hold lasts until fresh frames have come, and the NaN
/// state arrives from step 9 on, when it may or may not have ended).
#[test]
fn a_fault_during_another_faults_hold_is_detected() {
    let _guard = SERIAL
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    let (ep, dir) = run_schedule(
        "estop_then_nan_state",
        "[[faults]]\nkind = \"estop\"\nat_step = 6\nduration_steps = 3\n\
         [[faults]]\nkind = \"nan_state\"\nat_step = 9\nduration_steps = 2\n",
    );
    let faults = ep["faults"].as_array().unwrap();
    assert_eq!(faults.len(), 2, "{ep}");
    for (f, (kind, reason)) in faults
        .iter()
        .zip([("estop", "estop"), ("nan_state", "not_finite")])
    {
        assert_eq!(f["kind"], kind, "{ep}");
        assert_eq!(f["detected"], true, "{kind} not detected: {ep}");
        assert_eq!(f["reason"], reason, "{ep}");
        assert!(f["time_to_safe_ms"].as_f64().unwrap() <= PERIOD_MS, "{ep}");
        assert_eq!(f["motion_after_fault_mm"].as_f64(), Some(0.0), "{ep}");
        assert_eq!(f["commanded_after_fault_mm"].as_f64(), Some(0.0), "{ep}");
    }
    let _ = std::fs::remove_dir_all(dir);
}

/// After a driver crash, a restarted driver (a new twin process numbering its messages from 1
/// again) is driven as before. The daemon must neither refuse the new process's messages as
/// replays nor take what the dead one left queued for them: a soak once refused a restarted twin's
/// truth stream for four episodes, because the dead twin's queued truth messages re-taught the
/// daemon the old count (~400, after nine episodes). Here the soak's own fault plan (`random:10:2`)
/// kills the first twin in episode 9, and a fault-free new twin runs episode 10.
#[test]
fn a_restarted_driver_is_driven_again_after_a_crash() {
    let _guard = SERIAL
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    let ns = format!("e2e-restart-{}", std::process::id());
    let dir = std::env::temp_dir().join(format!("vlpr-{ns}"));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let mut daemon = spawn_daemon(&ns, &dir, 10, None);
    let twin = |extra: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_vlpr-twin"))
            .args(["--anatomy", "coronary", "--target", "all", "--trials", "3"])
            .args(["--seed", "10", "--namespace", &ns, "--rate-hz", "0"])
            .args(extra)
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .unwrap()
    };
    let mut first = twin(&["--faults", "random:10:2"]);
    let st = wait_timeout(&mut first, Duration::from_secs(180)).expect("the first twin hung");
    assert!(
        !st.success(),
        "the first twin should have been killed: {st:?}"
    );
    let done = json_lines(&read_all(&mut first))
        .iter()
        .filter(|v| v.get("episode_id").is_some())
        .count();
    assert_eq!(
        done, 8,
        "the plan's first crash moved from episode 9: the test needs another seed"
    );
    std::thread::sleep(Duration::from_millis(600));
    let _ = vlpr_robot::ipc::cleanup_dead_nodes();
    let mut second = twin(&["--skip", "9"]);
    let st = wait_timeout(&mut second, Duration::from_secs(120));
    if st.is_none() {
        let _ = second.kill();
    }
    if wait_timeout(&mut daemon, Duration::from_secs(30)).is_none() {
        terminate(&mut daemon);
    }
    let _ = vlpr_robot::ipc::cleanup_dead_nodes();
    let lines = json_lines(&read_all(&mut daemon));
    let twin_lines = json_lines(&read_all(&mut second));
    let ep = lines
        .iter()
        .find(|v| v["daemon_episode"] == 10)
        .unwrap_or_else(|| panic!("no daemon episode 10: {lines:?}"));
    let t = twin_lines
        .iter()
        .find(|v| v.get("episode_id").is_some())
        .unwrap_or_else(|| panic!("no episode line from the restarted twin: {twin_lines:?}"));
    assert!(
        ep["steps"].as_u64().unwrap() > 5,
        "the restarted twin was not driven: {ep}"
    );
    assert!(
        ep["rejected"].as_u64().unwrap() < 10,
        "the restarted twin's messages were refused: {ep}"
    );
    assert_eq!(
        t["success"], true,
        "restarted twin's episode: {t}; daemon: {ep}"
    );
    let _ = std::fs::remove_dir_all(dir);
}
