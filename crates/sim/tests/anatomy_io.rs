//! Anatomy files and generators: JSON round trip, malformed input, Slicer folders, shipped files,
//! generator validity, target paths and geometric sanity (clearance, smoothness, angles).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use nalgebra::Vector3;
use serde_json::{Value, json};
use std::path::{Path, PathBuf};
use vlpr_sim::anatomy::{
    Anatomy, AnatomyError, AnatomyKind, ConditioningOptions, RealisticExport, SlicerOptions,
    generate, load_anatomy, load_anatomy_with_report, load_slicer_folder,
    load_slicer_folder_with_report, write_realistic_slicer_export, write_slicer_folder,
};

/// Slicer options that take the curves exactly as written (no conditioning).
fn raw_options() -> SlicerOptions {
    SlicerOptions {
        conditioning: Some(ConditioningOptions::off()),
        ..Default::default()
    }
}

fn repo_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// A fresh scratch folder under the system temp dir.
fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("vlpr-anatomy-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn assert_close(a: &Anatomy, b: &Anatomy, tol: f64) {
    assert_eq!(a.name, b.name);
    assert_eq!(a.wire, b.wire);
    assert!((a.insertion_mm - b.insertion_mm).norm() <= tol);
    assert!((a.insertion_dir - b.insertion_dir).norm() <= tol);
    assert_eq!(a.branches.len(), b.branches.len());
    for (x, y) in a.branches.iter().zip(&b.branches) {
        assert_eq!(x.name, y.name);
        assert_eq!(x.points_mm.len(), y.points_mm.len(), "{}", x.name);
        for (p, q) in x.points_mm.iter().zip(&y.points_mm) {
            assert!((p - q).norm() <= tol, "{}: {p} vs {q}", x.name);
        }
        for (r, s) in x.radii_mm.iter().zip(&y.radii_mm) {
            assert!((r - s).abs() <= tol, "{}", x.name);
        }
        match (&x.attach, &y.attach) {
            (None, None) => {}
            (Some(u), Some(v)) => {
                assert_eq!(u.parent, v.parent);
                assert!((u.arc_mm - v.arc_mm).abs() <= tol);
            }
            _ => panic!("attach differs for {}", x.name),
        }
    }
    assert_eq!(a.targets.len(), b.targets.len());
    for (s, t) in a.targets.iter().zip(&b.targets) {
        assert_eq!((&s.name, s.branch), (&t.name, t.branch));
        assert!((s.arc_mm - t.arc_mm).abs() <= tol);
    }
}

// ---------------------------------------------------------------------------------------------
// JSON

#[test]
fn json_round_trip_through_a_file() {
    let dir = scratch("roundtrip");
    for kind in AnatomyKind::ALL {
        for seed in [None, Some(11)] {
            let a = generate(kind, seed);
            let path = dir.join(format!("{kind}.json"));
            a.write_json_file(&path).unwrap();
            let b = Anatomy::from_json_file(&path).unwrap();
            assert_close(&a, &b, 1e-9);
            // Written files re-read exactly: write(read(x)) == x byte for byte.
            let text = std::fs::read_to_string(&path).unwrap();
            assert_eq!(b.to_json_string().unwrap(), text);
            assert_eq!(load_anatomy(&path).unwrap(), b);
        }
    }
    // Atomic write leaves no temporary files behind.
    let names: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(names.iter().all(|n| !n.starts_with('.')), "{names:?}");
    std::fs::remove_dir_all(&dir).unwrap();
}

fn reference_value() -> Value {
    serde_json::from_str(
        &generate(AnatomyKind::Coronary, None)
            .to_json_string()
            .unwrap(),
    )
    .unwrap()
}

fn branch_mut<'a>(v: &'a mut Value, name: &str) -> &'a mut Value {
    v["branches"]
        .as_array_mut()
        .unwrap()
        .iter_mut()
        .find(|b| b["name"] == name)
        .unwrap()
}

/// Writes `v` to a file, loads it and returns the error (which must name the file).
fn load_err(v: &Value, file: &str) -> AnatomyError {
    let dir = scratch(file);
    let path = dir.join(format!("{file}.json"));
    std::fs::write(&path, serde_json::to_string_pretty(v).unwrap()).unwrap();
    let e = Anatomy::from_json_file(&path).unwrap_err();
    assert!(
        e.to_string().contains(&path.display().to_string()),
        "error does not name the file: {e}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
    e
}

#[test]
fn nan_coordinate_is_named() {
    let mut a = generate(AnatomyKind::Coronary, None);
    a.branches[1].points_mm[7].z = f64::NAN;
    let e = a.validate().unwrap_err();
    assert!(
        matches!(e, AnatomyError::NonFiniteCoordinate { point: 7, .. }),
        "{e}"
    );
    assert!(e.to_string().contains("branch `LAD` point 7"), "{e}");
    assert!(a.to_json_string().is_err(), "NaN must not be written");
    // JSON has no NaN: the token is a parse error with its line and column.
    let e =
        Anatomy::from_json_str("{\"format\": \"vlpr-anatomy\", \"version\": 1,\n \"name\": NaN}")
            .unwrap_err();
    assert!(matches!(e, AnatomyError::Json { line: 2, .. }), "{e}");
}

#[test]
fn zero_and_negative_radius_are_named() {
    let mut v = reference_value();
    branch_mut(&mut v, "LCx")["radii_mm"][5] = json!(0.0);
    let e = load_err(&v, "zero-radius");
    assert!(
        matches!(
            e.root_cause(),
            AnatomyError::NonPositiveRadius { point: 5, .. }
        ),
        "{e}"
    );
    assert!(e.to_string().contains("branch `LCx` point 5"), "{e}");

    let mut v = reference_value();
    branch_mut(&mut v, "D1")["radii_mm"][0] = json!(-0.5);
    let e = load_err(&v, "negative-radius");
    assert!(
        matches!(
            e.root_cause(),
            AnatomyError::NonPositiveRadius { point: 0, .. }
        ),
        "{e}"
    );
    assert!(e.to_string().contains("`D1` point 0"), "{e}");
}

#[test]
fn single_point_branch_is_named() {
    let mut v = reference_value();
    let b = branch_mut(&mut v, "OM1");
    b["points_mm"] = json!([[0.0, 0.0, 0.0]]);
    b["radii_mm"] = json!([1.0]);
    let e = load_err(&v, "one-point");
    assert!(
        matches!(e.root_cause(), AnatomyError::TooFewPoints { count: 1, .. }),
        "{e}"
    );
    assert!(e.to_string().contains("`OM1`"), "{e}");
}

#[test]
fn dangling_parent_is_named() {
    let mut v = reference_value();
    branch_mut(&mut v, "D1")["parent"] = json!("LAD_typo");
    let e = load_err(&v, "dangling");
    assert!(
        matches!(e.root_cause(), AnatomyError::DanglingParent { .. }),
        "{e}"
    );
    assert!(
        e.to_string().contains("`D1`") && e.to_string().contains("`LAD_typo`"),
        "{e}"
    );
}

#[test]
fn target_outside_branch_is_named() {
    let mut v = reference_value();
    v["targets"][1]["arc_mm"] = json!(1000.0);
    let e = load_err(&v, "target-outside");
    assert!(
        matches!(e.root_cause(), AnatomyError::TargetArcOutside { .. }),
        "{e}"
    );
    assert!(e.to_string().contains("target `LCx_distal`"), "{e}");
    let mut v = reference_value();
    v["targets"][0]["branch"] = json!("RCA");
    let e = load_err(&v, "target-branch");
    assert!(
        matches!(e.root_cause(), AnatomyError::TargetBranchMissing { .. }),
        "{e}"
    );
}

#[test]
fn unknown_key_names_key_line_and_column() {
    let text = generate(AnatomyKind::Coronary, None)
        .to_json_string()
        .unwrap();
    let text = text.replacen("\"wire\":", "\"colour\": \"red\",\n  \"wire\":", 1);
    let line_of_key = text.lines().position(|l| l.contains("\"colour\"")).unwrap() + 1;
    let e = Anatomy::from_json_str(&text).unwrap_err();
    let AnatomyError::UnknownKey {
        key, line, column, ..
    } = &e
    else {
        panic!("wrong variant: {e}")
    };
    assert_eq!(key, "colour");
    assert_eq!(*line, line_of_key);
    assert!(*column > 0);
    assert!(e.to_string().contains(&format!(":{line_of_key}:")), "{e}");
    // Also inside a branch.
    let mut v = reference_value();
    branch_mut(&mut v, "LAD")["colour"] = json!("red");
    let e = load_err(&v, "unknown-key");
    assert!(
        matches!(&e, AnatomyError::UnknownKey { key, .. } if key == "colour"),
        "{e}"
    );
}

#[test]
fn cycle_is_reported() {
    let mut v = reference_value();
    branch_mut(&mut v, "LAD")["parent"] = json!("D1");
    let e = load_err(&v, "cycle");
    let AnatomyError::Cycle { cycle } = e.root_cause() else {
        panic!("wrong variant: {e}")
    };
    assert!(
        cycle.contains(&"LAD".to_string()) && cycle.contains(&"D1".to_string()),
        "{e}"
    );
}

#[test]
fn wrong_format_and_version_are_reported() {
    let mut v = reference_value();
    v["format"] = json!("something-else");
    assert!(matches!(
        load_err(&v, "format"),
        AnatomyError::WrongFormat { .. }
    ));
    let mut v = reference_value();
    v["version"] = json!(2);
    assert!(matches!(
        load_err(&v, "version"),
        AnatomyError::UnsupportedVersion { found: 2, .. }
    ));
    let e = Anatomy::from_json_str("{ \"format\": \"vlpr-anatomy\", ").unwrap_err();
    assert!(matches!(e, AnatomyError::Json { .. }), "{e}");
}

#[test]
fn parents_may_come_after_children_in_the_file() {
    let mut v = reference_value();
    v["branches"].as_array_mut().unwrap().reverse();
    let a = Anatomy::from_json_str(&v.to_string()).unwrap();
    assert_eq!(a.branches[0].name, "LM");
    let reference = generate(AnatomyKind::Coronary, None);
    for (i, b) in a.branches.iter().enumerate() {
        let r = &reference.branches[reference.branch_index(&b.name).unwrap()];
        assert_eq!(b.points_mm.len(), r.points_mm.len());
        assert!(
            b.points_mm
                .iter()
                .zip(&r.points_mm)
                .all(|(p, q)| (p - q).norm() < 1e-9),
            "{}",
            b.name
        );
        if let (Some(x), Some(y)) = (&b.attach, &r.attach) {
            assert!(x.parent < i);
            assert_eq!(a.branches[x.parent].name, reference.branches[y.parent].name);
        }
    }
    for t in &a.targets {
        assert_eq!(
            a.branches[t.branch].name,
            reference.branches[reference.targets[reference.target_index(&t.name).unwrap()].branch]
                .name
        );
    }
}

#[test]
fn load_anatomy_rejects_other_paths() {
    let dir = scratch("other");
    let p = dir.join("tree.vtp");
    std::fs::write(&p, "x").unwrap();
    assert!(matches!(
        load_anatomy(&p),
        Err(AnatomyError::UnsupportedPath { .. })
    ));
    assert!(matches!(
        load_anatomy(dir.join("missing.json")),
        Err(AnatomyError::Io { .. })
    ));
    std::fs::remove_dir_all(&dir).unwrap();
}

// ---------------------------------------------------------------------------------------------
// Slicer

#[test]
fn slicer_round_trip_lps_and_ras() {
    for frame in ["LPS", "RAS"] {
        for kind in AnatomyKind::ALL {
            let a = generate(kind, None);
            let dir = scratch(&format!("slicer-{frame}-{kind}"));
            write_slicer_folder(&a, &dir, frame).unwrap();
            let b = load_slicer_folder(&dir, &raw_options()).unwrap();
            assert_close(&a, &b, 1e-9);
            std::fs::remove_dir_all(&dir).unwrap();
        }
    }
}

fn curve_file(name: &str, cs: &str, points: &[[f64; 3]], radii: Option<&[f64]>) -> Value {
    let cps: Vec<Value> = points
        .iter()
        .enumerate()
        .map(|(i, p)| json!({"id": i.to_string(), "label": "", "position": p, "orientation": [1,0,0,0,1,0,0,0,1], "selected": true}))
        .collect();
    let mut meas = vec![json!({"name": "length", "enabled": false, "value": 0.0})];
    if let Some(r) = radii {
        meas.push(
            json!({"name": "Radius", "enabled": true, "units": "mm", "controlPointValues": r}),
        );
    }
    json!({"@schema": "x", "markups": [{"type": "Curve", "coordinateSystem": cs, "coordinateUnits": "mm",
        "name": name, "locked": false, "controlPoints": cps, "measurements": meas,
        "display": {"visibility": true}}]})
}

fn write(dir: &Path, file: &str, v: &Value) {
    std::fs::write(dir.join(file), serde_json::to_string_pretty(v).unwrap()).unwrap();
}

const SIDE_TOML: &str = "name = \"y\"\nwire = \"0.035\"\n[insertion]\npoint_mm = [0.0, 0.0, 0.0]\ndirection = [0.0, 0.0, 2.0]\n[[targets]]\nname = \"T\"\nbranch = \"left\"\narc_mm = 10.0\n";

/// A hand-made Y: a trunk along +z (RAS) and two children; `left` starts 1.5 mm off the trunk.
fn hand_made_y(dir: &Path, cs: &str) {
    let f = if cs == "LPS" { -1.0 } else { 1.0 };
    let trunk: Vec<[f64; 3]> = (0..=40).map(|i| [0.0, 0.0, i as f64]).collect();
    let left: Vec<[f64; 3]> = (0..=20)
        .map(|i| [f * (1.5 + i as f64), 0.0, 40.0 + i as f64])
        .collect();
    let right: Vec<[f64; 3]> = (0..=20)
        .map(|i| [-f * i as f64, 0.0, 40.0 + i as f64])
        .collect();
    write(
        dir,
        "trunk.mrk.json",
        &curve_file("trunk", cs, &trunk, Some(&[5.0; 41])),
    );
    write(
        dir,
        "left.mrk.json",
        &curve_file("left", cs, &left, Some(&[2.0; 21])),
    );
    write(
        dir,
        "right.mrk.json",
        &curve_file("", cs, &right, Some(&[2.0; 21])),
    );
    std::fs::write(dir.join("anatomy.toml"), SIDE_TOML).unwrap();
}

#[test]
fn slicer_hand_made_folder_in_lps_and_ras() {
    let mut loaded = Vec::new();
    for cs in ["LPS", "RAS"] {
        let dir = scratch(&format!("y-{cs}"));
        hand_made_y(&dir, cs);
        let a = load_slicer_folder(&dir, &SlicerOptions::default()).unwrap();
        assert_eq!(a.branches[0].name, "trunk");
        let left = &a.branches[a.branch_index("left").unwrap()];
        // Snapped onto the trunk's end; RAS +x either way.
        assert!((left.points_mm[0] - Vector3::new(0.0, 0.0, 40.0)).norm() < 1e-9);
        assert!(left.points_mm[5].x > 0.0);
        assert!(
            a.branch_index("right").is_some(),
            "unnamed curve takes the file stem"
        );
        assert!((a.insertion_dir.norm() - 1.0).abs() < 1e-12);
        assert_eq!(a.target_path(0).unwrap().bifurcations.len(), 1);
        // A tighter tolerance leaves `left` unattached: it is dropped with a note, and the target
        // on it is an error that says so (not a "cycle", not a second root).
        let e = load_slicer_folder(
            &dir,
            &SlicerOptions {
                attach_tolerance_mm: Some(1.0),
                ..Default::default()
            },
        )
        .unwrap_err();
        assert!(
            e.to_string().contains("not on a path from the insertion")
                && e.to_string().contains("`left`"),
            "{e}"
        );
        loaded.push(a);
        std::fs::remove_dir_all(&dir).unwrap();
    }
    assert_close(&loaded[0], &loaded[1], 1e-12);
}

#[test]
fn slicer_missing_radius_names_the_file() {
    let dir = scratch("no-radius");
    hand_made_y(&dir, "LPS");
    let pts: Vec<[f64; 3]> = (0..=20).map(|i| [0.0, i as f64, 40.0]).collect();
    write(
        &dir,
        "norad.mrk.json",
        &curve_file("norad", "LPS", &pts, None),
    );
    let e = load_anatomy(&dir).unwrap_err();
    assert!(matches!(e, AnatomyError::SlicerMissingRadius { .. }), "{e}");
    assert!(e.to_string().contains("norad.mrk.json"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn slicer_side_file_unknown_key_is_reported() {
    let dir = scratch("toml-key");
    hand_made_y(&dir, "RAS");
    std::fs::write(dir.join("anatomy.toml"), format!("{SIDE_TOML}colour = 3\n")).unwrap();
    let e = load_anatomy(&dir).unwrap_err();
    assert!(
        matches!(&e, AnatomyError::UnknownKey { key, .. } if key == "colour"),
        "{e}"
    );
    assert!(e.to_string().contains("anatomy.toml"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn shipped_slicer_example_loads() {
    let dir = repo_root().join("anatomies/slicer-example");
    let raw = load_slicer_folder(&dir, &raw_options()).unwrap();
    assert_eq!(raw.branches.len(), 3);
    let renal = generate(AnatomyKind::Renal, None);
    for b in &raw.branches {
        let r = &renal.branches[renal.branch_index(&b.name).unwrap()];
        assert!(
            (b.points_mm[3] - r.points_mm[3]).norm() < 1e-9,
            "{} LPS → RAS",
            b.name
        );
    }
    // Conditioned (the default): within half a radius of the raw centreline, same targets.
    let a = load_anatomy(&dir).unwrap();
    for b in &a.branches {
        let r = &renal.branches[renal.branch_index(&b.name).unwrap()];
        for p in &b.points_mm {
            let (arc, d) = r.project(p);
            assert!(d <= 0.5 * r.at_arc(arc).1 + 1e-9, "{}: {d}", b.name);
        }
    }
    for i in 0..a.targets.len() {
        assert!(a.target_path(i).unwrap().length_mm() > 20.0);
    }
}

// ---------------------------------------------------------------------------------------------
// Realistic exports (resampled, jittered, reversed, LPS, pieces behind the insertion)

fn export_of(a: &Anatomy, seed: u64, name: &str) -> PathBuf {
    let dir = scratch(name);
    write_realistic_slicer_export(a, &dir, &RealisticExport::with_seed(seed)).unwrap();
    dir
}

#[test]
fn realistic_exports_import_back_onto_the_clean_tree() {
    for kind in AnatomyKind::ALL {
        for (inst, seed) in [(None, 1u64), (Some(5), 2), (Some(8), 3)] {
            let clean = generate(kind, inst);
            let dir = export_of(&clean, seed, &format!("real-{kind}-{seed}"));
            // Nothing in the files carries a branch name in its file name.
            for e in std::fs::read_dir(&dir).unwrap() {
                let n = e.unwrap().file_name().to_string_lossy().into_owned();
                assert!(n == "anatomy.toml" || n.starts_with("Centerline_"), "{n}");
            }
            let (a, report) = load_slicer_folder_with_report(&dir, &SlicerOptions::default())
                .unwrap_or_else(|e| panic!("{kind} {seed}: {e}"));
            let tag = format!("{kind} {inst:?} export {seed}");
            // The same branches by name (the pieces behind the insertion dropped, with notes).
            let mut names: Vec<&str> = a.branches.iter().map(|b| b.name.as_str()).collect();
            let mut want: Vec<&str> = clean.branches.iter().map(|b| b.name.as_str()).collect();
            names.sort_unstable();
            want.sort_unstable();
            assert_eq!(names, want, "{tag}");
            assert_eq!(
                a.branches[0].name, clean.branches[0].name,
                "{tag}: rooted at the insertion"
            );
            assert!(
                report.dropped.iter().any(|d| d.ends_with("_behind_branch")),
                "{tag}"
            );
            assert!(
                report
                    .notes
                    .iter()
                    .any(|n| n.contains("behind the insertion")),
                "{tag}"
            );
            assert!(report.warnings.is_empty(), "{tag}: {:?}", report.warnings);
            assert!((a.insertion_mm - clean.insertion_mm).norm() < 0.6, "{tag}");
            assert!(a.insertion_dir.dot(&clean.insertion_dir) > 0.98, "{tag}");
            // Parents as in the clean tree; each conditioned branch near the clean centreline and
            // smooth (the raw export turns by tens of degrees between points).
            for b in &a.branches {
                let cb = &clean.branches[clean.branch_index(&b.name).unwrap()];
                let parent = |x: &Anatomy, br: &vlpr_sim::anatomy::Branch| {
                    br.attach
                        .as_ref()
                        .map(|t| x.branches[t.parent].name.clone())
                };
                assert_eq!(parent(&a, b), parent(&clean, cb), "{tag} {}", b.name);
                for p in &b.points_mm[1..] {
                    let (arc, d) = cb.project(p);
                    assert!(
                        d <= 0.5 * cb.at_arc(arc).1 + 0.55,
                        "{tag} {}: {d:.2} mm off the clean centreline",
                        b.name
                    );
                }
                // Smooth: at most ~0.35 rad between 1 mm points where a child turns off its
                // (pinned) start, ~0.15 rad beyond its first 6 mm.
                let turn = vlpr_sim::anatomy::condition::max_turn_rad(&b.points_mm);
                assert!(turn < 0.35, "{tag} {}: turn {turn:.3} rad", b.name);
                let turn = vlpr_sim::anatomy::condition::max_turn_rad(
                    &b.points_mm[6.min(b.points_mm.len() - 1)..],
                );
                assert!(
                    turn < 0.15,
                    "{tag} {}: turn {turn:.3} rad past 6 mm",
                    b.name
                );
            }
            // Targets at the same places; paths as long as the clean ones within 3 %.
            for (i, t) in a.targets.iter().enumerate() {
                let ct = &clean.targets[clean.target_index(&t.name).unwrap()];
                let p = a.branches[t.branch].at_arc(t.arc_mm).0;
                let q = clean.branches[ct.branch].at_arc(ct.arc_mm).0;
                assert!(
                    (p - q).norm() < 1.5,
                    "{tag} {}: {:.2} mm",
                    t.name,
                    (p - q).norm()
                );
                let (la, lc) = (
                    a.target_path(i).unwrap().length_mm(),
                    clean
                        .target_path(clean.target_index(&t.name).unwrap())
                        .unwrap()
                        .length_mm(),
                );
                assert!(
                    (la - lc).abs() < 0.03 * lc + 2.0,
                    "{tag} {}: {la} vs {lc}",
                    t.name
                );
            }
            std::fs::remove_dir_all(&dir).unwrap();
        }
    }
}

#[test]
fn a_realistic_export_without_conditioning_is_jagged() {
    let clean = generate(AnatomyKind::Carotid, None);
    let dir = export_of(&clean, 4, "jagged");
    let a = load_slicer_folder(&dir, &raw_options()).unwrap();
    let aorta = &a.branches[0];
    assert!(vlpr_sim::anatomy::condition::max_turn_rad(&aorta.points_mm) > 0.3);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn missing_side_file_prints_a_template() {
    let dir = export_of(&generate(AnatomyKind::Renal, None), 1, "no-side");
    std::fs::remove_file(dir.join("anatomy.toml")).unwrap();
    let e = load_anatomy(&dir).unwrap_err();
    let msg = e.to_string();
    assert!(matches!(e, AnatomyError::SlicerNoSideFile { .. }), "{e}");
    for needle in [
        "anatomy.toml",
        "[insertion]",
        "point_mm",
        "[[targets]]",
        "`LRA`",
        "frame",
    ] {
        assert!(msg.contains(needle), "{needle} missing in: {msg}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_missing_parent_curve_is_named_not_a_cycle() {
    let clean = generate(AnatomyKind::Carotid, None);
    let dir = export_of(&clean, 2, "no-parent");
    // Delete the LCCA's curve file: LICA and LECA hang off nothing.
    for e in std::fs::read_dir(&dir).unwrap() {
        let p = e.unwrap().path();
        let text = std::fs::read_to_string(&p).unwrap();
        if p.extension().is_some_and(|x| x == "json")
            && (text.contains("\"name\": \"LCCA\"") || text.contains("\"LCCA-1\""))
        {
            std::fs::remove_file(&p).unwrap();
        }
    }
    let e = load_anatomy(&dir).unwrap_err();
    let msg = e.to_string();
    assert!(!msg.contains("cycle"), "{msg}");
    assert!(
        msg.contains("LICA") && msg.contains("not on a path from the insertion"),
        "{msg}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn insertion_frame_lps_or_ras_gives_the_same_tree() {
    let clean = generate(AnatomyKind::Carotid, None);
    let dir = export_of(&clean, 6, "frames");
    let a = load_anatomy(&dir).unwrap();
    // Rewrite the side file's points in RAS.
    let side = std::fs::read_to_string(dir.join("anatomy.toml")).unwrap();
    let mut v: toml::Value = toml::from_str(&side).unwrap();
    let flip = |x: &mut toml::Value| {
        let arr = x.as_array_mut().unwrap();
        for c in arr.iter_mut().take(2) {
            let f = -c.as_float().unwrap();
            *c = toml::Value::Float(f);
        }
    };
    v["frame"] = toml::Value::String("RAS".into());
    flip(&mut v["insertion"]["point_mm"]);
    flip(&mut v["insertion"]["direction"]);
    for t in v["targets"].as_array_mut().unwrap() {
        flip(&mut t["point_mm"]);
    }
    std::fs::write(dir.join("anatomy.toml"), toml::to_string(&v).unwrap()).unwrap();
    let b = load_anatomy(&dir).unwrap();
    assert_close(&a, &b, 1e-9);
    // The insertion given in the wrong frame lands far from every vessel: a warning says so.
    v["frame"] = toml::Value::String("LPS".into());
    std::fs::write(dir.join("anatomy.toml"), toml::to_string(&v).unwrap()).unwrap();
    match load_anatomy_with_report(&dir) {
        Ok((_, r)) => assert!(
            r.warnings.iter().any(|w| w.contains("outside the lumen")),
            "{:?}",
            r.warnings
        ),
        Err(e) => assert!(e.to_string().contains("insertion"), "{e}"),
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A trunk with two arms that rejoin one vessel (two vertebral arteries joining the basilar).
#[test]
fn a_loop_is_cut_at_its_narrowest_join_with_a_warning() {
    let dir = scratch("loop");
    let trunk: Vec<[f64; 3]> = (0..=60).map(|i| [0.0, 0.0, i as f64]).collect();
    // Left arm from z = 20 out to x = -15 and up to (0, 0, 100); right arm from z = 40 likewise.
    let arm = |z0: f64, side: f64| -> Vec<[f64; 3]> {
        (0..=60)
            .map(|i| {
                let t = i as f64 / 60.0;
                let x = side * 15.0 * (std::f64::consts::PI * t).sin();
                [x, 0.0, z0 + (100.0 - z0) * t]
            })
            .collect()
    };
    let basilar: Vec<[f64; 3]> = (0..=30).map(|i| [0.0, 0.0, 100.0 + i as f64]).collect();
    write(
        &dir,
        "a.mrk.json",
        &curve_file("trunk", "RAS", &trunk, Some(&[5.0; 61])),
    );
    write(
        &dir,
        "b.mrk.json",
        &curve_file("LVA", "RAS", &arm(20.0, -1.0), Some(&[2.0; 61])),
    );
    write(
        &dir,
        "c.mrk.json",
        &curve_file("RVA", "RAS", &arm(40.0, 1.0), Some(&[1.5; 61])),
    );
    write(
        &dir,
        "d.mrk.json",
        &curve_file("BA", "RAS", &basilar, Some(&[2.5; 31])),
    );
    std::fs::write(
        dir.join("anatomy.toml"),
        "frame = \"RAS\"\n[insertion]\npoint_mm = [0.0, 0.0, 0.0]\n[[targets]]\nname = \"T\"\nbranch = \"BA\"\narc_mm = 20.0\n",
    )
    .unwrap();
    let (a, r) = load_slicer_folder_with_report(&dir, &SlicerOptions::default()).unwrap();
    assert_eq!(r.loops_cut, vec!["RVA".to_string()], "{:?}", r.warnings);
    assert!(
        r.warnings
            .iter()
            .any(|w| w.contains("loop") && w.contains("RVA"))
    );
    // The basilar hangs off the wider arm; every vessel is kept.
    let ba = &a.branches[a.branch_index("BA").unwrap()];
    assert_eq!(a.branches[ba.attach.as_ref().unwrap().parent].name, "LVA");
    assert_eq!(a.branches.len(), 4);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_target_by_arc_on_a_reversed_curve_and_an_ambiguous_insertion() {
    let dir = scratch("reversed-arc");
    hand_made_y(&dir, "RAS");
    // Write `left` reversed: its last point now lies off the trunk's end.
    let mut left: Vec<[f64; 3]> = (0..=20)
        .map(|i| [1.5 + i as f64, 0.0, 40.0 + i as f64])
        .collect();
    left.reverse();
    write(
        &dir,
        "left.mrk.json",
        &curve_file("left", "RAS", &left, Some(&[2.0; 21])),
    );
    // Target 10 mm along the curve as written = 10 mm from its distal end (21.5, 0, 60).
    let a = load_slicer_folder(&dir, &raw_options()).unwrap();
    let t = &a.targets[0];
    let want = Vector3::new(21.5, 0.0, 60.0) - Vector3::new(1.0, 0.0, 1.0) * (10.0 / 2f64.sqrt());
    let got = a.branches[t.branch].at_arc(t.arc_mm).0;
    assert!((got - want).norm() < 1e-6, "{got}");
    // An insertion where three vessels meet needs a direction.
    std::fs::write(
        dir.join("anatomy.toml"),
        "frame = \"RAS\"\n[insertion]\npoint_mm = [0.0, 0.0, 40.0]\n[[targets]]\nname = \"T\"\nbranch = \"left\"\narc_mm = 5.0\n",
    )
    .unwrap();
    let e = load_anatomy(&dir).unwrap_err();
    assert!(e.to_string().contains("direction"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}

// ---------------------------------------------------------------------------------------------
// Shipped files and generators

#[test]
fn shipped_json_files_match_the_generators() {
    for kind in AnatomyKind::ALL {
        let path = repo_root().join(format!("anatomies/{kind}.json"));
        let shipped = load_anatomy(&path).unwrap_or_else(|e| panic!("{e}"));
        assert_close(&shipped, &generate(kind, None), 1e-9);
    }
}

#[test]
fn every_generator_reference_and_50_seeds_validate() {
    for kind in AnatomyKind::ALL {
        generate(kind, None).validate().unwrap();
        for seed in 0..50u64 {
            let a = generate(kind, Some(seed));
            a.validate()
                .unwrap_or_else(|e| panic!("{kind} seed {seed}: {e}"));
            assert_eq!(a, generate(kind, Some(seed)), "deterministic");
        }
    }
}

#[test]
fn target_paths_exist_are_long_and_cross_a_bifurcation() {
    for kind in AnatomyKind::ALL {
        for seed in [None, Some(1), Some(2), Some(3)] {
            let a = generate(kind, seed);
            for (i, t) in a.targets.iter().enumerate() {
                let path = a.target_path(i).unwrap();
                assert!(
                    path.length_mm() > 20.0,
                    "{kind} {}: {}",
                    t.name,
                    path.length_mm()
                );
                assert!(!path.bifurcations.is_empty(), "{kind} {}", t.name);
                let b = &a.branches[t.branch];
                assert!(
                    b.length_mm() - t.arc_mm >= 8.0,
                    "{kind} {} too near its branch end",
                    t.name
                );
            }
        }
    }
}

/// Smallest angle between consecutive segments' directions over a branch, and sample spacing.
#[test]
fn branches_are_smooth_and_sampled_about_every_mm() {
    for kind in AnatomyKind::ALL {
        for seed in [None, Some(5), Some(6)] {
            let a = generate(kind, seed);
            for b in &a.branches {
                for w in b.points_mm.windows(3) {
                    let (d0, d1) = (w[1] - w[0], w[2] - w[1]);
                    assert!(
                        d0.norm() > 0.3 && d0.norm() <= 1.0 + 1e-9,
                        "{kind} {} spacing {}",
                        b.name,
                        d0.norm()
                    );
                    // Bend radius >= 10 mm at <= 1 mm spacing: at most ~0.1 rad per sample.
                    assert!(
                        d0.angle(&d1) < 0.105,
                        "{kind} {} kink {:.3} rad",
                        b.name,
                        d0.angle(&d1)
                    );
                }
                for w in b.radii_mm.windows(2) {
                    assert!((w[1] - w[0]).abs() < 0.1, "{kind} {} radius jump", b.name);
                }
            }
        }
    }
}

/// Lumens of different branches do not overlap away from their bifurcations.
#[test]
fn branch_lumens_keep_clear_of_each_other() {
    for kind in AnatomyKind::ALL {
        for seed in [None, Some(1), Some(2), Some(3), Some(4)] {
            let a = generate(kind, seed);
            // Bifurcation points with a clearance radius around each.
            let bifs: Vec<(Vector3<f64>, f64)> = a
                .branches
                .iter()
                .filter_map(|b| {
                    let att = b.attach.as_ref()?;
                    let (p, r) = a.branches[att.parent].at_arc(att.arc_mm);
                    Some((p, 3.0 * (r + b.radii_mm[0])))
                })
                .collect();
            for (i, bi) in a.branches.iter().enumerate() {
                for bj in a.branches.iter().skip(i + 1) {
                    for (p, rp) in bi.points_mm.iter().zip(&bi.radii_mm) {
                        if bifs.iter().any(|(c, r)| (p - c).norm() < *r) {
                            continue;
                        }
                        for (q, rq) in bj.points_mm.iter().zip(&bj.radii_mm) {
                            if bifs.iter().any(|(c, r)| (q - c).norm() < *r) {
                                continue;
                            }
                            let d = (p - q).norm();
                            assert!(
                                d > rp + rq,
                                "{kind} {seed:?}: {} and {} overlap at {p} / {q}",
                                bi.name,
                                bj.name
                            );
                        }
                    }
                }
            }
        }
    }
}

fn start_dir(a: &Anatomy, name: &str) -> Vector3<f64> {
    let b = &a.branches[a.branch_index(name).unwrap()];
    (b.points_mm[3] - b.points_mm[0]).normalize()
}

fn parent_dir(a: &Anatomy, name: &str) -> Vector3<f64> {
    let b = &a.branches[a.branch_index(name).unwrap()];
    let att = b.attach.as_ref().unwrap();
    let p = &a.branches[att.parent];
    let (x, _) = p.at_arc(att.arc_mm - 2.0);
    let (y, _) = p.at_arc(att.arc_mm);
    let (z, _) = p.at_arc(att.arc_mm + 2.0);
    if (z - y).norm() > 1e-9 {
        (z - x).normalize()
    } else {
        (y - x).normalize()
    }
}

fn deg(u: Vector3<f64>, v: Vector3<f64>) -> f64 {
    u.angle(&v).to_degrees()
}

#[test]
fn reference_geometry_matches_the_brief() {
    let c = generate(AnatomyKind::Coronary, None);
    let lm = parent_dir(&c, "LAD");
    let (lad, lcx) = (start_dir(&c, "LAD"), start_dir(&c, "LCx"));
    assert!(
        (70.0..=80.0).contains(&deg(lad, lcx)),
        "LAD-LCx {}",
        deg(lad, lcx)
    );
    assert!((30.0..=50.0).contains(&deg(lm, lad)) && (30.0..=50.0).contains(&deg(lm, lcx)));
    for side in ["D1", "OM1"] {
        let a = deg(parent_dir(&c, side), start_dir(&c, side));
        assert!((40.0..=60.0).contains(&a), "{side} {a}");
    }
    let k = generate(AnatomyKind::Carotid, None);
    let a = deg(-parent_dir(&k, "LCCA"), start_dir(&k, "LCCA"));
    assert!(
        (90.0..=110.0).contains(&a),
        "LCCA take-off {a} from the backward tangent"
    );
    let r = generate(AnatomyKind::Renal, None);
    for renal in ["LRA", "RRA"] {
        let a = deg(-parent_dir(&r, renal), start_dir(&r, renal));
        assert!((90.0..=110.0).contains(&a), "{renal} {a}");
    }
    let a = deg(-parent_dir(&r, "SMA"), start_dir(&r, "SMA"));
    assert!((30.0..=45.0 + 1e-6).contains(&a), "SMA {a}");
}

/// The reference geometry is well formed (every branch has length and positive radii, every child
/// leaves its parent at an angle inside (0°, 180°), every target path is as long as its target's
/// arc and passes at least one bifurcation when the target is not on the root), and prints it
/// (`cargo test --test anatomy_io reference_geometry -- --nocapture`).
#[test]
fn reference_geometry_is_well_formed() {
    for kind in AnatomyKind::ALL {
        let a = generate(kind, None);
        println!("== {kind} (wire {})", a.wire);
        for b in &a.branches {
            assert!(b.length_mm() > 0.0, "{kind} {}: zero length", b.name);
            assert!(
                b.radii_mm.iter().all(|r| r.is_finite() && *r > 0.0),
                "{kind} {}: radii",
                b.name
            );
            if b.attach.is_some() {
                let ang = deg(parent_dir(&a, &b.name), start_dir(&a, &b.name));
                assert!(
                    ang > 0.0 && ang < 180.0,
                    "{kind} {}: take-off angle {ang}",
                    b.name
                );
            }
            let parent = b
                .attach
                .as_ref()
                .map(|t| format!("{}@{:.1}", a.branches[t.parent].name, t.arc_mm));
            let angle = b.attach.as_ref().map(|_| {
                format!(
                    "{:.1}",
                    deg(parent_dir(&a, &b.name), start_dir(&a, &b.name))
                )
            });
            println!(
                "  {:14} len {:6.1} r {:5.2}->{:5.2} parent {:14} angle {}",
                b.name,
                b.length_mm(),
                b.radii_mm[0],
                b.radii_mm[b.radii_mm.len() - 1],
                parent.unwrap_or_default(),
                angle.unwrap_or_default()
            );
        }
        for (i, t) in a.targets.iter().enumerate() {
            let p = a.target_path(i).unwrap();
            assert!(
                p.length_mm() + 1e-9 >= t.arc_mm,
                "{kind} target {}: path shorter than its arc",
                t.name
            );
            if a.branches[t.branch].attach.is_some() {
                assert!(
                    !p.bifurcations.is_empty(),
                    "{kind} target {}: no bifurcation on its path",
                    t.name
                );
            }
            println!(
                "  target {:14} on {:14} arc {:5.1} path {:6.1} bifurcations {}",
                t.name,
                a.branches[t.branch].name,
                t.arc_mm,
                p.length_mm(),
                p.bifurcations.len()
            );
        }
    }
}

#[test]
fn documented_example_loads() {
    let doc = std::fs::read_to_string(repo_root().join("docs/anatomy-format.md")).unwrap();
    let start = doc.find("```json\n").unwrap() + "```json\n".len();
    let end = start + doc[start..].find("```").unwrap();
    let a = Anatomy::from_json_str(&doc[start..end]).unwrap();
    assert_eq!(a.branches[0].name, "trunk", "root reordered first");
    assert!(!a.target_path(0).unwrap().bifurcations.is_empty());
}

/// Truncated and corrupted files give errors, never panics.
#[test]
fn corrupted_json_never_panics() {
    let text = generate(AnatomyKind::Coronary, None)
        .to_json_string()
        .unwrap();
    let bytes = text.as_bytes();
    let mut state = 0x1234_5678_u64;
    for k in 0..400 {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        let at = (state >> 33) as usize % bytes.len();
        let mut b = bytes.to_vec();
        if k % 2 == 0 {
            b.truncate(at);
        } else {
            b[at] = b"0-9e.,[]{}\":n"[(state >> 20) as usize % 13];
        }
        let s = String::from_utf8_lossy(&b);
        let _ = Anatomy::from_json_str(&s);
    }
    // Absurd generator parameters give an invalid anatomy, not a panic.
    let p = vlpr_sim::anatomy::CoronaryParams {
        lad_length_mm: f64::NAN,
        lm_length_mm: -5.0,
        ..Default::default()
    };
    assert!(p.build().validate().is_err());
}

/// `TargetPath::widest_radius_upto` (the running maximum behind the progress bound's corner slack)
/// equals the brute-force maximum over the samples up to the arc, on every target of the reference
/// and randomised anatomies, at arcs between samples, before the start and past the end.
#[test]
fn widest_radius_upto_matches_brute_force() {
    use vlpr_sim::anatomy::{AnatomyKind, generate};
    for kind in [
        AnatomyKind::Coronary,
        AnatomyKind::Carotid,
        AnatomyKind::Renal,
    ] {
        for seed in [None, Some(5), Some(11)] {
            let a = generate(kind, seed);
            for t in 0..a.targets.len() {
                let p = a.target_path(t).unwrap();
                let len = p.length_mm();
                let mut arc = -1.0;
                while arc < len + 5.0 {
                    let brute = p
                        .arc_mm
                        .iter()
                        .zip(&p.radii_mm)
                        .take_while(|(s, _)| **s <= arc)
                        .map(|(_, r)| *r)
                        .fold(0.0, f64::max);
                    assert_eq!(
                        p.widest_radius_upto(arc),
                        brute,
                        "{kind:?} {seed:?} t{t} arc {arc}"
                    );
                    arc += 0.37;
                }
                assert_eq!(p.widest_radius_upto(f64::NAN), 0.0);
            }
        }
    }
}
