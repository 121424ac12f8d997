//! Simulator and renderer throughput.
//!
//! `cargo run --release -p vlpr-sim --example throughput -- --anatomy coronary --model cosserat --envs 1 --steps 2000`
//!
//! Steps `--envs` environments (a `BatchEnv` across all cores when more than one) with forward-biased
//! random actions for `--steps` env steps each (episodes reset as they end), then renders full frames
//! and tip crops for about a second each. Prints as its last line one JSON object with `anatomy`,
//! `model`, `envs`, `segments` (mean rod segments over the run), `segment_mm`, `fine_length_mm`,
//! `proximal_segment_mm` and `graded_targets` of `targets` (targets whose path is long enough for
//! the graded rod),
//! `physics_steps_per_env_step`, `env_steps_per_s` (all envs together), `render_frames_per_s` and
//! `render_crops_per_s` (one thread).

use std::time::Instant;
use vlpr_sim::anatomy::{AnatomyKind, generate};
use vlpr_sim::batch::{Autoreset, BatchEnv};
use vlpr_sim::render::{Crop, Frame, RenderConfig, Renderer};
use vlpr_sim::rng::SplitMix64;
use vlpr_sim::{EndReason, Env, ModelKind, Scenario, SimConfig, TargetChoice};

fn usage() -> ! {
    eprintln!(
        "usage: throughput [--anatomy coronary|carotid|renal|PATH] [--model cosserat|rapier] [--envs N] [--steps N] [--seed S] [--config sim.toml]"
    );
    std::process::exit(2)
}

fn main() -> anyhow::Result<()> {
    let mut anatomy_arg = String::from("coronary");
    let mut model = ModelKind::Cosserat;
    let mut envs = 1usize;
    let mut steps = 2000usize;
    let mut seed = 1u64;
    let mut config: Option<String> = None;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        let v = args.next().unwrap_or_else(|| usage());
        match a.as_str() {
            "--anatomy" => anatomy_arg = v,
            "--model" => model = v.parse()?,
            "--envs" => envs = v.parse()?,
            "--steps" => steps = v.parse()?,
            "--seed" => seed = v.parse()?,
            "--config" => config = Some(v),
            _ => usage(),
        }
    }
    if envs == 0 || steps == 0 {
        usage();
    }
    let anatomy = match anatomy_arg.parse::<AnatomyKind>() {
        Ok(kind) => generate(kind, None),
        Err(_) => vlpr_sim::anatomy::load_anatomy(&anatomy_arg)?,
    };
    let base = match &config {
        Some(p) => SimConfig::from_file(p)?,
        None => SimConfig::default(),
    };
    let cfg = SimConfig { model, ..base };
    let preset = cfg.wire_preset_for(&anatomy)?;
    let wire_cfg = cfg.wire_config(preset).clone();
    let segment_mm = wire_cfg.segment_mm;
    // Targets whose episodes run on the graded rod (path longer than `graded_above_path_mm`).
    let paths: Vec<f64> = (0..anatomy.targets.len())
        .filter_map(|t| anatomy.target_path(t))
        .map(|p| p.length_mm())
        .collect();
    let graded_targets = paths
        .iter()
        .filter(|&&p| wire_cfg.for_path(p).proximal_segment_mm > segment_mm)
        .count();
    let scenario = Scenario::fixed(anatomy.clone(), TargetChoice::Random);
    let mut rng = SplitMix64::new(seed);
    let action = |rng: &mut SplitMix64| [rng.range(-0.4, 1.0), rng.range(-1.0, 1.0)];
    let mut segments_sum = 0.0;
    let mut physics_steps = 1u32;
    let (elapsed, total_steps) = if envs == 1 {
        let mut env = Env::new(cfg, scenario)?;
        let mut episode = 0u64;
        env.reset(seed)?;
        let t0 = Instant::now();
        for _ in 0..steps {
            let info = env.step(action(&mut rng))?;
            let ended = info.end != EndReason::Running;
            if let Some(w) = env.wire() {
                segments_sum += (w.nodes_mm().len() - 1) as f64;
                physics_steps = w.physics_steps_per_actuation();
            }
            if ended {
                episode += 1;
                env.reset(seed.wrapping_add(episode))?;
            }
        }
        (t0.elapsed().as_secs_f64(), steps)
    } else {
        let mut batch = BatchEnv::new(cfg, scenario, envs, Autoreset::SameStep)?;
        batch.reset(seed)?;
        let t0 = Instant::now();
        for _ in 0..steps {
            let actions: Vec<[f64; 2]> = (0..envs).map(|_| action(&mut rng)).collect();
            batch.step(&actions)?;
            if let Some(w) = batch.envs()[0].wire() {
                segments_sum += (w.nodes_mm().len() - 1) as f64;
                physics_steps = w.physics_steps_per_actuation();
            }
        }
        (t0.elapsed().as_secs_f64(), steps * envs)
    };
    // Renderer: wire of the last state of a fresh env after some steps.
    let mut env = Env::new(
        SimConfig::default(),
        Scenario::fixed(anatomy.clone(), TargetChoice::Index(0)),
    )?;
    env.reset(seed)?;
    for _ in 0..15 {
        if env.step([1.0, 0.0])?.end != EndReason::Running {
            break;
        }
    }
    let renderer = Renderer::new(&anatomy, &RenderConfig::default())?;
    let (nodes, radius) = match env.wire() {
        Some(w) => (w.nodes_mm().to_vec(), w.radius_mm()),
        None => anyhow::bail!("no wire"),
    };
    let mut frame = Frame::default();
    let t0 = Instant::now();
    let mut frames = 0u64;
    while t0.elapsed().as_secs_f64() < 1.0 {
        renderer.frame(&nodes, radius, frames, &mut frame)?;
        frames += 1;
    }
    let fps = frames as f64 / t0.elapsed().as_secs_f64();
    let mut crop = Crop::default();
    let t0 = Instant::now();
    let mut crops = 0u64;
    while t0.elapsed().as_secs_f64() < 1.0 {
        renderer.crop(&nodes, radius, crops, &mut crop)?;
        crops += 1;
    }
    let cps = crops as f64 / t0.elapsed().as_secs_f64();
    let iterations = vlpr_sim::wire::ITERATIONS.load(std::sync::atomic::Ordering::Relaxed);
    let out = serde_json::json!({
        "newton_iterations_per_env_step": iterations as f64 / total_steps as f64,
        "anatomy": anatomy_arg,
        "path_mm_mean": paths.iter().sum::<f64>() / paths.len().max(1) as f64,
        "model": format!("{model:?}").to_lowercase(),
        "envs": envs,
        "steps_per_env": steps,
        "segments": segments_sum / steps as f64,
        "segment_mm": segment_mm,
        "fine_length_mm": wire_cfg.fine_length_mm,
        "proximal_segment_mm": wire_cfg.proximal_segment_mm,
        "graded_targets": graded_targets,
        "targets": paths.len(),
        "physics_steps_per_env_step": physics_steps,
        "env_steps_per_s": total_steps as f64 / elapsed,
        "render_frames_per_s": fps,
        "render_crops_per_s": cps,
        "threads": rayon::current_num_threads(),
    });
    println!("{}", serde_json::to_string(&out)?);
    Ok(())
}
