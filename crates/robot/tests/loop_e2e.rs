//! The deployed loop end to end: `vlpr-twin` and `vlpr-daemon` as separate processes over iceoryx2,
//! and the MCAP log a killed daemon leaves behind.
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests fail loudly by design

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const POLICY: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../policies/sac-oracle-mixed/policy.safetensors"
);

fn tmpdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("vlpr-robot-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn twin(ns: &str, target: &str, trials: &str) -> Child {
    twin_camera(ns, target, trials, "0", "0")
}

fn twin_camera(ns: &str, target: &str, trials: &str, rate_hz: &str, latency_ms: &str) -> Child {
    Command::new(env!("CARGO_BIN_EXE_vlpr-twin"))
        .args([
            "--namespace",
            ns,
            "--anatomy",
            "coronary",
            "--target",
            target,
            "--trials",
            trials,
        ])
        .args([
            "--seed",
            "1",
            "--rate-hz",
            rate_hz,
            "--latency-ms",
            latency_ms,
        ])
        .stdout(Stdio::piped())
        .spawn()
        .unwrap()
}

fn daemon(ns: &str, dir: &Path, episodes: &str) -> Child {
    daemon_with(ns, dir, episodes, &[])
}

fn daemon_with(ns: &str, dir: &Path, episodes: &str, extra: &[&str]) -> Child {
    Command::new(env!("CARGO_BIN_EXE_vlpr-daemon"))
        .args([
            "--namespace",
            ns,
            "--policy",
            POLICY,
            "--anatomy",
            "coronary",
            "--state",
            "ground-truth",
        ])
        .args(extra)
        .args(["--episodes", episodes, "--mcap-dir"])
        .arg(dir)
        .stdout(Stdio::piped())
        .spawn()
        .unwrap()
}

fn wait_with_timeout(c: &mut Child, t: Duration) -> bool {
    let start = Instant::now();
    while start.elapsed() < t {
        if let Ok(Some(_)) = c.try_wait() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let _ = c.kill();
    let _ = c.wait();
    false
}

fn stdout(c: &mut Child) -> String {
    let mut s = String::new();
    c.stdout.take().unwrap().read_to_string(&mut s).unwrap();
    s
}

/// Messages per topic that can be read from an MCAP file, reading linearly up to the first damaged
/// record (a file cut by a kill has no summary and may end inside a record).
fn readable_messages(path: &Path) -> (Vec<(String, Vec<u8>)>, bool) {
    let bytes = std::fs::read(path).unwrap();
    let mut out = Vec::new();
    let mut clean = true;
    let Ok(stream) = mcap::MessageStream::new(&bytes) else {
        return (out, false);
    };
    for m in stream {
        match m {
            Ok(m) => out.push((m.channel.topic.clone(), m.data.to_vec())),
            Err(_) => {
                clean = false;
                break;
            }
        }
    }
    (out, clean)
}

/// Waits for the twin (`twin_s`) and then the daemon (30 s), and returns the twin's first episode
/// line, the daemon's summary line and both outputs (for assertion messages).
fn finish(
    t: &mut Child,
    d: &mut Child,
    twin_s: u64,
) -> (serde_json::Value, serde_json::Value, String) {
    assert!(
        wait_with_timeout(t, Duration::from_secs(twin_s)),
        "twin did not finish"
    );
    assert!(
        wait_with_timeout(d, Duration::from_secs(30)),
        "daemon did not finish"
    );
    let tw = stdout(t);
    let dm = stdout(d);
    let ep: serde_json::Value = serde_json::from_str(tw.lines().next().unwrap()).unwrap();
    let summary: serde_json::Value = serde_json::from_str(dm.lines().last().unwrap()).unwrap();
    (ep, summary, format!("{tw}\n{dm}"))
}

#[test]
fn twin_and_daemon_run_episodes_over_iceoryx2_and_log_mcap() {
    let ns = format!("test-e2e-{}", std::process::id());
    let dir = tmpdir("e2e");
    let mut d = daemon(&ns, &dir, "1");
    let mut t = twin(&ns, "LCx_distal", "1");
    let (ep, summary, out) = finish(&mut t, &mut d, 60);
    assert_eq!(ep["end"], "Success", "{out}");
    assert_eq!(ep["rejected_commands"], 0);
    assert_eq!(summary["episodes"], 1);
    assert!(summary["steps"].as_u64().unwrap() >= ep["steps"].as_u64().unwrap());
    assert_eq!(summary["rejected"], 0);
    let mcap = PathBuf::from(summary["mcap"][0].as_str().unwrap());
    let (msgs, clean) = readable_messages(&mcap);
    assert!(clean, "a closed log reads to its end");
    for topic in [
        "/camera/image",
        "/perception/tip",
        "/scene",
        "/robot/state",
        "/control/step",
        "/daemon/events",
    ] {
        assert!(msgs.iter().any(|(t, _)| t == topic), "no {topic}");
    }
    let steps: Vec<serde_json::Value> = msgs
        .iter()
        .filter(|(t, _)| t == "/control/step")
        .map(|(_, d)| serde_json::from_slice(d).unwrap())
        .collect();
    assert_eq!(steps.len() as u64, ep["steps"].as_u64().unwrap());
    let state: serde_json::Value =
        serde_json::from_slice(&msgs.iter().find(|(t, _)| t == "/robot/state").unwrap().1).unwrap();
    for k in ["t_ns", "gripper_closed", "insertion_mm", "rotation_deg"] {
        assert!(state.get(k).is_some(), "/robot/state lacks {k}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_camera_latency_longer_than_two_frame_periods_is_pipelined() {
    // 30 fps with 80 ms from exposure to publication: two or three frames are in flight at any
    // time. The twin keeps executing commands while they are (a delay line, not a blocking wait),
    // the daemon matches the privileged truth to each frame by index and acts only on frames
    // captured after the last motion ended (stop and look), so the episode runs as in lockstep.
    let ns = format!("test-lat-{}", std::process::id());
    let dir = tmpdir("lat");
    // The watchdog's windows widened: the test is about the pipeline, and on a loaded 2-core CI
    // machine (this test runs beside the others) late wake-ups would otherwise hold the loop.
    let safety = dir.join("safety.toml");
    std::fs::write(
        &safety,
        "[watchdog]\nframe_stale_periods = 30\nstate_stale_periods = 30\nheartbeat_timeout_periods = 60\n",
    )
    .unwrap();
    let safety = safety.to_str().unwrap().to_string();
    let mut d = daemon_with(
        &ns,
        &dir,
        "1",
        &[
            "--period-ms",
            "33.333",
            "--camera-latency-ms",
            "80",
            "--safety",
            &safety,
        ],
    );
    let mut t = twin_camera(&ns, "LCx_distal", "1", "30", "80");
    let (ep, summary, out) = finish(&mut t, &mut d, 120);
    assert_eq!(ep["end"], "Success", "{out}");
    // At most the start-up hold (a command sent before the first frame arrived).
    assert!(ep["holds"].as_u64().unwrap() <= 1, "{out}");
    let skipped = summary["frames_skipped"].as_u64().unwrap();
    let steps = ep["steps"].as_u64().unwrap();
    assert!(
        skipped >= steps,
        "frames in flight during each motion are skipped: {skipped} skipped, {steps} steps"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_killed_daemon_leaves_a_log_readable_up_to_its_last_chunk() {
    let ns = format!("test-kill-{}", std::process::id());
    let dir = tmpdir("kill");
    let mut d = daemon(&ns, &dir, "0");
    let mut t = twin(&ns, "LAD_distal", "1");
    // Wait until the daemon has logged a few steps.
    let file = dir.join("ep0001.mcap");
    let start = Instant::now();
    loop {
        let n = std::fs::metadata(&file).map(|m| m.len()).unwrap_or(0);
        if n > 1_500_000 || start.elapsed() > Duration::from_secs(60) {
            break;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    d.kill().unwrap(); // SIGKILL: no destructor, no summary
    let _ = d.wait();
    let _ = t.kill();
    let _ = t.wait();
    let (msgs, _clean) = readable_messages(&file);
    let steps: Vec<u64> = msgs
        .iter()
        .filter(|(t, _)| t == "/control/step")
        .map(|(_, d)| {
            serde_json::from_slice::<serde_json::Value>(d).unwrap()["step"]
                .as_u64()
                .unwrap()
        })
        .collect();
    assert!(steps.len() >= 3, "only {} steps readable", steps.len());
    // Nothing is lost before the kill: the readable steps are 1, 2, ... without a gap.
    for (i, s) in steps.iter().enumerate() {
        assert_eq!(*s, i as u64 + 1);
    }
    assert!(msgs.iter().any(|(t, _)| t == "/camera/image"));
    let (cleaned, failed) = vlpr_robot::ipc::cleanup_dead_nodes().unwrap();
    assert_eq!(failed, 0, "{cleaned} cleaned");
    let _ = std::fs::remove_dir_all(&dir);
}
