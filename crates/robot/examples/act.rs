//! Runs the Rust policy runtime on a batch of observations.
//!
//! `cargo run --release -p vlpr-robot --example act -- --policy P --obs IN.npy --out OUT.npy`
//!
//! IN.npy: N×obs_dim float32 (the policy's layout, `route` or `local`) (or float64) observations; OUT.npy: N×2 float32 actions (the
//! deterministic mean, squashed as the exported file says). Prints a JSON line with `n`, `obs_dim`
//! and the mean time per action.
use std::path::PathBuf;
use vlpr_robot::npy;
use vlpr_robot::policy::Policy;

fn main() -> anyhow::Result<()> {
    let mut policy = None;
    let mut obs = None;
    let mut out = None;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        let mut val = || {
            args.next()
                .ok_or_else(|| anyhow::anyhow!("{a} needs a value"))
        };
        match a.as_str() {
            "--policy" => policy = Some(PathBuf::from(val()?)),
            "--obs" => obs = Some(PathBuf::from(val()?)),
            "--out" => out = Some(PathBuf::from(val()?)),
            other => anyhow::bail!(
                "unknown argument {other:?}\nusage: act --policy P --obs IN.npy --out OUT.npy"
            ),
        }
    }
    let (Some(policy), Some(obs), Some(out)) = (policy, obs, out) else {
        anyhow::bail!("usage: act --policy P --obs IN.npy --out OUT.npy");
    };
    let mut p = Policy::load(&policy)?;
    let (x, n, d) = npy::read_f32_2d(&obs)?;
    if d != p.obs_dim() {
        anyhow::bail!(
            "{}: {d} columns, the {} policy takes {}",
            obs.display(),
            p.obs_mode(),
            p.obs_dim()
        );
    }
    let t = std::time::Instant::now();
    let y = p.act_batch(&x)?;
    let us = t.elapsed().as_secs_f64() * 1e6 / n.max(1) as f64;
    npy::write_f32_2d(&out, &y, n, 2)?;
    println!(
        "{}",
        serde_json::json!({"n": n, "obs_dim": d, "layout": p.obs_mode().as_str(), "us_per_action": us, "out": out.display().to_string()})
    );
    Ok(())
}
