//! Renders a frame and a tip crop of a synthetic wire in three hand-built Y-shaped anatomies
//! (coronary-, carotid- and renal-sized) to PNG, then measures rendering speed.
//!
//! ```text
//! cargo run --release -p vlpr-sim --example render_demo -- --out out/render [--seconds 2]
//! ```
//!
//! Prints one JSON line: `{"render_frames_per_s": ..., "render_crops_per_s": ...}`
//! (single-threaded, 512x512 frames and 64x64 crops with noise, blur and drift).

use anyhow::{Context, Result, bail};
use nalgebra::Vector3;
use std::path::PathBuf;
use std::time::{Duration, Instant};
use vlpr_sim::anatomy::{Anatomy, Attach, Branch};
use vlpr_sim::render::{Crop, Frame, RenderConfig, Renderer, write_png};

/// A gently curved polyline from `a` towards `b` with a sideways bow, `n` segments.
fn bowed(a: Vector3<f64>, b: Vector3<f64>, bow: Vector3<f64>, n: usize) -> Vec<Vector3<f64>> {
    (0..=n)
        .map(|i| {
            let t = i as f64 / n as f64;
            a + (b - a) * t + bow * (4.0 * t * (1.0 - t))
        })
        .collect()
}

fn taper(n: usize, r0: f64, r1: f64) -> Vec<f64> {
    (0..n)
        .map(|i| r0 + (r1 - r0) * i as f64 / (n.max(2) - 1) as f64)
        .collect()
}

/// A Y-shaped tree scaled by `s` (mm per unit), trunk radius `r_trunk`, child radius `r_child`.
fn y_tree(name: &str, s: f64, r_trunk: f64, r_child: f64, wire: &str) -> Anatomy {
    let trunk = bowed(
        Vector3::zeros(),
        Vector3::new(0.0, 60.0 * s, 0.0),
        Vector3::new(6.0 * s, 0.0, 3.0 * s),
        60,
    );
    let fork = trunk[trunk.len() - 1];
    let left = bowed(
        fork,
        fork + Vector3::new(-25.0 * s, 30.0 * s, 5.0 * s),
        Vector3::new(-3.0 * s, -2.0 * s, 0.0),
        40,
    );
    let right = bowed(
        fork,
        fork + Vector3::new(22.0 * s, 34.0 * s, -6.0 * s),
        Vector3::new(4.0 * s, -2.0 * s, 0.0),
        40,
    );
    let arc = |v: &[Vector3<f64>]| v.windows(2).map(|w| (w[1] - w[0]).norm()).sum::<f64>();
    let trunk_len = arc(&trunk);
    Anatomy {
        name: name.into(),
        branches: vec![
            Branch::new(
                "trunk",
                trunk.clone(),
                taper(trunk.len(), r_trunk, 0.8 * r_trunk),
                None,
            ),
            Branch::new(
                "left",
                left.clone(),
                taper(left.len(), r_child, 0.7 * r_child),
                Some(Attach {
                    parent: 0,
                    arc_mm: trunk_len,
                }),
            ),
            Branch::new(
                "right",
                right.clone(),
                taper(right.len(), r_child, 0.7 * r_child),
                Some(Attach {
                    parent: 0,
                    arc_mm: trunk_len,
                }),
            ),
        ],
        insertion_mm: trunk[0],
        insertion_dir: (trunk[1] - trunk[0])
            .try_normalize(1e-12)
            .unwrap_or_else(Vector3::y),
        targets: vec![],
        wire: wire.into(),
    }
}

/// A straight-ish wire along the trunk and 60% into the right child, tip first, ~1 mm nodes,
/// offset slightly from the centreline.
fn synthetic_wire(a: &Anatomy) -> Vec<Vector3<f64>> {
    let mut pts = Vec::new();
    for (bi, frac) in [(0usize, 1.0), (2usize, 0.6)] {
        let b = &a.branches[bi];
        let len = b.length_mm() * frac;
        let n = (len / 1.0).ceil().max(1.0) as usize;
        for i in 0..=n {
            let (p, r) = b.at_arc(len * i as f64 / n as f64);
            pts.push(p + Vector3::new(0.25 * r, 0.0, 0.0));
        }
    }
    pts.reverse();
    pts
}

/// On-CPU time of this thread, s (Linux `/proc/thread-self/schedstat`), to tell slow code from
/// a busy machine.
fn thread_cpu_s() -> Option<f64> {
    let text = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    let ns: f64 = text.split_whitespace().next()?.parse().ok()?;
    Some(ns * 1e-9)
}

/// Calls `f` for about `seconds` of wall-clock time; returns (calls per wall-clock second,
/// calls per on-CPU second if known).
fn measure(seconds: f64, mut f: impl FnMut(u64) -> Result<()>) -> Result<(f64, Option<f64>)> {
    let budget = Duration::from_secs_f64(seconds);
    let cpu0 = thread_cpu_s();
    let start = Instant::now();
    let mut n: u64 = 0;
    while start.elapsed() < budget || n == 0 {
        for _ in 0..16 {
            f(n)?;
            n += 1;
        }
    }
    let wall = start.elapsed().as_secs_f64();
    let cpu = match (cpu0, thread_cpu_s()) {
        (Some(a), Some(b)) if b > a => Some(n as f64 / (b - a)),
        _ => None,
    };
    Ok((n as f64 / wall, cpu))
}

fn main() -> Result<()> {
    let mut out = PathBuf::from("out/render");
    let mut seconds = 2.0;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--out" => out = args.next().context("--out needs a folder")?.into(),
            "--seconds" => seconds = args.next().context("--seconds needs a number")?.parse()?,
            "-h" | "--help" => {
                println!("render_demo [--out DIR] [--seconds S]");
                return Ok(());
            }
            other => bail!("unknown argument {other:?}"),
        }
    }
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let cfg = RenderConfig::default();
    let anatomies = [
        (y_tree("coronary_like", 1.0, 2.0, 1.4, "0.014"), 0.18),
        (y_tree("carotid_like", 3.0, 12.5, 4.0, "0.035"), 0.45),
        (y_tree("renal_like", 2.0, 9.0, 3.0, "0.035"), 0.45),
    ];
    let (mut frame, mut crop) = (Frame::new(), Crop::new());
    for (anatomy, radius) in &anatomies {
        let r = Renderer::new(anatomy, &cfg)?;
        let wire = synthetic_wire(anatomy);
        r.frame(&wire, *radius, 1, &mut frame)?;
        r.crop(&wire, *radius, 1, &mut crop)?;
        let (n, c) = (frame.size_px, crop.size_px);
        write_png(
            out.join(format!("{}_frame.png", anatomy.name)),
            n,
            n,
            &frame.pixels,
        )?;
        let mask: Vec<u8> = frame.mask.iter().map(|m| m * 255).collect();
        write_png(out.join(format!("{}_mask.png", anatomy.name)), n, n, &mask)?;
        write_png(
            out.join(format!("{}_crop.png", anatomy.name)),
            c,
            c,
            &crop.pixels,
        )?;
        eprintln!(
            "{}: {:.3} mm/px, tip at ({:.1}, {:.1}) px, {} mask px -> {}",
            anatomy.name,
            r.mm_per_px(),
            frame.tip_px[0],
            frame.tip_px[1],
            frame.mask.iter().filter(|&&m| m == 1).count(),
            out.display()
        );
    }
    let (anatomy, radius) = &anatomies[1];
    let r = Renderer::new(anatomy, &cfg)?;
    let wire = synthetic_wire(anatomy);
    let (fps, fps_cpu) = measure(seconds, |seed| {
        Ok(r.frame(&wire, *radius, seed, &mut frame)?)
    })?;
    let (cps, cps_cpu) = measure(seconds, |seed| Ok(r.crop(&wire, *radius, seed, &mut crop)?))?;
    if let (Some(f), Some(c)) = (fps_cpu, cps_cpu) {
        eprintln!("per on-CPU second: {f:.1} frames/s, {c:.1} crops/s");
    }
    println!("{{\"render_frames_per_s\": {fps:.1}, \"render_crops_per_s\": {cps:.1}}}");
    Ok(())
}
