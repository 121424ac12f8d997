//! Regenerates the shipped reference anatomies in `anatomies/` (repo root):
//! `coronary.json`, `carotid.json`, `renal.json` and the Slicer example folder.
//!
//! ```text
//! cargo run -p vlpr-sim --example write_anatomies [OUT_DIR]
//! ```

use std::path::PathBuf;
use vlpr_sim::anatomy::{AnatomyKind, generate, write_slicer_folder};

fn main() -> anyhow::Result<()> {
    let out = match std::env::args().nth(1) {
        Some(d) => PathBuf::from(d),
        None => PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../anatomies"),
    };
    std::fs::create_dir_all(&out)?;
    for kind in AnatomyKind::ALL {
        let a = generate(kind, None);
        let path = out.join(format!("{kind}.json"));
        a.write_json_file(&path)?;
        println!(
            "wrote {} ({} branches, {} targets)",
            path.display(),
            a.branches.len(),
            a.targets.len()
        );
    }
    let slicer = out.join("slicer-example");
    write_slicer_folder(&slicer_example(), &slicer, "LPS")?;
    println!("wrote {}", slicer.display());
    Ok(())
}

/// The Slicer example: the renal reference reduced to aorta, left renal and its anterior branch.
fn slicer_example() -> vlpr_sim::anatomy::Anatomy {
    let mut a = generate(AnatomyKind::Renal, None);
    let keep = ["Aorta", "LRA", "LRA_anterior"];
    let old = a.branches.clone();
    a.branches.retain(|b| keep.contains(&b.name.as_str()));
    for b in &mut a.branches {
        if let Some(att) = b.attach.as_mut() {
            let parent_name = &old[att.parent].name;
            att.parent = a_index(&keep, parent_name);
        }
    }
    let old_targets = a.targets.clone();
    a.targets = old_targets
        .into_iter()
        .filter_map(|mut t| {
            let name = &old[t.branch].name;
            keep.contains(&name.as_str()).then(|| {
                t.branch = a_index(&keep, name);
                t
            })
        })
        .collect();
    a.name = "slicer-example".into();
    a
}

fn a_index(keep: &[&str], name: &str) -> usize {
    keep.iter().position(|k| *k == name).unwrap_or(0)
}
