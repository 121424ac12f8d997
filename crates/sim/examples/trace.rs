//! Prints the expert's per-step trace of one episode (debugging aid).
//! `cargo run --release -p vlpr-sim --example trace -- coronary 0 1000`, or one episode of a tier
//! env: `... trace -- random carotid easy 7300000`
use vlpr_sim::anatomy::{AnatomyKind, generate};
use vlpr_sim::expert::Expert;
use vlpr_sim::{EndReason, Env, Scenario, SimConfig, TargetChoice};

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let arg = args.get(1).map_or("coronary", |s| s.as_str());
    let t: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(0);
    let seed: u64 = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(1000);
    let cfg = match std::env::var("VLPR_CONFIG") {
        Ok(p) => SimConfig::from_file(p)?,
        Err(_) => SimConfig::default(),
    };
    // `trace -- random KIND DIFFICULTY SEED`: one episode of a tier env (random instance and target).
    let mut env = if arg == "random" {
        let kind: AnatomyKind = args.get(2).map_or("carotid", |s| s.as_str()).parse()?;
        let difficulty: vlpr_sim::anatomy::Difficulty =
            args.get(3).map_or("easy", |s| s.as_str()).parse()?;
        let seed: u64 = args.get(4).and_then(|s| s.parse().ok()).unwrap_or(0);
        let mut env = Env::new(
            cfg,
            Scenario::Randomized {
                kinds: vec![kind],
                target: TargetChoice::Random,
                difficulty,
            },
        )?;
        env.reset(seed)?;
        env
    } else {
        let anatomy = match arg.parse::<AnatomyKind>() {
            Ok(kind) => generate(kind, None),
            Err(_) => vlpr_sim::anatomy::load_anatomy(arg)?,
        };
        let mut env = Env::new(cfg, Scenario::fixed(anatomy, TargetChoice::Index(t)))?;
        env.reset(seed)?;
        env
    };
    if let Some(w) = env.world() {
        let a = &w.anatomy;
        println!(
            "anatomy {} target {} path {:.1} mm bifs {:?}",
            a.name,
            a.targets[w.path.target].name,
            w.path.length_mm(),
            w.path
                .bifurcations
                .iter()
                .map(|b| (b.arc_mm, b.path_branch, b.other_branches.clone()))
                .collect::<Vec<_>>()
        );
        for (i, b) in a.branches.iter().enumerate() {
            let t0 = b.tangent_at_arc(2.0);
            let t1 = b.tangent_at_arc(b.length_mm() - 1.0);
            println!(
                "  branch {i} {} len {:.1} r0 {:.1} attach {:?} start_dir ({:.2},{:.2},{:.2}) end_dir ({:.2},{:.2},{:.2})",
                b.name,
                b.length_mm(),
                b.at_arc(0.0).1,
                b.attach
                    .as_ref()
                    .map(|x| (x.parent, (x.arc_mm * 10.0).round() / 10.0)),
                t0[0],
                t0[1],
                t0[2],
                t1[0],
                t1[1],
                t1[2]
            );
        }
    }
    let mut ex = Expert::default();
    loop {
        let a = ex.act(&env);
        let info = env.step(a)?.clone();
        let w = env.wire().map(|w| {
            (
                w.contact_forces_n()
                    .iter()
                    .cloned()
                    .enumerate()
                    .fold((0, 0.0), |m, (i, f)| if f > m.1 { (i, f) } else { m }),
                w.nodes_mm().len(),
            )
        });
        let rot = env.wire().map_or(0.0, |w| w.rotation_rad());
        let bd = info.bend_dir;
        let td = info.tip_dir;
        print!(
            "rot={:7.2} bend=({:5.2},{:5.2},{:5.2}) tip=({:5.2},{:5.2},{:5.2}) ",
            rot.to_degrees(),
            bd[0],
            bd[1],
            bd[2],
            td[0],
            td[1],
            td[2]
        );
        println!(
            "{:3} a=({:5.2},{:5.2}) s={:6.1} e={:4.2} br={} wrong={} ins={:6.1} fmax={:?} tipc={} rem={:6.1} nb={:?}",
            info.step,
            a[0],
            a[1],
            info.progress_mm,
            info.deviation_mm,
            info.tip_branch,
            info.wrong_branch,
            info.inserted_mm,
            w,
            info.tip_contact,
            info.remaining_mm,
            info.next_bifurcation_mm.map(|x| (x * 10.0).round() / 10.0)
        );
        if info.end != EndReason::Running {
            println!("{:?}", info.end);
            break;
        }
    }
    Ok(())
}
