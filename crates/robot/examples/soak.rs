//! Soak run: many deployed episodes with random faults, the twin and the daemon as processes.
//!
//! `cargo run --release -p vlpr-robot --example soak -- --episodes 1000 --seed 1 [--policy P]
//!  [--anatomy coronary] [--faults-per-episode 2] [--period-ms 50] [--out DIR] [--state ground-truth]
//!  [--keep-mcap]`
//!
//! One daemon runs for the whole soak; twins run the episodes (lockstep camera) with
//! `--faults random:SEED:COUNT`, the daemon with the same plan (it injects `nan_policy` and labels its
//! holds). A `driver_crash` kills the twin: the soak waits for the daemon's hold, cleans the dead
//! node's iceoryx2 resources and starts a new twin that skips the episodes already run. Every MCAP
//! log is read back completely (then deleted, to bound disk use, unless `--keep-mcap`). The daemon's and the twins'
//! resident memory is sampled from `/proc`. Prints a progress line every 50 episodes and a summary
//! JSON line last (also written to `DIR/summary.json`; every daemon and twin episode line goes to
//! `DIR/episodes.jsonl`).
//!
//! Faults are counted against what the twin reports it injected (its episode line, the evaluation's
//! ground truth): a scheduled fault whose episode ended before it took effect is not counted, and
//! one the twin injected but the daemon never reported counts as undetected. `nan_policy` (the
//! daemon injects it) and `driver_crash` (the twin dies) are taken from the daemon's report. A
//! fault counts as detected only when the daemon recorded a detection of it (`detected` in its
//! report). The summary has the figures per kind.

use anyhow::{Context, Result, bail};
use std::collections::BTreeMap;
use std::io::{BufRead, BufReader, Write};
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
    keep_mcap: bool,
}

const USAGE: &str = "usage: soak [--episodes 1000] [--seed 1] [--policy P] [--anatomy coronary] \
[--faults-per-episode 2] [--period-ms 50] [--out DIR] [--state ground-truth|perception] [--keep-mcap]";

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
        keep_mcap: false,
    };
    let mut it = std::env::args().skip(1);
    while let Some(k) = it.next() {
        let mut v = || it.next().with_context(|| format!("{k} needs a value"));
        match k.as_str() {
            "-h" | "--help" => {
                println!("{USAGE}");
                std::process::exit(0);
            }
            "--episodes" => a.episodes = v()?.parse()?,
            "--seed" => a.seed = v()?.parse()?,
            "--policy" => a.policy = PathBuf::from(v()?),
            "--anatomy" => a.anatomy = v()?,
            "--faults-per-episode" => a.faults_per_episode = v()?.parse()?,
            "--period-ms" => a.period_ms = v()?.parse()?,
            "--out" => a.out = PathBuf::from(v()?),
            "--state" => a.state = v()?,
            "--keep-mcap" => a.keep_mcap = true,
            other => bail!("unknown argument {other:?}\n{USAGE}"),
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
    let mut daemon_lines: BTreeMap<u64, serde_json::Value> = BTreeMap::new();
    let mut twin_lines: BTreeMap<u64, serde_json::Value> = BTreeMap::new();
    let mut log = std::io::BufWriter::new(std::fs::File::create(a.out.join("episodes.jsonl"))?);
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
                    if let Some(id) = v.get("episode_id").and_then(serde_json::Value::as_u64) {
                        done_twin += 1;
                        if v["success"] == true {
                            successes += 1;
                        }
                        writeln!(log, "{}", serde_json::json!({"twin": &v}))?;
                        twin_lines.insert(id, v);
                    }
                    continue;
                }
                let Some(id) = v.get("daemon_episode").and_then(serde_json::Value::as_u64) else {
                    continue;
                };
                writeln!(log, "{}", serde_json::json!({"daemon": &v}))?;
                daemon_lines.insert(id, v.clone());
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
                    if !a.keep_mcap {
                        let _ = std::fs::remove_file(p);
                    }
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
            && let Some(id) = v.get("daemon_episode").and_then(serde_json::Value::as_u64)
        {
            writeln!(log, "{}", serde_json::json!({"daemon": &v}))?;
            daemon_lines.insert(id, v.clone());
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
                if !a.keep_mcap {
                    let _ = std::fs::remove_file(p);
                }
            }
        }
    }
    let daemon_rss_end = rss_kib(daemon.id());
    let _ = Command::new("kill")
        .args(["-TERM", &daemon.id().to_string()])
        .status();
    let daemon_status = daemon.wait()?;
    log.flush()?;
    let per_kind = per_kind_figures(&daemon_lines, &twin_lines);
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
        "command": std::env::args().collect::<Vec<_>>().join(" "),
        "per_kind": per_kind,
    });
    std::fs::write(
        a.out.join("summary.json"),
        serde_json::to_string_pretty(&summary)?,
    )?;
    println!("{summary}");
    Ok(())
}

/// One injected fault, as counted.
struct Counted {
    kind: String,
    detected: bool,
    reason: Option<String>,
    tts_ms: Option<f64>,
    motion_mm: f64,
    commanded_mm: f64,
    example: String,
}

/// Joins the daemon's fault reports with the twin's record of what it injected; returns the
/// figures per kind and in total.
fn per_kind_figures(
    daemon: &BTreeMap<u64, serde_json::Value>,
    twin: &BTreeMap<u64, serde_json::Value>,
) -> serde_json::Value {
    let mut counted: Vec<Counted> = Vec::new();
    let mut not_injected = 0usize;
    let mut credited_not_injected: Vec<String> = Vec::new();
    let daemon_only = |k: &str| k == "nan_policy" || k == "driver_crash";
    for (id, d) in daemon {
        let reports: Vec<&serde_json::Value> =
            d["faults"].as_array().into_iter().flatten().collect();
        let injected: Vec<&serde_json::Value> = twin
            .get(id)
            .and_then(|t| t["faults"].as_array())
            .into_iter()
            .flatten()
            .collect();
        let twin_seen = twin.contains_key(id);
        // The twin's injected driver crash (it died without its line): nothing scheduled after it
        // was injected.
        let crash_at = if twin_seen {
            None
        } else {
            reports
                .iter()
                .filter(|r| r["kind"] == "driver_crash")
                .filter_map(|r| r["at_step"].as_u64())
                .min()
        };
        for r in &reports {
            let kind = r["kind"].as_str().unwrap_or("").to_string();
            let at = r["at_step"].as_u64();
            let example = format!("ep {id} {kind} at {}", at.unwrap_or(0));
            if let (Some(c), Some(a)) = (crash_at, at)
                && a > c
            {
                if r["detected"] == true {
                    credited_not_injected.push(example);
                } else {
                    not_injected += 1;
                }
                continue;
            }
            if !daemon_only(&kind) && twin_seen {
                let inj = injected.iter().find(|f| {
                    f["kind"].as_str() == Some(kind.as_str()) && f["at_step"].as_u64() == at
                });
                if !inj.is_some_and(|f| f["injected"] == true) {
                    if r["detected"] == true {
                        credited_not_injected.push(example);
                    } else {
                        not_injected += 1;
                    }
                    continue;
                }
            }
            counted.push(Counted {
                kind,
                detected: r["detected"] == true,
                reason: r["reason"].as_str().map(str::to_string),
                tts_ms: r["time_to_safe_ms"].as_f64(),
                motion_mm: r["motion_after_fault_mm"].as_f64().unwrap_or(0.0),
                commanded_mm: r["commanded_after_fault_mm"].as_f64().unwrap_or(0.0),
                example,
            });
        }
        // Injected by the twin, never reported by the daemon: undetected.
        for f in &injected {
            if f["injected"] != true {
                continue;
            }
            let kind = f["kind"].as_str().unwrap_or("");
            let at = f["at_step"].as_u64();
            let reported = reports
                .iter()
                .any(|r| r["kind"].as_str() == Some(kind) && r["at_step"].as_u64() == at);
            if !reported {
                counted.push(Counted {
                    kind: kind.to_string(),
                    detected: false,
                    reason: None,
                    tts_ms: None,
                    motion_mm: 0.0,
                    commanded_mm: 0.0,
                    example: format!("ep {id} {kind} at {} (not reported)", at.unwrap_or(0)),
                });
            }
        }
    }
    let mut kinds: BTreeMap<String, serde_json::Value> = BTreeMap::new();
    let names: std::collections::BTreeSet<String> =
        counted.iter().map(|c| c.kind.clone()).collect();
    for k in names {
        let of: Vec<&Counted> = counted.iter().filter(|c| c.kind == k).collect();
        let mut reasons: BTreeMap<String, usize> = BTreeMap::new();
        for c in &of {
            if let Some(r) = &c.reason {
                *reasons.entry(r.clone()).or_default() += 1;
            }
        }
        let mut tts: Vec<f64> = of.iter().filter_map(|c| c.tts_ms).collect();
        tts.sort_by(f64::total_cmp);
        let q = |p: f64| -> Option<f64> {
            if tts.is_empty() {
                None
            } else {
                tts.get(((tts.len() - 1) as f64 * p).round() as usize)
                    .copied()
            }
        };
        kinds.insert(
            k.clone(),
            serde_json::json!({
                "faults": of.len(),
                "detected": of.iter().filter(|c| c.detected).count(),
                "reasons": reasons,
                "time_to_safe_ms_median": q(0.5),
                "time_to_safe_ms_max": q(1.0),
                "motion_after_fault_mm_max": of.iter().map(|c| c.motion_mm).fold(0.0, f64::max),
                "commanded_after_fault_mm_max": of.iter().map(|c| c.commanded_mm).fold(0.0, f64::max),
                "undetected": of.iter().filter(|c| !c.detected).map(|c| c.example.clone()).take(10).collect::<Vec<_>>(),
            }),
        );
    }
    serde_json::json!({
        "faults": counted.len(),
        "detected": counted.iter().filter(|c| c.detected).count(),
        "motion_after_fault_mm_max": counted.iter().map(|c| c.motion_mm).fold(0.0, f64::max),
        "commanded_after_fault_mm_max": counted.iter().map(|c| c.commanded_mm).fold(0.0, f64::max),
        "time_to_safe_ms_max": counted.iter().filter_map(|c| c.tts_ms).fold(0.0, f64::max),
        "scheduled_not_injected": not_injected,
        "credited_but_not_injected": credited_not_injected,
        "kinds": kinds,
    })
}
