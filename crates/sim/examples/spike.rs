//! Debugging aid: random actions until a wall-force spike, then replays that step with per-iteration output.
use vlpr_sim::anatomy::{AnatomyKind, generate};
use vlpr_sim::rng::SplitMix64;
use vlpr_sim::{EndReason, Env, Scenario, SimConfig, TargetChoice};

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let kind: AnatomyKind = args.get(1).map_or("coronary", |s| s.as_str()).parse()?;
    let seed: u64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(1);
    let anatomy = generate(kind, None);
    let mut env = Env::new(
        SimConfig::default(),
        Scenario::fixed(anatomy, TargetChoice::Random),
    )?;
    let mut rng = SplitMix64::new(seed);
    for ep in 0..50u64 {
        env.reset(seed * 1000 + ep)?;
        loop {
            let snap = env.snapshot();
            let a = [rng.range(-0.4, 1.0), rng.range(-1.0, 1.0)];
            let prev_f = env.info()?.max_contact_force_n;
            let info = env.step(a)?.clone();
            if info.end == EndReason::UnsafeForce {
                println!(
                    "episode {ep} step {} action {a:?} force {:.3} (prev {prev_f:.3}) tip branch {} s {:.1}",
                    info.step, info.max_contact_force_n, info.tip_branch, info.progress_mm
                );
                if let Some(w) = env.wire() {
                    let f = w.contact_forces_n();
                    let n = w.nodes_mm();
                    for (k, (p, fk)) in n.iter().zip(f).enumerate() {
                        if *fk > 0.05 {
                            println!("  node {k} f {fk:.3} at {:.2} {:.2} {:.2}", p.x, p.y, p.z);
                        }
                    }
                }
                if let Some(s) = snap {
                    env.restore(&s);
                }
                vlpr_sim::wire::DIAGNOSTICS.store(true, std::sync::atomic::Ordering::Relaxed);
                let _ = env.step(a)?;
                return Ok(());
            }
            if info.end != EndReason::Running {
                break;
            }
        }
    }
    Ok(())
}
