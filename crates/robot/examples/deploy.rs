//! One-command deployment: the twin and the daemon as separate processes talking over iceoryx2.
//!
//! `cargo run --release -p vlpr-robot --example deploy -- --policy P --anatomy A --target all
//!  --trials N --seed S [--state perception|ground-truth] [--twin-config F] [--mcap-dir DIR]
//!  [--rate-hz R] [--latency-ms L] [--log-frames-every K] [--faults FILE.toml|random:SEED[:N]]
//!  [--safety FILE.toml] [--registration FILE.toml] [--realtime PRIORITY] [--json]`
//!
//! `--safety` hands the daemon its safety config (the QP filter, watchdog and grip-slip thresholds,
//! `vlpr_robot::safety::SafetyConfig`, as `vlpr-daemon --safety`); without it the daemon's defaults.
//! `--registration` hands it the lift's constants (`vlpr_perception::RegistrationConfig`: the roll
//! filter, the tip-shape prior; as `vlpr-daemon --registration`). Both files are checked before any
//! process starts. `--realtime P` runs the daemon's loop under `SCHED_FIFO` at priority P (default 10;
//! 0 keeps the normal policy; refused without privilege, when the daemon says so and runs on:
//! `vlpr_robot::rt`).
//!
//! With `--faults`, the twin and the daemon inject the scheduled faults in every episode (see
//! `vlpr_robot::faults`); a `driver_crash` kills the twin, which is restarted for the remaining
//! episodes. The summary then also has `control_period_ms`, `faults` (one entry per fault the
//! episode reached: `kind`, `at_step`, `detected`, `reason`, `time_to_safe_ms`,
//! `motion_after_fault_mm`, `commanded_after_fault_mm`; definitions in `docs/safety.md`) and
//! `mcap_readable` (logs read back completely after the run, out of `mcap_logs`).
//!
//! Prints one JSON line per episode (the twin's outcome joined with the daemon's latency for it)
//! and, last, a summary: `anatomy`, `trials`, `successes`, `steps_mean`, `steps_std` (over the
//! successful episodes, as the expert example), `latency_ms_p50`, `latency_ms_p99` (frame received
//! to command sent, every step), `mcap` (the log paths), and the per-stage latencies, control
//! rate and CPU per frame of both processes. Output is JSON lines with or without `--json`.
//!
//! The two processes are this executable run again with `twin` / `daemon` as first argument (so
//! that `cargo run --example deploy` needs no other build step). Every exit path stops both
//! children and removes the iceoryx2 resources of any process that died (`cleanup_dead_nodes`);
//! each run uses its own iceoryx2 namespace.

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};
use vlpr_robot::twin::TwinConfig;

fn usage() -> &'static str {
    "usage: deploy --policy P --anatomy A [--target all|NAME] [--trials N] [--seed S] \
[--state perception|ground-truth] [--twin-config F] [--mcap-dir DIR] [--rate-hz R] [--latency-ms L] \
[--log-frames-every K] [--timeout-s T] [--faults FILE.toml|random:SEED[:N]] [--safety FILE.toml] [--registration FILE.toml] [--realtime PRIORITY] [--json]"
}

enum Line {
    Twin(String),
    Daemon(String),
    TwinEof,
    DaemonEof,
}

/// Kills a child still running and reaps it.
fn stop(child: &mut Child) {
    if let Ok(None) = child.try_wait() {
        // SIGTERM first (the child drops its iceoryx2 ports), SIGKILL if it lingers.
        let _ = Command::new("kill")
            .arg("-TERM")
            .arg(child.id().to_string())
            .status();
        let t = Instant::now();
        while t.elapsed() < Duration::from_secs(2) {
            if let Ok(Some(_)) = child.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = child.kill();
    }
    let _ = child.wait();
}

struct Children {
    twin: Option<Child>,
    daemon: Option<Child>,
}

impl Drop for Children {
    fn drop(&mut self) {
        for c in [self.twin.as_mut(), self.daemon.as_mut()]
            .into_iter()
            .flatten()
        {
            stop(c);
        }
        if let Err(e) = vlpr_robot::ipc::cleanup_dead_nodes() {
            eprintln!("deploy: iceoryx2 cleanup: {e}");
        }
    }
}

fn pipe(child: &mut Child, tx: mpsc::Sender<Line>, twin: bool) {
    if let Some(out) = child.stdout.take() {
        std::thread::spawn(move || {
            for line in BufReader::new(out).lines().map_while(Result::ok) {
                let l = if twin {
                    Line::Twin(line)
                } else {
                    Line::Daemon(line)
                };
                if tx.send(l).is_err() {
                    return;
                }
            }
            let _ = tx.send(if twin { Line::TwinEof } else { Line::DaemonEof });
        });
    }
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match args.first().map(String::as_str) {
        Some("twin") => return vlpr_robot::twin::cli_main(args[1..].to_vec()),
        Some("daemon") => return vlpr_robot::daemon::cli_main(args[1..].to_vec()),
        _ => {}
    }
    let mut policy = None;
    let mut anatomy = None;
    let mut target = None;
    let mut trials = None;
    let mut seed = None;
    let mut state = String::from("perception");
    let mut twin_config = None;
    let mut safety: Option<std::path::PathBuf> = None;
    let mut registration: Option<std::path::PathBuf> = None;
    let mut realtime = String::from("10");
    let mut mcap_dir = String::from("out/deploy");
    let mut rate = None;
    let mut latency = None;
    let mut frames_every = String::from("1");
    let mut timeout_s = 1800.0f64;
    let mut faults = vlpr_robot::faults::FaultPlan::None;
    let mut it = args.into_iter();
    while let Some(a) = it.next() {
        let mut val = || {
            it.next()
                .ok_or_else(|| anyhow::anyhow!("{a} needs a value\n{}", usage()))
        };
        match a.as_str() {
            "--policy" => policy = Some(val()?),
            "--anatomy" => anatomy = Some(val()?),
            "--target" => target = Some(val()?),
            "--trials" => trials = Some(val()?.parse::<usize>()?),
            "--seed" => seed = Some(val()?.parse::<u64>()?),
            "--state" => state = val()?,
            "--twin-config" => twin_config = Some(val()?),
            "--mcap-dir" => mcap_dir = val()?,
            "--rate-hz" => rate = Some(val()?),
            "--latency-ms" => latency = Some(val()?),
            "--log-frames-every" => frames_every = val()?,
            "--timeout-s" => timeout_s = val()?.parse()?,
            "--faults" => faults = vlpr_robot::faults::FaultPlan::parse(&val()?)?,
            "--safety" => {
                let p = std::path::PathBuf::from(val()?);
                // Checked here, so a bad file is reported before any process starts.
                vlpr_robot::safety::monitor::SafetyConfig::from_file(&p)?;
                safety = Some(p);
            }
            "--realtime" => {
                let v = val()?;
                if !v.parse::<i32>().is_ok_and(|p| (0..=99).contains(&p)) {
                    anyhow::bail!("--realtime wants a priority in [0, 99] (0: off), got {v:?}");
                }
                realtime = v;
            }
            "--registration" => {
                let p = std::path::PathBuf::from(val()?);
                vlpr_perception::RegistrationConfig::from_file(&p)?;
                registration = Some(p);
            }
            "--json" => {}
            "-h" | "--help" => {
                println!("{}", usage());
                return Ok(());
            }
            other => anyhow::bail!("unknown argument {other:?}\n{}", usage()),
        }
    }
    let policy = policy.ok_or_else(|| anyhow::anyhow!("--policy is required\n{}", usage()))?;
    state.parse::<vlpr_robot::daemon::StateSource>()?;
    // The twin's config, with the command line on top.
    let mut cfg = match &twin_config {
        Some(p) => TwinConfig::from_file(p)?,
        None => TwinConfig::default(),
    };
    if let Some(a) = anatomy {
        cfg.anatomy = a;
    }
    if let Some(t) = target {
        cfg.target = t;
    }
    if let Some(n) = trials {
        cfg.trials = n;
    }
    if let Some(s) = seed {
        cfg.seed = s;
    }
    if let Some(r) = &rate {
        cfg.camera.rate_hz = r.parse()?;
    }
    if let Some(l) = &latency {
        cfg.camera.latency_ms = l.parse()?;
    }
    let nanos = vlpr_robot::protocol::now_ns() % 1_000_000_000;
    cfg.namespace = format!("deploy-{}-{nanos}", std::process::id());
    cfg.validate("<deploy>")?;
    let nominal = vlpr_robot::daemon::load_anatomy(&cfg.anatomy)?;
    let n_targets = if cfg.target == "all" {
        nominal.targets.len()
    } else {
        usize::from(nominal.target_index(&cfg.target).is_some())
    };
    if n_targets == 0 {
        anyhow::bail!("no target {:?} in {}", cfg.target, nominal.name);
    }
    let episodes = n_targets * cfg.trials;
    // The twin reads its whole config from a file written for this run.
    let run_dir = std::env::temp_dir().join(format!("vlpr-deploy-{}", cfg.namespace));
    std::fs::create_dir_all(&run_dir)?;
    let twin_toml = run_dir.join("twin.toml");
    std::fs::write(&twin_toml, toml::to_string(&cfg)?)?;
    let camera_toml = run_dir.join("camera.toml");
    std::fs::write(&camera_toml, toml::to_string(&cfg.render)?)?;
    let exe = std::env::current_exe()?;
    let faults_arg = faults.to_arg(&run_dir)?;
    // The control period is the camera's frame period (lockstep: a nominal 50 ms).
    let period_ms = if cfg.camera.rate_hz > 0.0 {
        1000.0 / cfg.camera.rate_hz
    } else {
        50.0
    };
    let prefix = format!("{}-{}-s{}-", nominal.name, state, cfg.seed);
    let (tx, rx) = mpsc::channel();
    let mut children = Children {
        twin: None,
        daemon: None,
    };
    let mut daemon = Command::new(&exe)
        .args([
            "daemon",
            "--policy",
            &policy,
            "--anatomy",
            &cfg.anatomy,
            "--state",
            &state,
        ])
        .args([
            "--namespace",
            &cfg.namespace,
            "--mcap-dir",
            &mcap_dir,
            "--mcap-prefix",
            &prefix,
        ])
        .args([
            "--episodes",
            &episodes.to_string(),
            "--log-frames-every",
            &frames_every,
        ])
        .args(["--travel-mm", &cfg.robot.travel_mm.to_string()])
        .args(["--period-ms", &period_ms.to_string()])
        // The camera's nominal latency, a device figure like its rate: the watchdog's frame
        // freshness window is the latency plus k periods.
        .args(["--camera-latency-ms", &cfg.camera.latency_ms.to_string()])
        .args(
            faults_arg
                .as_ref()
                .map(|f| ["--faults", f.as_str()])
                .into_iter()
                .flatten(),
        )
        .args(
            safety
                .as_ref()
                .map(|p| [std::ffi::OsStr::new("--safety"), p.as_os_str()])
                .into_iter()
                .flatten(),
        )
        .args(["--realtime", realtime.as_str()])
        .args(
            registration
                .as_ref()
                .map(|p| [std::ffi::OsStr::new("--registration"), p.as_os_str()])
                .into_iter()
                .flatten(),
        )
        .arg("--camera")
        .arg(&camera_toml)
        .stdout(Stdio::piped())
        .spawn()?;
    pipe(&mut daemon, tx.clone(), false);
    children.daemon = Some(daemon);
    let spawn_twin = |skip: usize| -> std::io::Result<Child> {
        Command::new(&exe)
            .arg("twin")
            .arg("--config")
            .arg(&twin_toml)
            .args(
                faults_arg
                    .as_ref()
                    .map(|f| ["--faults", f.as_str()])
                    .into_iter()
                    .flatten(),
            )
            .args(["--skip", &skip.to_string()])
            .stdout(Stdio::piped())
            .spawn()
    };
    let mut twin = spawn_twin(0)?;
    pipe(&mut twin, tx.clone(), true);
    children.twin = Some(twin);
    let mut crashed: Vec<u64> = Vec::new();

    let started = Instant::now();
    let mut daemon_eps: BTreeMap<u64, serde_json::Value> = BTreeMap::new();
    let mut outcomes: Vec<serde_json::Value> = Vec::new();
    let mut pending: Vec<serde_json::Value> = Vec::new();
    let mut twin_summary = None;
    let mut daemon_summary = None;
    let (mut twin_done, mut daemon_done) = (false, false);
    let flush = |pending: &mut Vec<serde_json::Value>,
                 daemon_eps: &BTreeMap<u64, serde_json::Value>,
                 force: bool| {
        pending.retain(|o| {
            let id = o
                .get("episode_id")
                .and_then(serde_json::Value::as_u64)
                .unwrap_or(0);
            match daemon_eps.get(&id) {
                Some(d) => {
                    let mut o = o.clone();
                    for k in [
                        "latency_ms_p50",
                        "latency_ms_p99",
                        "mcap",
                        "rejected",
                        "faults",
                        "holds",
                    ] {
                        if let (Some(m), Some(v)) = (o.as_object_mut(), d.get(k)) {
                            m.insert(k.into(), v.clone());
                        }
                    }
                    println!("{o}");
                    false
                }
                None if force => {
                    println!("{o}");
                    false
                }
                None => true,
            }
        });
    };
    while !(twin_done && daemon_done) {
        if started.elapsed().as_secs_f64() > timeout_s {
            anyhow::bail!("deploy: timeout after {timeout_s} s");
        }
        let Ok(line) = rx.recv_timeout(Duration::from_millis(200)) else {
            // A child that died without closing its output.
            for (c, name) in [
                (&mut children.twin, "twin"),
                (&mut children.daemon, "daemon"),
            ] {
                if let Some(ch) = c.as_mut()
                    && let Ok(Some(st)) = ch.try_wait()
                    && !st.success()
                {
                    anyhow::bail!("deploy: the {name} exited with {st}");
                }
            }
            continue;
        };
        match line {
            Line::Twin(l) => {
                let Ok(v) = serde_json::from_str::<serde_json::Value>(&l) else {
                    eprintln!("twin: {l}");
                    continue;
                };
                if v.get("twin_episodes").is_some() {
                    twin_summary = Some(v);
                } else {
                    outcomes.push(v.clone());
                    pending.push(v);
                    flush(&mut pending, &daemon_eps, false);
                }
            }
            Line::Daemon(l) => {
                let Ok(v) = serde_json::from_str::<serde_json::Value>(&l) else {
                    eprintln!("daemon: {l}");
                    continue;
                };
                if let Some(id) = v.get("daemon_episode").and_then(serde_json::Value::as_u64) {
                    daemon_eps.insert(id, v);
                    flush(&mut pending, &daemon_eps, false);
                } else {
                    daemon_summary = Some(v);
                }
            }
            Line::TwinEof => {
                let st = children.twin.as_mut().map(Child::wait).transpose()?;
                let killed = st.is_some_and(|s| !s.success()) && twin_summary.is_none();
                if killed && !matches!(faults, vlpr_robot::faults::FaultPlan::None) {
                    // An injected driver crash: that episode died with the twin. Let the daemon
                    // see the lost heartbeat, clean the dead node up, start a new twin for the rest.
                    let done = outcomes.len() + crashed.len();
                    let id = done as u64 + 1;
                    crashed.push(id);
                    let o = serde_json::json!({"episode_id": id, "end": "DriverCrash", "success": false, "steps": serde_json::Value::Null});
                    outcomes.push(o.clone());
                    pending.push(o);
                    std::thread::sleep(Duration::from_millis((period_ms * 6.0) as u64 + 300));
                    let _ = vlpr_robot::ipc::cleanup_dead_nodes();
                    if done + 1 < episodes {
                        let mut twin = spawn_twin(done + 1)?;
                        pipe(&mut twin, tx.clone(), true);
                        children.twin = Some(twin);
                    } else {
                        // The last episode's driver died: the operator stops the daemon.
                        twin_done = true;
                        if let Some(d) = children.daemon.as_mut() {
                            let _ = Command::new("kill")
                                .args(["-TERM", &d.id().to_string()])
                                .status();
                        }
                    }
                    continue;
                }
                twin_done = true;
                if st.is_some_and(|s| !s.success()) || twin_summary.is_none() {
                    anyhow::bail!("deploy: the twin failed ({st:?})");
                }
            }
            Line::DaemonEof => {
                daemon_done = true;
                let st = children.daemon.as_mut().map(Child::wait).transpose()?;
                if st.is_some_and(|s| !s.success()) || daemon_summary.is_none() {
                    anyhow::bail!("deploy: the daemon failed ({st:?})");
                }
            }
        }
    }
    flush(&mut pending, &daemon_eps, true);
    drop(children);
    let _ = std::fs::remove_dir_all(&run_dir);
    let steps_ok: Vec<f64> = outcomes
        .iter()
        .filter(|o| o["success"].as_bool() == Some(true))
        .filter_map(|o| o["steps"].as_f64())
        .collect();
    let (m, s) = vlpr_robot::stats::mean_std(&steps_ok);
    let mut per_target: BTreeMap<String, [usize; 2]> = BTreeMap::new();
    for o in &outcomes {
        let e = per_target
            .entry(o["target"].as_str().unwrap_or("").to_string())
            .or_default();
        e[0] += 1;
        e[1] += usize::from(o["success"].as_bool() == Some(true));
    }
    // Every log is read back completely (the killed-driver episodes' included).
    let logs: Vec<String> = daemon_eps
        .values()
        .filter_map(|v| v["mcap"].as_str().map(String::from))
        .collect();
    let mut mcap_readable = 0usize;
    for l in &logs {
        let ok = std::fs::read(l).ok().is_some_and(|bytes| {
            mcap::MessageStream::new(&bytes).is_ok_and(|mut it| it.all(|m| m.is_ok()))
        });
        if ok {
            mcap_readable += 1;
        } else {
            eprintln!("deploy: log {l} does not read back completely");
        }
    }
    let d = daemon_summary.unwrap_or_default();
    let t = twin_summary.unwrap_or_default();
    let summary = serde_json::json!({
        "anatomy": nominal.name,
        "state": state,
        "policy": policy,
        "trials": outcomes.len(),
        "successes": steps_ok.len(),
        "steps_mean": m,
        "steps_std": s,
        "per_target": per_target.iter().map(|(k, v)| (k.clone(), serde_json::json!({"trials": v[0], "successes": v[1]}))).collect::<serde_json::Map<_, _>>(),
        "latency_ms_p50": d["latency_ms_p50"],
        "latency_ms_p99": d["latency_ms_p99"],
        "stages_ms": d["stages_ms"],
        "control_rate_hz": d["control_rate_hz"],
        "scheduling": d["scheduling"],
        "camera_rate_hz": cfg.camera.rate_hz,
        "daemon_cpu_ms_per_step": d["cpu_ms_per_step"],
        "twin_cpu_ms_per_frame": t["cpu_ms_per_frame"],
        "frames_skipped": d["frames_skipped"],
        "rejected": d["rejected"],
        "wall_s": started.elapsed().as_secs_f64(),
        "mcap": d["mcap"],
        "control_period_ms": d["control_period_ms"],
        "holds": d["holds"],
        "faults": d["faults"],
        "driver_crashes": crashed.len(),
        "mcap_logs": logs.len(),
        "mcap_readable": mcap_readable,
    });
    println!("{summary}");
    Ok(())
}
