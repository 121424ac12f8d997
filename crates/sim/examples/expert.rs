//! Runs the scripted expert on a reference anatomy.
//!
//! `cargo run --release -p vlpr-sim --example expert -- --anatomy coronary --target all --trials 30 --seed 1000`
//!
//! Prints one JSON line per episode (with `--episodes`), then as its last line one JSON object with
//! `anatomy`, `trials`, `successes`, `steps_mean`, `steps_std` and a `per_target` breakdown.
//! `--frames DIR` also writes a PNG frame of the first trial of each target every few steps.
//!
//! `--random KIND [--difficulty easy|hard]` runs it instead on a difficulty tier's randomised
//! anatomies, as the tier envs `vlpr/{Kind}-{tier}-v0` do: episode `k` has seed `S + k`, which
//! draws the anatomy instance and the target; the breakdown is per target name.

use std::collections::BTreeMap;
use vlpr_sim::anatomy::{AnatomyKind, Difficulty, generate};
use vlpr_sim::expert::Expert;
use vlpr_sim::{EndReason, Env, Scenario, SimConfig, TargetChoice};

fn usage() -> ! {
    eprintln!(
        "usage: expert --anatomy coronary|carotid|renal|PATH.json [--target all|NAME] [--trials N] [--seed S] [--config sim.toml] [--episodes] [--frames DIR]\n       expert --random coronary|carotid|renal [--difficulty easy|hard] [--trials N] [--seed S] [--config sim.toml] [--episodes]"
    );
    std::process::exit(2)
}

fn mean_std(v: &[f64]) -> (f64, f64) {
    if v.is_empty() {
        return (0.0, 0.0);
    }
    let m = v.iter().sum::<f64>() / v.len() as f64;
    let var = v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len() as f64;
    (m, var.sqrt())
}

fn main() -> anyhow::Result<()> {
    let mut anatomy_arg = String::from("coronary");
    let mut target_arg = String::from("all");
    let mut trials = 30usize;
    let mut seed = 1000u64;
    let mut config: Option<String> = None;
    let mut episodes = false;
    let mut frames: Option<String> = None;
    let mut random: Option<AnatomyKind> = None;
    let mut difficulty = Difficulty::Easy;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--anatomy" => anatomy_arg = args.next().unwrap_or_else(|| usage()),
            "--target" => target_arg = args.next().unwrap_or_else(|| usage()),
            "--trials" => {
                trials = args
                    .next()
                    .and_then(|v| v.parse().ok())
                    .unwrap_or_else(|| usage())
            }
            "--seed" => {
                seed = args
                    .next()
                    .and_then(|v| v.parse().ok())
                    .unwrap_or_else(|| usage())
            }
            "--config" => config = Some(args.next().unwrap_or_else(|| usage())),
            "--episodes" => episodes = true,
            "--frames" => frames = Some(args.next().unwrap_or_else(|| usage())),
            "--random" => {
                random = Some(
                    args.next()
                        .and_then(|v| v.parse().ok())
                        .unwrap_or_else(|| usage()),
                )
            }
            "--difficulty" => {
                difficulty = args
                    .next()
                    .and_then(|v| v.parse().ok())
                    .unwrap_or_else(|| usage())
            }
            "-h" | "--help" => usage(),
            other => {
                eprintln!("unknown argument {other:?}");
                usage()
            }
        }
    }
    let cfg = match &config {
        Some(p) => SimConfig::from_file(p)?,
        None => SimConfig::default(),
    };
    if let Some(kind) = random {
        return run_random(cfg, kind, difficulty, trials, seed, episodes);
    }
    let anatomy = match anatomy_arg.parse::<AnatomyKind>() {
        Ok(kind) => generate(kind, None),
        Err(_) => vlpr_sim::anatomy::load_anatomy(&anatomy_arg)?,
    };
    let targets: Vec<usize> = if target_arg == "all" {
        (0..anatomy.targets.len()).collect()
    } else {
        vec![
            anatomy
                .target_index(&target_arg)
                .ok_or_else(|| anyhow::anyhow!("no target {target_arg:?} in {}", anatomy.name))?,
        ]
    };
    let renderer = match &frames {
        Some(_) => Some(vlpr_sim::render::Renderer::new(
            &anatomy,
            &vlpr_sim::render::RenderConfig::default(),
        )?),
        None => None,
    };
    let mut per_target = BTreeMap::new();
    let mut all_steps = Vec::new();
    let mut total_success = 0usize;
    let mut total_trials = 0usize;
    for &t in &targets {
        let tname = anatomy.targets[t].name.clone();
        let mut env = Env::new(
            cfg.clone(),
            Scenario::fixed(anatomy.clone(), TargetChoice::Index(t)),
        )?;
        let mut steps_ok = Vec::new();
        let mut successes = 0usize;
        let mut ends: BTreeMap<String, usize> = BTreeMap::new();
        for k in 0..trials {
            let ep_seed = seed.wrapping_add(k as u64).wrapping_add(7919 * t as u64);
            env.reset(ep_seed)?;
            let mut expert = Expert::default();
            let mut frame = vlpr_sim::render::Frame::default();
            loop {
                let a = expert.act(&env);
                let info = env.step(a)?.clone();
                if let (Some(dir), Some(r), 0) = (&frames, &renderer, k)
                    && (info.step % 5 == 0 || info.end != EndReason::Running)
                    && let Some(w) = env.wire()
                {
                    r.frame(w.nodes_mm(), w.radius_mm(), info.step as u64, &mut frame)?;
                    std::fs::create_dir_all(dir)?;
                    let path = format!("{dir}/{}_{}_{:04}.png", anatomy.name, tname, info.step);
                    vlpr_sim::render::write_png(&path, 512, 512, &frame.pixels)?;
                }
                if info.end != EndReason::Running {
                    *ends.entry(format!("{:?}", info.end)).or_default() += 1;
                    if episodes {
                        println!(
                            "{{\"anatomy\": \"{}\", \"target\": \"{}\", \"seed\": {}, \"end\": \"{:?}\", \"steps\": {}, \"contact_steps\": {}, \"target_distance_mm\": {:.2}}}",
                            anatomy.name,
                            tname,
                            ep_seed,
                            info.end,
                            info.step,
                            info.contact_steps,
                            info.target_distance_mm
                        );
                    }
                    if info.end == EndReason::Success {
                        successes += 1;
                        steps_ok.push(info.step as f64);
                    }
                    break;
                }
            }
        }
        let (m, s) = mean_std(&steps_ok);
        all_steps.extend_from_slice(&steps_ok);
        total_success += successes;
        total_trials += trials;
        per_target.insert(
            tname,
            serde_json::json!({"trials": trials, "successes": successes, "steps_mean": m, "steps_std": s, "ends": ends}),
        );
    }
    let (m, s) = mean_std(&all_steps);
    let out = serde_json::json!({
        "anatomy": anatomy.name,
        "trials": total_trials,
        "successes": total_success,
        "steps_mean": m,
        "steps_std": s,
        "per_target": per_target,
    });
    println!("{}", serde_json::to_string(&out)?);
    Ok(())
}

/// One target's episodes: trials, steps of the successes, end reasons.
type TargetTally = (usize, Vec<f64>, BTreeMap<String, usize>);

/// The expert on a difficulty tier's randomised anatomies (a random instance and target per episode).
fn run_random(
    cfg: SimConfig,
    kind: AnatomyKind,
    difficulty: Difficulty,
    trials: usize,
    seed: u64,
    episodes: bool,
) -> anyhow::Result<()> {
    let kinds = vec![kind];
    let mut env = Env::new(
        cfg,
        Scenario::Randomized {
            kinds: kinds.clone(),
            target: TargetChoice::Random,
            difficulty,
        },
    )?;
    let mut per_target: BTreeMap<String, TargetTally> = BTreeMap::new();
    let mut all_steps = Vec::new();
    let mut total_success = 0usize;
    for k in 0..trials {
        let ep_seed = seed.wrapping_add(k as u64);
        env.reset(ep_seed)?;
        let tname = env
            .world()
            .and_then(|w| w.anatomy.targets.get(w.path.target))
            .map_or_else(|| "?".to_string(), |t| t.name.clone());
        let mut expert = Expert::default();
        let info = loop {
            let a = expert.act(&env);
            let info = env.step(a)?.clone();
            if info.end != EndReason::Running {
                break info;
            }
        };
        let e = per_target.entry(tname.clone()).or_default();
        e.0 += 1;
        *e.2.entry(format!("{:?}", info.end)).or_default() += 1;
        if info.end == EndReason::Success {
            total_success += 1;
            e.1.push(info.step as f64);
            all_steps.push(info.step as f64);
        }
        if episodes {
            let (_, instance) = vlpr_sim::randomized_anatomy_of(&kinds, ep_seed)?;
            println!(
                "{}",
                serde_json::json!({"kind": kind.to_string(), "difficulty": difficulty.as_str(), "seed": ep_seed,
                    "instance_seed": instance, "target": tname, "end": format!("{:?}", info.end), "steps": info.step,
                    "progress_mm": info.progress_mm, "target_distance_mm": info.target_distance_mm})
            );
        }
    }
    let per_target: BTreeMap<String, serde_json::Value> = per_target
        .into_iter()
        .map(|(name, (n, steps, ends))| {
            let (m, s) = mean_std(&steps);
            (
                name,
                serde_json::json!({"trials": n, "successes": steps.len(), "steps_mean": m, "steps_std": s, "ends": ends}),
            )
        })
        .collect();
    let (m, s) = mean_std(&all_steps);
    let out = serde_json::json!({
        "random": kind.to_string(),
        "difficulty": difficulty.as_str(),
        "seed": seed,
        "trials": trials,
        "successes": total_success,
        "steps_mean": m,
        "steps_std": s,
        "per_target": per_target,
    });
    println!("{}", serde_json::to_string(&out)?);
    Ok(())
}
