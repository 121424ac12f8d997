//! Perception metrics on rendered frames with ground truth.
//!
//! `cargo run --release -p vlpr-perception --example eval -- --anatomy carotid --episodes 4 --seed 1 --json`
//!
//! Episodes alternate the scripted expert (even episodes) and random actions (odd episodes: a0
//! uniform in [-0.5, 1], a1 uniform in [-1, 1], so the wire travels as well as wanders), over whole
//! episodes, on targets taken in turn. Every step is rendered with the render config's noise, drift
//! (the frame index is the render seed) and distractors, then:
//! - the tracking pipeline (as deployed: tracked region, full-frame re-detection when lost) gives the
//!   tip, its error in the image plane (mm), the detection rate (confidence >= 0.5) and the
//!   confident-wrong rate (confidence >= 0.5 and error > 2 mm, over all frames with the tip in view);
//! - the registration lifts it with the robot state (inserted length, rotation, last action) and the
//!   3D error is measured against the simulated tip; `system_detection_rate` and
//!   `system_confident_wrong_rate` are the same rates on the lifted confidence (the detection's,
//!   lowered where the lift leaves the lumen or the robot has inserted more wire than the tip's
//!   distance along the tree accounts for), the one the deployed daemon acts on; over detected
//!   frames, the lift's pose against the simulated tip: `tip_error_3d_depth_mm_median` and
//!   `tip_error_3d_inplane_mm_median` (the 3D error along the view and across it),
//!   `tip_dir_error_deg_median` (3D angle), `tip_dir_inplane_error_deg_median` (the projected
//!   directions) and `tip_dir_elevation_error_deg_median` (out of the image plane),
//!   `bend_dir_error_deg_median_all` (3D angle of the bend direction, every detected frame) and
//!   `bend_dir_error_deg_median` (the frames where the distal wire visibly turned); `lift_ms_*` is
//!   the registration's time per frame;
//! - a second pipeline searches every frame in full: its time is `full_frame_ms_median` and its mask
//!   gives `wire_f1` (1 px tolerance) against the ground-truth mask.
//!
//! Times are wall-clock per frame on the calling thread (one core). `--look hard` applies the harder
//! look (noise x3, vessel and wire contrast halved, blur 2, 8 distractors) over the render config.
//! Prints a human summary on stderr and, as its last line, one JSON object. `--frames-csv FILE`
//! writes one row per detected frame (errors, and truth-side diagnostics: where in the lumen the
//! simulated tip lies; ground truth is only ever used for metrics); `--registration-config FILE.toml`
//! sets the `RegistrationConfig`. `--verbose` prints a line per frame (misses marked `MISS`);
//! `--dump-wrong DIR` writes PNGs of the first six (`--dump-max N`) confident-wrong frames (`wrong_N.png`) and of the
//! first six missed ones (`miss_N.png`): a 128 px crop around the true tip, the frame beside the
//! masks (detected 120, rendered wire 60, both 180) with the detected tip (255) and the truth (200).
//! `--dump-crops FILE` writes the tip check's training data: for every frame with a tip found, the
//! image-plane error, the confidence, the fold flag, the episode and the `verify::tip_crop` patch,
//! as little-endian f32 (`python -m vlpr_bridge.tip_verifier` reads it).

use anyhow::{Context, bail};
use std::time::Instant;
use vlpr_perception::{
    CameraModel, DetectionMode, GrayFrame, PerceptionConfig, Pipeline, Registration,
    RegistrationConfig, RobotState,
};
use vlpr_sim::anatomy::{AnatomyKind, generate};
use vlpr_sim::expert::Expert;
use vlpr_sim::render::{Frame, RenderConfig, Renderer};
use vlpr_sim::rng::SplitMix64;
use vlpr_sim::{EndReason, Env, Scenario, SimConfig, TargetChoice};

fn usage() -> ! {
    eprintln!(
        "usage: eval --anatomy coronary|carotid|renal|PATH [--episodes N] [--seed S] [--render-config FILE.toml] [--perception-config FILE.toml] [--registration-config FILE.toml] [--sim-config sim.toml] [--frames-csv FILE] [--look default|hard] [--verbose] [--dump-wrong DIR [--dump-max N]] [--dump-crops FILE] [--json]"
    );
    std::process::exit(2)
}

fn quantile(v: &mut [f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let k = ((v.len() - 1) as f64 * q).round() as usize;
    v[k]
}

/// Precision and recall counts of `pred` against `truth` with a 1 px (8-neighbour) tolerance.
fn f1_counts(pred: &[u8], truth: &[u8], n: usize) -> [u64; 4] {
    let near = |m: &[u8], x: usize, y: usize| {
        let (x0, x1) = (x.saturating_sub(1), (x + 1).min(n - 1));
        let (y0, y1) = (y.saturating_sub(1), (y + 1).min(n - 1));
        (y0..=y1).any(|yy| (x0..=x1).any(|xx| m[yy * n + xx] != 0))
    };
    let (mut tp_p, mut np, mut tp_t, mut nt) = (0u64, 0u64, 0u64, 0u64);
    for y in 0..n {
        for x in 0..n {
            let i = y * n + x;
            if pred[i] != 0 {
                np += 1;
                if near(truth, x, y) {
                    tp_p += 1;
                }
            }
            if truth[i] != 0 {
                nt += 1;
                if near(pred, x, y) {
                    tp_t += 1;
                }
            }
        }
    }
    [tp_p, np, tp_t, nt]
}

fn cl_arc_of(cl: &[(usize, f64, nalgebra::Vector3<f64>, f64)], p: &nalgebra::Vector3<f64>) -> f64 {
    cl.iter()
        .min_by(|a, b| {
            (a.2 - p)
                .norm_squared()
                .total_cmp(&(b.2 - p).norm_squared())
        })
        .map_or(0.0, |c| c.1)
}

fn harder(mut c: RenderConfig) -> RenderConfig {
    c.noise_sigma *= 3.0;
    c.vessel_contrast *= 0.5;
    c.wire_contrast *= 0.5;
    c.blur_radius_px = 2;
    c.distractor_count = 8;
    c
}

fn main() -> anyhow::Result<()> {
    let mut anatomy_arg = String::from("coronary");
    let mut episodes = 4usize;
    let mut seed = 1u64;
    let mut render_path: Option<String> = None;
    let mut perc_path: Option<String> = None;
    let mut reg_path: Option<String> = None;
    let mut sim_path: Option<String> = None;
    let mut look = String::from("default");
    let mut json = false;
    let mut verbose = false;
    let mut dump: Option<String> = None;
    let mut crops_path: Option<String> = None;
    let mut dump_max = 6usize;
    let mut dumped = 0usize;
    let mut dumped_miss = 0usize;
    let mut csv_path: Option<String> = None;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--anatomy" => anatomy_arg = args.next().unwrap_or_else(|| usage()),
            "--episodes" => {
                episodes = args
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
            "--render-config" => render_path = Some(args.next().unwrap_or_else(|| usage())),
            "--perception-config" => perc_path = Some(args.next().unwrap_or_else(|| usage())),
            "--registration-config" => reg_path = Some(args.next().unwrap_or_else(|| usage())),
            "--sim-config" => sim_path = Some(args.next().unwrap_or_else(|| usage())),
            "--look" => look = args.next().unwrap_or_else(|| usage()),
            "--json" => json = true,
            "--verbose" => verbose = true,
            "--dump-wrong" => dump = Some(args.next().unwrap_or_else(|| usage())),
            "--dump-crops" => crops_path = Some(args.next().unwrap_or_else(|| usage())),
            "--dump-max" => {
                dump_max = args
                    .next()
                    .and_then(|v| v.parse().ok())
                    .unwrap_or_else(|| usage())
            }
            "--frames-csv" => csv_path = Some(args.next().unwrap_or_else(|| usage())),
            "-h" | "--help" => usage(),
            other => {
                eprintln!("unknown argument {other:?}");
                usage()
            }
        }
    }
    let mut rcfg = match &render_path {
        Some(p) => RenderConfig::from_file(p)?,
        None => RenderConfig::default(),
    };
    match look.as_str() {
        "default" => {}
        "hard" => rcfg = harder(rcfg),
        other => bail!("unknown --look {other:?} (default|hard)"),
    }
    rcfg.validate()?;
    if let Some(dir) = &dump {
        std::fs::create_dir_all(dir).with_context(|| format!("creating --dump-wrong {dir:?}"))?;
    }
    // `--dump-crops FILE`: for every frame with the tip in view and a tip found, one record of
    // little-endian f32: the image-plane error (mm), the confidence, whether folded, the episode,
    // then the tip-frame crop (`verify::tip_crop`, CROP x CROP). Training data for the verifier.
    let mut crops = match &crops_path {
        Some(p) => Some(std::io::BufWriter::new(
            std::fs::File::create(p).with_context(|| format!("creating {p}"))?,
        )),
        None => None,
    };
    let mut crop_buf = vec![0f32; vlpr_perception::verify::CROP * vlpr_perception::verify::CROP];
    let pcfg: PerceptionConfig = match &perc_path {
        Some(p) => {
            toml::from_str(&std::fs::read_to_string(p).with_context(|| format!("reading {p}"))?)
                .with_context(|| format!("parsing {p}"))?
        }
        // The probe distance follows the detector blur (known to a deployed system, like its wire).
        None => PerceptionConfig {
            line_offset_px: (rcfg.blur_radius_px + 2).max(3),
            ..PerceptionConfig::default()
        },
    };
    let reg_cfg: RegistrationConfig = match &reg_path {
        Some(p) => {
            toml::from_str(&std::fs::read_to_string(p).with_context(|| format!("reading {p}"))?)
                .with_context(|| format!("parsing {p}"))?
        }
        None => RegistrationConfig::default(),
    };
    let anatomy = match anatomy_arg.parse::<AnatomyKind>() {
        Ok(kind) => generate(kind, None),
        Err(_) => vlpr_sim::anatomy::load_anatomy(&anatomy_arg)?,
    };
    if anatomy.targets.is_empty() {
        bail!("anatomy {} has no targets", anatomy.name);
    }
    let renderer = Renderer::new(&anatomy, &rcfg)?;
    let camera = CameraModel::from_renderer(&renderer)?;
    let mm_per_px = renderer.mm_per_px();
    let n = renderer.image_size_px();
    // The simulated world (e.g. a wire whose tip differs from what the lift assumes).
    let sim_cfg = match &sim_path {
        Some(p) => SimConfig::from_file(p).with_context(|| format!("loading {p}"))?,
        None => SimConfig::default(),
    };
    let max_rot_deg = sim_cfg.episode.max_rotate_deg;
    let mut env = Env::new(
        sim_cfg,
        Scenario::fixed(anatomy.clone(), TargetChoice::Random),
    )?;
    let mut frame = Frame::new();
    let mut tracker = Pipeline::new(pcfg.clone())?;
    let mut full = Pipeline::new(pcfg)?;
    let mut rng = SplitMix64::new(seed ^ 0x5EED_E7A1);
    let mut frames = 0usize;
    let mut in_view = 0usize;
    let mut detected = 0usize;
    let mut confident_wrong = 0usize;
    let mut sys_detected = 0usize;
    let mut sys_wrong = 0usize;
    let mut err2: Vec<f64> = Vec::new();
    let mut err3: Vec<f64> = Vec::new();
    let mut dir_err: Vec<f64> = Vec::new();
    let mut bend_err: Vec<f64> = Vec::new();
    let mut bend_err_all: Vec<f64> = Vec::new();
    let mut err3_depth: Vec<f64> = Vec::new();
    let mut err3_plane: Vec<f64> = Vec::new();
    let mut dir_err_plane: Vec<f64> = Vec::new();
    let mut dir_err_depth: Vec<f64> = Vec::new();
    let view = camera.view_dir();
    // Dense centreline samples (truth-side diagnostics only: where in the lumen the wire lies).
    let mut cl: Vec<(usize, f64, nalgebra::Vector3<f64>, f64)> = Vec::new();
    for (bi, b) in anatomy.branches.iter().enumerate() {
        let len = b.length_mm();
        let k = ((len / 0.25).ceil() as usize).max(1);
        for j in 0..=k {
            let (p, r) = b.at_arc(len * j as f64 / k as f64);
            cl.push((bi, len * j as f64 / k as f64, p, r));
        }
    }
    let mut csv = csv_path
        .as_ref()
        .map(|p| std::fs::File::create(p).map(std::io::BufWriter::new))
        .transpose()?;
    if let Some(f) = csv.as_mut() {
        use std::io::Write;
        writeln!(
            f,
            "episode,scripted,step,conf,sys_conf,mode,err2,err3,err3_depth,err3_plane,true_branch,lift_branch,true_off_plane,true_off_depth,true_radius,lift_resid,dir_err,dir_plane,dir_elev_true,dir_elev_est,bend_err,bend_obs,inserted,turn_deg,true_bend_depth,est_bend_depth,beta_true,bend_off_cos,off_norm_r"
        )?;
    }
    let mut t_full: Vec<f64> = Vec::new();
    let mut t_track: Vec<f64> = Vec::new();
    let mut t_lift: Vec<f64> = Vec::new();
    let mut f1c = [0u64; 4];
    let mut tracked_frames = 0usize;
    let mut frame_seed = seed.wrapping_mul(100_000);
    for e in 0..episodes {
        let ep_seed = seed.wrapping_mul(1000).wrapping_add(e as u64);
        env.reset(ep_seed)?;
        let target = env.world().map_or(0, |w| w.target());
        let mut reg = Registration::new(&anatomy, camera.clone(), target, reg_cfg.clone())?;
        let prior = reg.vessel_prior();
        tracker.set_prior(prior.clone())?;
        full.set_prior(prior)?;
        let mut expert = Expert::new(Default::default());
        let scripted = e % 2 == 0;
        let mut rotation_deg = 0.0;
        let mut last_action = [0.0, 0.0];
        loop {
            let (nodes, radius, inserted, truth) = {
                let w = env.wire().context("env without a wire")?;
                let ts = env.tip_state().context("env without a tip")?;
                (w.nodes_mm().to_vec(), w.radius_mm(), w.inserted_mm(), ts)
            };
            renderer.frame(&nodes, radius, frame_seed, &mut frame)?;
            frame_seed += 1;
            frames += 1;
            let gf = GrayFrame::new(n, n, &frame.pixels)?;
            let t0 = Instant::now();
            let det = tracker.process(&gf)?;
            let dt = t0.elapsed().as_secs_f64() * 1e3;
            if det.mode == DetectionMode::Tracked {
                t_track.push(dt);
                tracked_frames += 1;
            } else {
                t_full.push(dt);
            }
            let gt = frame.tip_px;
            let visible = gt[0] >= 0.0 && gt[1] >= 0.0 && gt[0] < n as f64 && gt[1] < n as f64;
            let robot = RobotState {
                inserted_mm: inserted,
                rotation_deg,
                last_action,
            };
            let t1 = Instant::now();
            let lifted = reg.lift(det, &robot)?;
            t_lift.push(t1.elapsed().as_secs_f64() * 1e3);
            if visible {
                in_view += 1;
                let conf = det.confidence;
                if let (Some(f), Some(t)) = (crops.as_mut(), det.tip) {
                    use std::io::Write;
                    vlpr_perception::verify::tip_crop(&gf, t.tip_px, t.dir_px, &mut crop_buf);
                    let e2 = ((t.tip_px[0] - gt[0]).powi(2) + (t.tip_px[1] - gt[1]).powi(2)).sqrt()
                        * mm_per_px;
                    let head = [
                        e2 as f32,
                        conf as f32,
                        f32::from(u8::from(det.folded)),
                        e as f32,
                    ];
                    for v in head.iter().chain(crop_buf.iter()) {
                        f.write_all(&v.to_le_bytes())?;
                    }
                }
                // The system's confidence: the detection's, as the registration qualifies it with the
                // robot state (a lift outside the lumen, wire unaccounted for).
                if let Some(t) = det.tip.filter(|_| lifted.confidence >= 0.5) {
                    sys_detected += 1;
                    let e2 = ((t.tip_px[0] - gt[0]).powi(2) + (t.tip_px[1] - gt[1]).powi(2)).sqrt()
                        * mm_per_px;
                    if e2 > 2.0 {
                        sys_wrong += 1;
                    }
                }
                if conf < 0.5
                    && let Some(dir) = &dump
                    && dumped_miss < dump_max
                {
                    dumped_miss += 1;
                    dump_png(
                        &format!("{dir}/miss_{frames}.png"),
                        &frame.pixels,
                        &det.mask,
                        &frame.mask,
                        n,
                        gt,
                        det.tip.map(|t| t.tip_px),
                    )?;
                }
                if verbose && conf < 0.5 {
                    eprintln!(
                        "MISS ep {e} frame {frames} {:?} conf {conf:.2} snr {:.1} folded {} hole {} near {:.1} px {} tip {:?} gt {:.1},{:.1}",
                        det.mode,
                        det.snr,
                        det.folded,
                        det.hole_px,
                        det.hole_tip_px,
                        det.wire_px,
                        det.tip.map(|t| t.tip_px),
                        gt[0],
                        gt[1]
                    );
                }
                if let Some(t) = det.tip.filter(|_| conf >= 0.5) {
                    detected += 1;
                    let e2 = ((t.tip_px[0] - gt[0]).powi(2) + (t.tip_px[1] - gt[1]).powi(2)).sqrt()
                        * mm_per_px;
                    err2.push(e2);
                    if verbose {
                        eprintln!(
                            "ep {e} frame {frames} {:?} conf {conf:.2} err {e2:.2} mm tip {:.1},{:.1} gt {:.1},{:.1} 3d {:.2} snr {:.1} px {} branch {} true {} resid {:.2} folded {} hole {} near {:.1}",
                            det.mode,
                            t.tip_px[0],
                            t.tip_px[1],
                            gt[0],
                            gt[1],
                            (lifted.tip.tip_mm - truth.tip_mm).norm(),
                            det.snr,
                            det.wire_px,
                            lifted.branch,
                            env.info().map_or(99, |i| i.tip_branch),
                            lifted.residual_mm,
                            det.folded,
                            det.hole_px,
                            det.hole_tip_px
                        );
                    }
                    if e2 > 2.0 {
                        confident_wrong += 1;
                        if let Some(dir) = &dump
                            && dumped < dump_max
                        {
                            dumped += 1;
                            dump_png(
                                &format!("{dir}/wrong_{frames}.png"),
                                &frame.pixels,
                                &det.mask,
                                &frame.mask,
                                n,
                                gt,
                                Some(t.tip_px),
                            )?;
                        }
                    }
                    let d3 = lifted.tip.tip_mm - truth.tip_mm;
                    err3.push(d3.norm());
                    err3_depth.push(d3.dot(&view).abs());
                    err3_plane.push((d3 - view * d3.dot(&view)).norm());
                    // Direction: the in-plane angle (both projected) and the error of the elevation
                    // out of the image plane.
                    let (te, tt) = (lifted.tip.tip_dir, truth.tip_dir);
                    let (pe, pt) = (te - view * te.dot(&view), tt - view * tt.dot(&view));
                    if pe.norm() > 1e-6 && pt.norm() > 1e-6 {
                        dir_err_plane.push(
                            (pe.normalize().dot(&pt.normalize()))
                                .clamp(-1.0, 1.0)
                                .acos()
                                .to_degrees(),
                        );
                    }
                    dir_err_depth.push(
                        (te.dot(&view).clamp(-1.0, 1.0).asin()
                            - tt.dot(&view).clamp(-1.0, 1.0).asin())
                        .abs()
                        .to_degrees(),
                    );
                    if let Some(f) = csv.as_mut() {
                        use std::io::Write;
                        let (bi, _, cp, cr) = cl
                            .iter()
                            .copied()
                            .min_by(|a, b| {
                                (a.2 - truth.tip_mm)
                                    .norm_squared()
                                    .total_cmp(&(b.2 - truth.tip_mm).norm_squared())
                            })
                            .unwrap_or((0, 0.0, truth.tip_mm, 1.0));
                        let off = truth.tip_mm - cp;
                        let b = &anatomy.branches[bi];
                        let (pa, _) = b.at_arc((cl_arc_of(&cl, &truth.tip_mm) - 0.5).max(0.0));
                        let (pb, _) =
                            b.at_arc((cl_arc_of(&cl, &truth.tip_mm) + 0.5).min(b.length_mm()));
                        let tan = (pb - pa).try_normalize(1e-9).unwrap_or(truth.tip_dir);
                        let beta_true = truth
                            .tip_dir
                            .dot(&tan)
                            .abs()
                            .clamp(-1.0, 1.0)
                            .acos()
                            .to_degrees();
                        let offp_v = off - tan * off.dot(&tan);
                        let bp = truth.bend_dir - tan * truth.bend_dir.dot(&tan);
                        let bend_off_cos = if offp_v.norm() > 1e-6 && bp.norm() > 1e-6 {
                            offp_v.normalize().dot(&bp.normalize())
                        } else {
                            0.0
                        };
                        let offd = off.dot(&view);
                        let offp = (off - view * offd).norm();
                        writeln!(
                            f,
                            "{e},{},{frames},{conf:.3},{:.3},{},{e2:.3},{:.3},{:.3},{:.3},{},{},{offp:.3},{offd:.3},{cr:.3},{:.3},{:.2},{:.2},{:.2},{:.2},{:.2},{},{:.2},{:.2},{:.3},{:.3},{beta_true:.2},{bend_off_cos:.3},{:.3}",
                            scripted as u8,
                            lifted.confidence,
                            (det.mode == DetectionMode::Tracked) as u8,
                            d3.norm(),
                            d3.dot(&view),
                            (d3 - view * d3.dot(&view)).norm(),
                            env.info().map_or(99, |i| i.tip_branch),
                            lifted.branch,
                            lifted.residual_mm,
                            te.dot(&tt).clamp(-1.0, 1.0).acos().to_degrees(),
                            dir_err_plane.last().copied().unwrap_or(f64::NAN),
                            tt.dot(&view).clamp(-1.0, 1.0).asin().to_degrees(),
                            te.dot(&view).clamp(-1.0, 1.0).asin().to_degrees(),
                            lifted
                                .tip
                                .bend_dir
                                .dot(&truth.bend_dir)
                                .clamp(-1.0, 1.0)
                                .acos()
                                .to_degrees(),
                            lifted.bend_observed as u8,
                            inserted,
                            t.turn_rad.to_degrees(),
                            truth.bend_dir.dot(&view),
                            lifted.tip.bend_dir.dot(&view),
                            offp_v.norm() / cr.max(1e-6),
                        )?;
                    }
                    bend_err_all.push(
                        lifted
                            .tip
                            .bend_dir
                            .dot(&truth.bend_dir)
                            .clamp(-1.0, 1.0)
                            .acos()
                            .to_degrees(),
                    );
                    dir_err.push(
                        lifted
                            .tip
                            .tip_dir
                            .dot(&truth.tip_dir)
                            .clamp(-1.0, 1.0)
                            .acos()
                            .to_degrees(),
                    );
                    if lifted.bend_observed {
                        bend_err.push(
                            lifted
                                .tip
                                .bend_dir
                                .dot(&truth.bend_dir)
                                .clamp(-1.0, 1.0)
                                .acos()
                                .to_degrees(),
                        );
                    }
                }
            }
            // The full-frame pipeline on the same frame: timing and segmentation.
            full.reset();
            let t0 = Instant::now();
            let fd = full.process_full_frame(&gf)?;
            t_full.push(t0.elapsed().as_secs_f64() * 1e3);
            let c = f1_counts(&fd.mask, &frame.mask, n);
            for k in 0..4 {
                f1c[k] += c[k];
            }
            let info = env.info()?;
            if info.end != EndReason::Running {
                break;
            }
            let a = if scripted {
                expert.act(&env)
            } else {
                [rng.range(-0.5, 1.0), rng.range(-1.0, 1.0)]
            };
            env.step(a)?;
            last_action = [a[0].clamp(-1.0, 1.0), a[1].clamp(-1.0, 1.0)];
            rotation_deg += last_action[1] * max_rot_deg;
        }
    }
    let precision = f1c[0] as f64 / f1c[1].max(1) as f64;
    let recall = f1c[2] as f64 / f1c[3].max(1) as f64;
    let f1 = if precision + recall > 0.0 {
        2.0 * precision * recall / (precision + recall)
    } else {
        0.0
    };
    let det_rate = detected as f64 / in_view.max(1) as f64;
    let cw = confident_wrong as f64 / in_view.max(1) as f64;
    if let Some(mut f) = crops.take() {
        use std::io::Write;
        f.flush().context("writing --dump-crops")?;
    }
    let out = serde_json::json!({
        "anatomy": anatomy.name,
        "look": look,
        "episodes": episodes,
        "seed": seed,
        "frames": frames,
        "frames_tip_in_view": in_view,
        "tracked_fraction": tracked_frames as f64 / frames.max(1) as f64,
        "mm_per_px": mm_per_px,
        "detection_rate": det_rate,
        "tip_error_mm_median": quantile(&mut err2.clone(), 0.5),
        "tip_error_mm_p95": quantile(&mut err2.clone(), 0.95),
        "tip_error_mm_max": quantile(&mut err2.clone(), 1.0),
        "tip_error_3d_mm_median": quantile(&mut err3.clone(), 0.5),
        "tip_error_3d_mm_p95": quantile(&mut err3.clone(), 0.95),
        "tip_dir_error_deg_median": quantile(&mut dir_err.clone(), 0.5),
        "bend_dir_error_deg_median": quantile(&mut bend_err.clone(), 0.5),
        "bend_dir_error_deg_median_all": quantile(&mut bend_err_all.clone(), 0.5),
        "tip_error_3d_depth_mm_median": quantile(&mut err3_depth.clone(), 0.5),
        "tip_error_3d_inplane_mm_median": quantile(&mut err3_plane.clone(), 0.5),
        "tip_dir_inplane_error_deg_median": quantile(&mut dir_err_plane.clone(), 0.5),
        "tip_dir_elevation_error_deg_median": quantile(&mut dir_err_depth.clone(), 0.5),
        "bend_observed_fraction": bend_err.len() as f64 / detected.max(1) as f64,
        "wire_f1": f1,
        "wire_precision": precision,
        "wire_recall": recall,
        "confident_wrong_rate": cw,
        "system_detection_rate": sys_detected as f64 / in_view.max(1) as f64,
        "system_confident_wrong_rate": sys_wrong as f64 / in_view.max(1) as f64,
        "full_frame_ms_median": quantile(&mut t_full.clone(), 0.5),
        "full_frame_ms_p95": quantile(&mut t_full.clone(), 0.95),
        "tracked_ms_median": quantile(&mut t_track.clone(), 0.5),
        "tracked_ms_p95": quantile(&mut t_track.clone(), 0.95),
        "lift_ms_median": quantile(&mut t_lift.clone(), 0.5),
        "lift_ms_p95": quantile(&mut t_lift.clone(), 0.95),
    });
    eprintln!(
        "{}: {} frames, detection {:.1}%, tip error median {:.2} mm p95 {:.2} mm, 3D median {:.2} mm, F1 {:.3}, confident-wrong {:.2}%, full {:.2} ms, tracked {:.3} ms",
        anatomy.name,
        frames,
        100.0 * det_rate,
        quantile(&mut err2.clone(), 0.5),
        quantile(&mut err2.clone(), 0.95),
        quantile(&mut err3.clone(), 0.5),
        f1,
        100.0 * cw,
        quantile(&mut t_full.clone(), 0.5),
        quantile(&mut t_track.clone(), 0.5)
    );
    if json {
        println!("{out}");
    } else {
        println!("{}", serde_json::to_string_pretty(&out)?);
    }
    Ok(())
}

/// A PNG of a 128 px crop around the true tip: the frame | the masks (the detection's 120, the
/// rendered wire's 60, both 180), the detected tip (255, if any) and the truth (200) marked.
fn dump_png(
    path: &str,
    pixels: &[u8],
    det_mask: &[u8],
    true_mask: &[u8],
    n: usize,
    gt: [f64; 2],
    tip: Option<[f64; 2]>,
) -> anyhow::Result<()> {
    let (cx, cy) = (gt[0] as i64, gt[1] as i64);
    let half = 64i64;
    let side = (2 * half) as usize;
    let mut img = vec![0u8; side * side * 2];
    for yy in 0..side {
        for xx in 0..side {
            let (fx, fy) = (cx - half + xx as i64, cy - half + yy as i64);
            if fx < 0 || fy < 0 || fx >= n as i64 || fy >= n as i64 {
                continue;
            }
            let i = fy as usize * n + fx as usize;
            img[yy * side * 2 + xx] = pixels[i];
            img[yy * side * 2 + side + xx] = det_mask[i] * 120 + true_mask[i] * 60;
        }
    }
    for (p, v) in tip.map(|t| (t, 255u8)).into_iter().chain([(gt, 200u8)]) {
        let (x, y) = (p[0] as i64 - cx + half, p[1] as i64 - cy + half);
        if x >= 0 && y >= 0 && (x as usize) < side && (y as usize) < side {
            img[y as usize * side * 2 + side + x as usize] = v;
        }
    }
    vlpr_sim::render::write_png(path, side * 2, side, &img)?;
    Ok(())
}
