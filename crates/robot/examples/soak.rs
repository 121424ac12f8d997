//! Soak run: many deployed episodes with random faults, the twin and the daemon as processes.
//!
//! `cargo run --release -p vlpr-robot --example soak -- --episodes 1000 --seed 1 [--policy P]
//!  [--anatomy coronary] [--faults-per-episode 2] [--period-ms 50] [--out DIR] [--state ground-truth]`
//!
//! One daemon runs for the whole soak; twins run the episodes (lockstep camera) with
//! `--faults random:SEED:COUNT`, the daemon with the same plan (it injects `nan_policy` and labels its
//! holds). A `driver_crash` kills the twin: the soak waits for the daemon's hold, cleans the dead
//! node's iceoryx2 resources and starts a new twin that skips the episodes already run. Every MCAP
//! log is read back completely (then deleted, to bound disk use). The daemon's and the twins'
//! resident memory is sampled from `/proc`. Prints a progress line every 50 episodes and a summary
//! JSON line last.

use anyhow::{Context, Result, bail};
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

fn rss_kib(pid: u32) -> Option<u64> {
    let s = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    s.lines()
        .find(|l| l.starts_with("VmRSS:"))
        .and_then(|l| l.split_whitespace().nth(1))
        .and_then(|v| v.parse().ok())
}

fn check_mcap(path: &Path) -> Result<usize> {
    let bytes = std::fs::read(path).with_context(|| format!("{}", path.display()))?;
    let mut n = 0;
    for m in mcap::MessageStream::new(&bytes)? {
        m.with_context(|| format!("{}: message {n}", path.display()))?;
        n += 1;
    }
    Ok(n)
}

fn spawn_lines(child: &mut Child, tx: mpsc::Sender<(bool, String)>, is_daemon: bool) -> Result<()> {
    let out = child.stdout.take().context("no stdout")?;
    std::thread::spawn(move || {
        for line in BufReader::new(out).lines().map_while(Result::ok) {
            if tx.send((is_daemon, line)).is_err() {
                break;
            }
        }
    });
    Ok(())
}

struct Args {
    episodes: usize,
    seed: u64,
    policy: PathBuf,
    anatomy: String,
    faults_per_episode: usize,
    period_ms: f64,
    out: PathBuf,
    state: String,
}

fn parse() -> Result<Args> {
    let mut a = Args {
        episodes: 1000,
        seed: 1,
        policy: PathBuf::from("policies/sac-oracle-mixed/policy.safetensors"),
        anatomy: "coronary".into(),
        faults_per_episode: 2,
        period_ms: 50.0,
        out: PathBuf::from("out/soak"),
        state: "ground-truth".into(),
    };
    let mut it = std::env::args().skip(1);
    while let Some(k) = it.next() {
        let mut v = || it.next().with_context(|| format!("{k} needs a value"));
        match k.as_str() {
            "--episodes" => a.episodes = v()?.parse()?,
            "--seed" => a.seed = v()?.parse()?,
            "--policy" => a.policy = PathBuf::from(v()?),
            "--anatomy" => a.anatomy = v()?,
            "--faults-per-episode" => a.faults_per_episode = v()?.parse()?,
            "--period-ms" => a.period_ms = v()?.parse()?,
            "--out" => a.out = PathBuf::from(v()?),
            "--state" => a.state = v()?,
            other => bail!("unknown argument {other:?}"),
        }
    }
    Ok(a)
}

fn main() -> Result<()> {
    let a = parse()?;
    let bin = std::env::current_exe()?
        .parent()
        .and_then(Path::parent)
        .context("binary folder")?
        .to_path_buf();
    let daemon_bin = bin.join("vlpr-daemon");
    let twin_bin = bin.join("vlpr-twin");
    let ns = format!("soak-{}", std::process::id());
    let mcap_dir = a.out.join("mcap");
    std::fs::create_dir_all(&mcap_dir)?;
    let plan = format!("random:{}:{}", a.seed, a.faults_per_episode);
    let anatomy = vlpr_robot::daemon::load_anatomy(&a.anatomy)?;
    let n_targets = anatomy.targets.len().max(1);
    let trials = a.episodes.div_ceil(n_targets);
    let total = trials * n_targets;
    let (tx, rx) = mpsc::channel::<(bool, String)>();
    let mut daemon = Command::new(&daemon_bin)
        .arg("--policy")
        .arg(&a.policy)
        .args([
            "--anatomy",
            &a.anatomy,
            "--state",
            &a.state,
            "--namespace",
            &ns,
        ])
        .arg("--mcap-dir")
        .arg(&mcap_dir)
        .args([
            "--log-frames-every",
            "1000",
            "--period-ms",
            &a.period_ms.to_string(),
        ])
        .args(["--faults", &plan])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .context("starting vlpr-daemon")?;
    spawn_lines(&mut daemon, tx.clone(), true)?;
    std::thread::sleep(Duration::from_millis(500));
    let started = Instant::now();
    let mut done_twin = 0usize; // episodes the twins finished or that died with their twin
    let mut daemon_eps = 0usize;
    let mut crashes = 0usize;
    let mut faults_total = 0usize;
    let mut detected = 0usize;
    let mut undetected: Vec<String> = Vec::new();
    let mut max_tts = 0.0f64;
    let mut max_motion = 0.0f64;
    let mut mcap_ok = 0usize;
    let mut mcap_bad: Vec<String> = Vec::new();
    let mut successes = 0usize;
    let mut daemon_rss: Vec<(usize, u64)> = Vec::new();
    let mut twin_rss_max = 0u64;
    let mut twin_restarts = 0usize;
    while done_twin < total {
        let mut twin = Command::new(&twin_bin)
            .args(["--anatomy", &a.anatomy, "--target", "all"])
            .args([
                "--trials",
                &trials.to_string(),
                "--seed",
                &a.seed.to_string(),
            ])
            .args(["--namespace", &ns, "--rate-hz", "0", "--faults", &plan])
            .args(["--skip", &done_twin.to_string()])
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .context("starting vlpr-twin")?;
        spawn_lines(&mut twin, tx.clone(), false)?;
        let twin_pid = twin.id();
        let mut last_sample = Instant::now();
        let status = loop {
            if let Some(st) = twin.try_wait()? {
                break st;
            }
            while let Ok((is_daemon, line)) = rx.recv_timeout(Duration::from_millis(50)) {
                let Ok(v) = serde_json::from_str::<serde_json::Value>(&line) else {
                    continue;
                };
                if !is_daemon {
                    if v.get("episode_id").is_some() {
                        done_twin += 1;
                        if v["success"] == true {
                            successes += 1;
                        }
                    }
                    continue;
                }
                if v.get("daemon_episode").is_none() {
                    continue;
                }
                daemon_eps += 1;
                for f in v["faults"].as_array().into_iter().flatten() {
                    faults_total += 1;
                    if f["detected"] == true {
                        detected += 1;
                    } else if undetected.len() < 20 {
                        undetected.push(format!(
                            "ep {} {} at {}",
                            v["daemon_episode"], f["kind"], f["at_step"]
                        ));
                    }
                    max_tts = max_tts.max(f["time_to_safe_ms"].as_f64().unwrap_or(0.0));
                    max_motion = max_motion.max(f["motion_after_fault_mm"].as_f64().unwrap_or(0.0));
                }
                if let Some(p) = v["mcap"].as_str() {
                    match check_mcap(Path::new(p)) {
                        Ok(_) => mcap_ok += 1,
                        Err(e) => mcap_bad.push(e.to_string()),
                    }
                    let _ = std::fs::remove_file(p);
                }
                if daemon_eps.is_multiple_of(50) {
                    println!(
                        "{}",
                        serde_json::json!({"progress_episodes": daemon_eps, "wall_s": started.elapsed().as_secs_f64(),
                            "daemon_rss_kib": rss_kib(daemon.id()), "faults": faults_total, "detected": detected})
                    );
                }
            }
            if last_sample.elapsed() >= Duration::from_secs(2) {
                last_sample = Instant::now();
                if let Some(r) = rss_kib(daemon.id()) {
                    daemon_rss.push((daemon_eps, r));
                }
                twin_rss_max = twin_rss_max.max(rss_kib(twin_pid).unwrap_or(0));
            }
            if let Some(st) = daemon.try_wait()? {
                bail!("the daemon exited during the soak: {st:?}");
            }
        };
        if !status.success() {
            // The twin was killed by an injected driver crash: its episode ended with it.
            crashes += 1;
            done_twin += 1;
            twin_restarts += 1;
            std::thread::sleep(Duration::from_millis((a.period_ms * 6.0) as u64 + 200));
            let _ = vlpr_robot::ipc::cleanup_dead_nodes();
        }
    }
    // Let the daemon finish its last episode line, then stop it.
    let t_end = Instant::now();
    while daemon_eps < total && t_end.elapsed() < Duration::from_secs(10) {
        if let Ok((true, line)) = rx.recv_timeout(Duration::from_millis(100))
            && let Ok(v) = serde_json::from_str::<serde_json::Value>(&line)
            && v.get("daemon_episode").is_some()
        {
            daemon_eps += 1;
            for f in v["faults"].as_array().into_iter().flatten() {
                faults_total += 1;
                if f["detected"] == true {
                    detected += 1;
                }
            }
            if let Some(p) = v["mcap"].as_str() {
                match check_mcap(Path::new(p)) {
                    Ok(_) => mcap_ok += 1,
                    Err(e) => mcap_bad.push(e.to_string()),
                }
                let _ = std::fs::remove_file(p);
            }
        }
    }
    let daemon_rss_end = rss_kib(daemon.id());
    let _ = Command::new("kill")
        .args(["-TERM", &daemon.id().to_string()])
        .status();
    let daemon_status = daemon.wait()?;
    let first = daemon_rss
        .iter()
        .find(|(e, _)| *e >= 20)
        .or(daemon_rss.first())
        .map(|x| x.1);
    let summary = serde_json::json!({
        "episodes": total,
        "daemon_episodes": daemon_eps,
        "twin_successes": successes,
        "driver_crashes": crashes,
        "twin_restarts": twin_restarts,
        "faults": faults_total,
        "detected": detected,
        "undetected_examples": undetected,
        "time_to_safe_ms_max": max_tts,
        "motion_after_fault_mm_max": max_motion,
        "mcap_readable": mcap_ok,
        "mcap_unreadable": mcap_bad,
        "daemon_rss_kib_after_20_episodes": first,
        "daemon_rss_kib_end": daemon_rss_end,
        "daemon_rss_kib_max": daemon_rss.iter().map(|x| x.1).max(),
        "twin_rss_kib_max": twin_rss_max,
        "daemon_exit_ok": daemon_status.success(),
        "wall_s": started.elapsed().as_secs_f64(),
        "period_ms": a.period_ms,
        "state": a.state,
        "faults_plan": plan,
    });
    println!("{summary}");
    Ok(())
}
