//! Anatomy tools.
//!
//! `cargo run --release -p vlpr-sim --example anatomy -- inspect PATH [--config sim.toml]`
//! loads an anatomy (a `.json` file, a Slicer folder, or a generator name) and prints the tree:
//! branches with parent, length and radius range, each target's path length from the insertion and
//! the episode limits it gets, what the import did (pieces dropped, loops cut), and warnings: a
//! target path longer than the insertion limit, radii outside what the wire preset was validated
//! for, an insertion far from every centreline. The last line is one JSON object.
//!
//! `cargo run --release -p vlpr-sim --example anatomy -- export KIND|PATH OUT [--seed S] [--instance N]`
//! writes a realistic 3D Slicer export of an anatomy (a generator's reference instance, or its
//! randomised instance `N`, or a file) into folder `OUT` (see `write_realistic_slicer_export`);
//! `anatomy -- json KIND|PATH OUT.json [--instance N]` writes it as vlpr-anatomy JSON.

use vlpr_sim::SimConfig;
use vlpr_sim::anatomy::{
    Anatomy, AnatomyKind, ImportReport, RealisticExport, generate, load_anatomy_with_report,
    write_realistic_slicer_export,
};

fn usage() -> ! {
    eprintln!(
        "usage: anatomy inspect PATH|KIND [--config sim.toml]\n       anatomy export KIND|PATH OUT [--seed S] [--instance N | --params P.toml]\n       anatomy json KIND|PATH OUT.json [--instance N | --params P.toml]"
    );
    std::process::exit(2)
}

fn load(arg: &str, instance: Option<u64>) -> anyhow::Result<(Anatomy, ImportReport)> {
    Ok(match arg.parse::<AnatomyKind>() {
        Ok(kind) => (generate(kind, instance), ImportReport::default()),
        Err(_) => load_anatomy_with_report(arg)?,
    })
}

/// A generator's anatomy from a TOML file of its parameters (`--params`; unset keys keep the
/// reference values).
fn from_params(kind: &str, file: &str) -> anyhow::Result<Anatomy> {
    let text = std::fs::read_to_string(file)?;
    let a = match kind.parse::<AnatomyKind>()? {
        AnatomyKind::Coronary => {
            toml::from_str::<vlpr_sim::anatomy::CoronaryParams>(&text)?.build()
        }
        AnatomyKind::Carotid => toml::from_str::<vlpr_sim::anatomy::CarotidParams>(&text)?.build(),
        AnatomyKind::Renal => toml::from_str::<vlpr_sim::anatomy::RenalParams>(&text)?.build(),
    };
    a.validate()?;
    Ok(a)
}

fn inspect(path: &str, cfg: &SimConfig) -> anyhow::Result<()> {
    let (a, report) = load(path, None)?;
    let preset = cfg.wire_preset_for(&a)?;
    let wc = cfg.wire_config(preset);
    let mut warnings = report.warnings.clone();
    println!(
        "anatomy `{}`: {} branches, {} targets, wire {} (validated for lumen radii {:.1}-{:.1} mm)",
        a.name,
        a.branches.len(),
        a.targets.len(),
        a.wire,
        wc.validated_radius_mm[0],
        wc.validated_radius_mm[1]
    );
    let p = a.insertion_mm;
    println!(
        "insertion ({:.1}, {:.1}, {:.1}) direction ({:.2}, {:.2}, {:.2}), {:.2} mm from the given point",
        p.x,
        p.y,
        p.z,
        a.insertion_dir.x,
        a.insertion_dir.y,
        a.insertion_dir.z,
        report.insertion_offset_mm
    );
    for n in &report.notes {
        println!("note: {n}");
    }
    println!("branches:");
    let mut on_paths = vec![false; a.branches.len()];
    for t in &a.targets {
        for b in a.lineage(t.branch) {
            on_paths[b] = true;
        }
    }
    let mut branches_json = Vec::new();
    for (i, b) in a.branches.iter().enumerate() {
        let (lo, hi) = b
            .radii_mm
            .iter()
            .fold((f64::INFINITY, 0.0f64), |(lo, hi), &r| {
                (lo.min(r), hi.max(r))
            });
        let parent = b
            .attach
            .as_ref()
            .map(|t| format!("{} @ {:.1} mm", a.branches[t.parent].name, t.arc_mm))
            .unwrap_or_else(|| "(root)".into());
        println!(
            "  {:24} {:7.1} mm  radius {:5.2}-{:5.2} mm  parent {}",
            b.name,
            b.length_mm(),
            lo,
            hi,
            parent
        );
        let [vlo, vhi] = wc.validated_radius_mm;
        if on_paths[i] && (lo < vlo || hi > vhi) {
            warnings.push(format!(
                "branch `{}` has radii {lo:.2}-{hi:.2} mm, outside the {:.1}-{:.1} mm the {} wire preset was validated for",
                b.name, vlo, vhi, a.wire
            ));
        }
        branches_json.push(serde_json::json!({
            "name": b.name, "parent": b.attach.as_ref().map(|t| a.branches[t.parent].name.clone()),
            "attach_arc_mm": b.attach.as_ref().map(|t| t.arc_mm), "length_mm": b.length_mm(),
            "radius_min_mm": lo, "radius_max_mm": hi,
        }));
    }
    println!("targets:");
    let mut targets_json = Vec::new();
    for (i, t) in a.targets.iter().enumerate() {
        let path = a
            .target_path(i)
            .ok_or_else(|| anyhow::anyhow!("no path to target {}", t.name))?;
        let len = path.length_mm();
        let lim = cfg.episode.limits_for(len, wc.length_mm);
        let names: Vec<&str> = a
            .lineage(t.branch)
            .iter()
            .map(|&b| a.branches[b].name.as_str())
            .collect();
        println!(
            "  {:20} on {:20} at {:6.1} mm: path {:6.1} mm, {} bifurcations; limits {:.0} mm inserted, {} steps; via {}",
            t.name,
            a.branches[t.branch].name,
            t.arc_mm,
            len,
            path.bifurcations.len(),
            lim.max_inserted_mm,
            lim.max_steps,
            names.join(" > ")
        );
        if len > lim.max_inserted_mm {
            warnings.push(format!(
                "target `{}`: its path ({len:.0} mm) is longer than the insertion limit ({:.0} mm)",
                t.name, lim.max_inserted_mm
            ));
        }
        let needed = (len / cfg.episode.max_translate_mm).ceil() as u32;
        if needed > lim.max_steps {
            warnings.push(format!(
                "target `{}`: pushing its path at full speed takes {needed} steps, more than the step limit ({})",
                t.name, lim.max_steps
            ));
        }
        targets_json.push(serde_json::json!({
            "name": t.name, "branch": a.branches[t.branch].name, "arc_mm": t.arc_mm,
            "path_mm": len, "bifurcations": path.bifurcations.len(),
            "max_inserted_mm": lim.max_inserted_mm, "max_steps": lim.max_steps,
        }));
    }
    if report.insertion_offset_mm > report.insertion_radius_mm
        && !warnings.iter().any(|w| w.contains("insertion point"))
    {
        warnings.push(format!(
            "the insertion is {:.1} mm from every centreline (lumen radius there {:.1} mm)",
            report.insertion_offset_mm, report.insertion_radius_mm
        ));
    }
    for w in &warnings {
        println!("warning: {w}");
    }
    let out = serde_json::json!({
        "anatomy": a.name, "wire": a.wire, "branches": branches_json, "targets": targets_json,
        "insertion_offset_mm": report.insertion_offset_mm, "dropped": report.dropped,
        "loops_cut": report.loops_cut, "notes": report.notes, "warnings": warnings,
        "max_conditioning_offset_mm": report.max_conditioning_offset_mm,
    });
    println!("{}", serde_json::to_string(&out)?);
    Ok(())
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let Some(cmd) = args.first() else { usage() };
    let mut config: Option<String> = None;
    let mut seed = 1u64;
    let mut instance: Option<u64> = None;
    let mut params: Option<String> = None;
    let mut pos: Vec<String> = Vec::new();
    let mut it = args[1..].iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--config" => config = Some(it.next().cloned().unwrap_or_else(|| usage())),
            "--seed" => {
                seed = it
                    .next()
                    .and_then(|v| v.parse().ok())
                    .unwrap_or_else(|| usage())
            }
            "--instance" => {
                instance = Some(
                    it.next()
                        .and_then(|v| v.parse().ok())
                        .unwrap_or_else(|| usage()),
                )
            }
            "--params" => params = Some(it.next().cloned().unwrap_or_else(|| usage())),
            "-h" | "--help" => usage(),
            other => pos.push(other.to_string()),
        }
    }
    let cfg = match &config {
        Some(p) => SimConfig::from_file(p)?,
        None => SimConfig::default(),
    };
    match (cmd.as_str(), pos.as_slice()) {
        ("inspect", [path]) => inspect(path, &cfg),
        ("json", [src, out]) => {
            let a = match &params {
                Some(f) => from_params(src, f)?,
                None => load(src, instance)?.0,
            };
            a.write_json_file(out)?;
            println!(
                "{}",
                serde_json::json!({"anatomy": a.name, "out": out, "instance": instance})
            );
            Ok(())
        }
        ("export", [src, out]) => {
            let a = match &params {
                Some(f) => from_params(src, f)?,
                None => load(src, instance)?.0,
            };
            write_realistic_slicer_export(&a, out, &RealisticExport::with_seed(seed))?;
            println!(
                "{}",
                serde_json::json!({"anatomy": a.name, "out": out, "seed": seed, "instance": instance})
            );
            Ok(())
        }
        _ => usage(),
    }
}
