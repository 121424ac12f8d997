//! Renderer scenario tests: determinism, ground truth, geometry, contrast, config errors, PNG I/O.

use anyhow::{Result, bail};
use nalgebra::Vector3;
use vlpr_sim::anatomy::{Anatomy, Attach, Branch};
use vlpr_sim::render::{Crop, Frame, RenderConfig, RenderError, Renderer, write_png};

/// A Y-shaped tree: a 3 mm trunk along +y, two 2 mm children diverging at 80 mm, ~120 mm span.
fn y_anatomy() -> Anatomy {
    let trunk: Vec<_> = (0..=80).map(|i| Vector3::new(0.0, i as f64, 0.0)).collect();
    let child = |sx: f64| -> Vec<Vector3<f64>> {
        (0..=40)
            .map(|i| Vector3::new(sx * 0.7 * i as f64, 80.0 + 0.7 * i as f64, 0.3 * i as f64))
            .collect()
    };
    let (l, r) = (child(-1.0), child(1.0));
    Anatomy {
        name: "test_y".into(),
        branches: vec![
            Branch::new("trunk", trunk.clone(), vec![3.0; trunk.len()], None),
            Branch::new(
                "left",
                l.clone(),
                vec![2.0; l.len()],
                Some(Attach {
                    parent: 0,
                    arc_mm: 80.0,
                }),
            ),
            Branch::new(
                "right",
                r.clone(),
                vec![2.0; r.len()],
                Some(Attach {
                    parent: 0,
                    arc_mm: 80.0,
                }),
            ),
        ],
        insertion_mm: trunk[0],
        insertion_dir: Vector3::y(),
        targets: vec![],
        wire: "0.014".into(),
    }
}

/// A wire up the trunk into the right child, tip first, nodes every ~1 mm.
fn wire() -> Vec<Vector3<f64>> {
    let mut w: Vec<_> = (0..=80).map(|i| Vector3::new(0.2, i as f64, 0.0)).collect();
    w.extend((1..=15).map(|i| Vector3::new(0.7 * i as f64, 80.0 + 0.7 * i as f64, 0.3 * i as f64)));
    w.reverse();
    w
}

fn renderer() -> Result<Renderer> {
    Ok(Renderer::new(&y_anatomy(), &RenderConfig::default())?)
}

#[test]
fn frame_is_deterministic_per_seed_and_seeds_differ() -> Result<()> {
    let r = renderer()?;
    let (mut a, mut b, mut c) = (Frame::new(), Frame::new(), Frame::new());
    r.frame(&wire(), 0.18, 42, &mut a)?;
    r.frame(&wire(), 0.18, 42, &mut b)?;
    r.frame(&wire(), 0.18, 43, &mut c)?;
    assert_eq!(a.pixels, b.pixels);
    assert_eq!(a.mask, b.mask);
    assert_ne!(a.pixels, c.pixels);
    // Reusing a frame gives the same bytes as a fresh one, without reallocating.
    let ptr = c.pixels.as_ptr();
    r.frame(&wire(), 0.18, 42, &mut c)?;
    assert_eq!(c.pixels.as_ptr(), ptr);
    assert_eq!(a.pixels, c.pixels);
    Ok(())
}

#[test]
fn crop_is_deterministic_per_seed_and_seeds_differ() -> Result<()> {
    let r = renderer()?;
    let (mut a, mut b, mut c) = (Crop::new(), Crop::new(), Crop::new());
    r.crop(&wire(), 0.18, 5, &mut a)?;
    r.crop(&wire(), 0.18, 5, &mut b)?;
    r.crop(&wire(), 0.18, 6, &mut c)?;
    assert_eq!(a.pixels.len(), 64 * 64);
    assert_eq!(a.pixels, b.pixels);
    assert_ne!(a.pixels, c.pixels);
    Ok(())
}

#[test]
fn mask_and_tip_ground_truth() -> Result<()> {
    let r = renderer()?;
    let w = wire();
    for radius in [0.18, 0.45] {
        let mut f = Frame::new();
        r.frame(&w, radius, 1, &mut f)?;
        let n = f.size_px;
        assert_eq!(n, 512);
        assert!(f.mask.iter().all(|&m| m <= 1));
        let on = f.mask.iter().filter(|&&m| m == 1).count();
        assert!(on > 100, "mask has {on} pixels");
        let expected = r.world_to_pixel(&w[0]);
        assert!(
            (f.tip_px[0] - expected[0]).abs() <= 0.5 && (f.tip_px[1] - expected[1]).abs() <= 0.5
        );
        let (x, y) = (f.tip_px[0].floor() as usize, f.tip_px[1].floor() as usize);
        assert_eq!(f.mask[y * n + x], 1, "tip pixel not on the mask");
        // Every wire node projects onto (or next to) the mask.
        for p in &w {
            let q = r.world_to_pixel(p);
            let (x, y) = (q[0].floor() as usize, q[1].floor() as usize);
            assert_eq!(f.mask[y * n + x], 1);
        }
    }
    Ok(())
}

#[test]
fn projection_round_trip_and_default_view() -> Result<()> {
    let r = renderer()?;
    assert!((r.view_dir() - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-12);
    for px in [[0.0, 0.0], [100.5, 300.25], [511.9, 17.0], [-20.0, 600.0]] {
        let p = r.pixel_to_world_plane(px);
        let q = r.world_to_pixel(&p);
        assert!((q[0] - px[0]).abs() < 1e-9 && (q[1] - px[1]).abs() < 1e-9);
        // And back: the plane point is reproduced exactly.
        assert!((r.pixel_to_world_plane(q) - p).norm() < 1e-9);
    }
    // World +y (up in an AP view) goes up the image; +x goes right; spacing is uniform.
    let o = r.world_to_pixel(&Vector3::zeros());
    let ex = r.world_to_pixel(&Vector3::new(10.0, 0.0, 0.0));
    let ey = r.world_to_pixel(&Vector3::new(0.0, 10.0, 0.0));
    assert!((ex[0] - o[0] - 10.0 / r.mm_per_px()).abs() < 1e-9 && (ex[1] - o[1]).abs() < 1e-9);
    assert!((o[1] - ey[1] - 10.0 / r.mm_per_px()).abs() < 1e-9);
    // Depth does not move a point in an orthographic AP view.
    let ez = r.world_to_pixel(&Vector3::new(0.0, 0.0, 25.0));
    assert!((ez[0] - o[0]).abs() < 1e-9 && (ez[1] - o[1]).abs() < 1e-9);
    // The anatomy fits inside the frame.
    let a = y_anatomy();
    for b in &a.branches {
        for p in &b.points_mm {
            let q = r.world_to_pixel(p);
            assert!(q[0] > 0.0 && q[0] < 512.0 && q[1] > 0.0 && q[1] < 512.0);
        }
    }
    Ok(())
}

#[test]
fn lateral_view_basis() -> Result<()> {
    let cfg = RenderConfig {
        auto_view: false,
        view_right: [0.0, 0.0, 1.0],
        view_down: [0.0, -1.0, 0.0],
        ..RenderConfig::default()
    };
    let r = Renderer::new(&y_anatomy(), &cfg)?;
    let o = r.world_to_pixel(&Vector3::zeros());
    let ez = r.world_to_pixel(&Vector3::new(0.0, 0.0, 10.0));
    assert!((ez[0] - o[0] - 10.0 / r.mm_per_px()).abs() < 1e-9);
    let px = [200.0, 250.0];
    let q = r.world_to_pixel(&r.pixel_to_world_plane(px));
    assert!((q[0] - px[0]).abs() < 1e-9 && (q[1] - px[1]).abs() < 1e-9);
    Ok(())
}

#[test]
fn wire_is_darker_than_the_surrounding_vessel() -> Result<()> {
    let r = renderer()?;
    let mut f = Frame::new();
    r.frame(&wire(), 0.18, 9, &mut f)?;
    let n = f.size_px;
    let near = |x: usize, y: usize, d: usize| -> bool {
        let (x0, x1) = (x.saturating_sub(d), (x + d).min(n - 1));
        let (y0, y1) = (y.saturating_sub(d), (y + d).min(n - 1));
        (y0..=y1).any(|yy| (x0..=x1).any(|xx| f.mask[yy * n + xx] == 1))
    };
    let (mut wire_sum, mut wire_n, mut ring_sum, mut ring_n) = (0.0, 0usize, 0.0, 0usize);
    for y in 0..n {
        for x in 0..n {
            let v = f64::from(f.pixels[y * n + x]);
            if f.mask[y * n + x] == 1 {
                wire_sum += v;
                wire_n += 1;
            } else if near(x, y, 5) && !near(x, y, 3) {
                ring_sum += v;
                ring_n += 1;
            }
        }
    }
    let (wire_mean, ring_mean) = (wire_sum / wire_n as f64, ring_sum / ring_n as f64);
    assert!(
        wire_mean + 25.0 < ring_mean,
        "wire {wire_mean:.1} vs vessel {ring_mean:.1}"
    );
    // The vessel itself is darker than the background far from it.
    let rm = r.roadmap();
    let centre = r.world_to_pixel(&Vector3::new(0.0, 40.0, 0.0));
    let side = r.world_to_pixel(&Vector3::new(20.0, 40.0, 0.0));
    let at = |q: [f64; 2]| rm[q[1] as usize * n + q[0] as usize];
    assert!(
        at(centre) < 0.8 * at(side),
        "vessel {} vs background {}",
        at(centre),
        at(side)
    );
    Ok(())
}

#[test]
fn crop_is_centred_on_the_tip() -> Result<()> {
    let r = renderer()?;
    let w = wire();
    let mut c = Crop::new();
    r.crop(&w, 0.18, 3, &mut c)?;
    let s = c.size_px;
    assert_eq!(s, 64);
    assert!((c.tip_px[0] - 32.0).abs() <= 1.0 && (c.tip_px[1] - 32.0).abs() <= 1.0);
    let (x, y) = (c.tip_px[0].floor() as usize, c.tip_px[1].floor() as usize);
    assert_eq!(c.mask[y * s + x], 1);
    // The mask extends from the tip towards the shaft (down-left in the image), not elsewhere.
    let on: Vec<(usize, usize)> = (0..s * s)
        .filter(|&i| c.mask[i] == 1)
        .map(|i| (i % s, i / s))
        .collect();
    assert!(on.len() > 40, "crop mask has {} pixels", on.len());
    let (mx, my) = on
        .iter()
        .fold((0.0, 0.0), |(a, b), &(x, y)| (a + x as f64, b + y as f64));
    let (mx, my) = (mx / on.len() as f64, my / on.len() as f64);
    assert!(mx < 32.0 && my > 32.0, "mask centroid ({mx:.1}, {my:.1})");
    // Wire pixels are darker than the rest of the crop on average.
    let mean = |sel: bool| {
        let v: Vec<f64> = (0..s * s)
            .filter(|&i| (c.mask[i] == 1) == sel)
            .map(|i| f64::from(c.pixels[i]))
            .collect();
        v.iter().sum::<f64>() / v.len() as f64
    };
    assert!(mean(true) + 20.0 < mean(false));
    Ok(())
}

#[test]
fn crop_tip_outside_the_frame_does_not_panic() -> Result<()> {
    let r = renderer()?;
    let w = vec![
        Vector3::new(500.0, -300.0, 0.0),
        Vector3::new(480.0, -300.0, 0.0),
    ];
    let (mut c, mut f) = (Crop::new(), Frame::new());
    r.crop(&w, 0.18, 1, &mut c)?;
    r.frame(&w, 0.18, 1, &mut f)?;
    assert!(f.mask.iter().all(|&m| m == 0));
    assert!(c.mask.contains(&1));
    Ok(())
}

fn config_field(cfg: RenderConfig) -> Option<&'static str> {
    match Renderer::new(&y_anatomy(), &cfg) {
        Err(RenderError::InvalidConfig { field, .. }) => Some(field),
        _ => None,
    }
}

#[test]
fn bad_config_names_the_field() {
    let d = RenderConfig::default;
    assert_eq!(
        config_field(RenderConfig {
            image_size_px: 0,
            ..d()
        }),
        Some("image_size_px")
    );
    assert_eq!(
        config_field(RenderConfig {
            crop_size_px: 1024,
            ..d()
        }),
        Some("crop_size_px")
    );
    assert_eq!(
        config_field(RenderConfig {
            crop_size_px: 0,
            ..d()
        }),
        Some("crop_size_px")
    );
    assert_eq!(
        config_field(RenderConfig {
            crop_fov_mm: f64::NAN,
            ..d()
        }),
        Some("crop_fov_mm")
    );
    assert_eq!(
        config_field(RenderConfig {
            crop_fov_mm: 0.0,
            ..d()
        }),
        Some("crop_fov_mm")
    );
    assert_eq!(
        config_field(RenderConfig {
            auto_view: false,
            view_right: [1.0, 1.0, 0.0],
            ..d()
        }),
        Some("view_right")
    );
    assert_eq!(
        config_field(RenderConfig {
            view_down: [1.0, 0.0, 0.0],
            ..d()
        }),
        Some("view_down")
    );
    assert_eq!(
        config_field(RenderConfig {
            margin_px: 300.0,
            ..d()
        }),
        Some("margin_px")
    );
    assert_eq!(
        config_field(RenderConfig {
            noise_sigma: f64::INFINITY,
            ..d()
        }),
        Some("noise_sigma")
    );
    assert_eq!(
        config_field(RenderConfig {
            wire_contrast: 1.0,
            ..d()
        }),
        Some("wire_contrast")
    );
    assert_eq!(
        config_field(RenderConfig {
            blur_radius_px: 99,
            ..d()
        }),
        Some("blur_radius_px")
    );
    assert_eq!(
        config_field(RenderConfig {
            drift_period_frames: 0,
            ..d()
        }),
        Some("drift_period_frames")
    );
    assert_eq!(
        config_field(RenderConfig {
            distractor_count: 100,
            ..d()
        }),
        Some("distractor_count")
    );
    assert!(RenderConfig::default().validate().is_ok());
}

#[test]
fn config_serde_defaults_and_unknown_fields() -> Result<()> {
    let cfg: RenderConfig = serde_json::from_str(r#"{"crop_size_px": 32, "noise_sigma": 0.0}"#)?;
    assert_eq!(
        cfg,
        RenderConfig {
            crop_size_px: 32,
            noise_sigma: 0.0,
            ..RenderConfig::default()
        }
    );
    assert!(serde_json::from_str::<RenderConfig>(r#"{"crop_size": 32}"#).is_err());
    // No blur, no noise, no drift, other sizes: still renders, tip still at the centre.
    let cfg = RenderConfig {
        blur_radius_px: 0,
        drift_amplitude: 0.0,
        image_size_px: 300,
        ..cfg
    };
    let r = Renderer::new(&y_anatomy(), &cfg)?;
    let (mut f, mut c) = (Frame::new(), Crop::new());
    r.frame(&wire(), 0.18, 0, &mut f)?;
    r.crop(&wire(), 0.18, 0, &mut c)?;
    assert_eq!((f.pixels.len(), c.pixels.len()), (300 * 300, 32 * 32));
    assert_eq!(c.tip_px, [16.0, 16.0]);
    Ok(())
}

#[test]
fn bad_inputs_are_errors_not_panics() -> Result<()> {
    let r = renderer()?;
    let mut f = Frame::new();
    let mut c = Crop::new();
    assert!(matches!(
        r.frame(&[], 0.18, 0, &mut f),
        Err(RenderError::EmptyWire)
    ));
    assert!(matches!(
        r.crop(&[], 0.18, 0, &mut c),
        Err(RenderError::EmptyWire)
    ));
    let nan = vec![Vector3::zeros(), Vector3::new(f64::NAN, 0.0, 0.0)];
    assert!(matches!(
        r.frame(&nan, 0.18, 0, &mut f),
        Err(RenderError::NonFiniteWire { index: 1 })
    ));
    assert!(matches!(
        r.crop(&wire(), 0.0, 0, &mut c),
        Err(RenderError::InvalidWireRadius(_))
    ));
    assert!(matches!(
        r.frame(&wire(), f64::NAN, 0, &mut f),
        Err(RenderError::InvalidWireRadius(_))
    ));
    // A single-node wire is fine.
    r.frame(&wire()[..1], 0.18, 0, &mut f)?;
    let mut empty = y_anatomy();
    empty.branches.clear();
    assert!(matches!(
        Renderer::new(&empty, &RenderConfig::default()),
        Err(RenderError::InvalidAnatomy(_))
    ));
    let mut bad = y_anatomy();
    bad.branches[1].radii_mm[3] = f64::NAN;
    assert!(matches!(
        Renderer::new(&bad, &RenderConfig::default()),
        Err(RenderError::InvalidAnatomy(_))
    ));
    Ok(())
}

fn temp_dir(tag: &str) -> Result<std::path::PathBuf> {
    let d = std::env::temp_dir().join(format!("vlpr_render_{tag}_{}", std::process::id()));
    std::fs::create_dir_all(&d)?;
    Ok(d)
}

#[test]
fn png_round_trip_and_atomic_write() -> Result<()> {
    let r = renderer()?;
    let mut f = Frame::new();
    r.frame(&wire(), 0.18, 11, &mut f)?;
    let dir = temp_dir("png")?;
    let path = dir.join("frame.png");
    write_png(&path, 512, 512, &f.pixels)?;
    write_png(&path, 512, 512, &f.pixels)?; // overwriting works too
    let decoder = png::Decoder::new(std::fs::File::open(&path)?);
    let mut reader = decoder.read_info()?;
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf)?;
    assert_eq!((info.width, info.height), (512, 512));
    assert_eq!(info.color_type, png::ColorType::Grayscale);
    assert_eq!(info.bit_depth, png::BitDepth::Eight);
    assert_eq!(&buf[..info.buffer_size()], &f.pixels[..]);
    // Nothing but the PNG is left in the folder.
    let names: Vec<_> = std::fs::read_dir(&dir)?
        .filter_map(|e| e.ok())
        .map(|e| e.file_name())
        .collect();
    assert_eq!(names, vec![std::ffi::OsString::from("frame.png")]);
    // Wrong buffer size, and a folder that does not exist.
    let Err(RenderError::BufferSize {
        expected: 6,
        got: 5,
        ..
    }) = write_png(dir.join("x.png"), 2, 3, &[0; 5])
    else {
        bail!("expected a BufferSize error");
    };
    let missing = dir.join("no_such_dir").join("y.png");
    let Err(RenderError::Io { path: p, .. }) = write_png(&missing, 2, 2, &[0; 4]) else {
        bail!("expected an Io error");
    };
    assert!(p.starts_with(dir.join("no_such_dir")));
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}

#[test]
fn crop_cut_from_the_frame_shows_the_wire_where_the_rendered_crop_does() -> Result<()> {
    let r = renderer()?;
    let w = wire();
    let (mut c, mut f) = (Crop::new(), Frame::new());
    r.crop(&w, 0.18, 3, &mut c)?;
    r.frame(&w, 0.18, 3, &mut f)?;
    let mut cut = Vec::new();
    r.crop_from_frame(&f.pixels, r.world_to_pixel(&w[0]), &mut cut)?;
    let s = c.size_px;
    assert_eq!(cut.len(), s * s);
    // Mean of `img` over the rendered crop's wire mask (`on`) or off it.
    let mean = |img: &[u8], on: bool| {
        let v: Vec<f64> = (0..s * s)
            .filter(|&i| (c.mask[i] == 1) == on)
            .map(|i| f64::from(img[i]))
            .collect();
        v.iter().sum::<f64>() / v.len() as f64
    };
    // The rendered crop's wire mask marks darker pixels in the cut one too.
    let (on, off) = (mean(&cut, true), mean(&cut, false));
    assert!(on + 10.0 < off, "{on} vs {off}");
    // Cut elsewhere (far from the wire), those pixels are not darker.
    let mut away = Vec::new();
    r.crop_from_frame(&f.pixels, [5.0, 5.0], &mut away)?;
    assert_eq!(away.len(), s * s);
    assert!(mean(&away, true) + 10.0 >= mean(&away, false));
    // Bad input is a typed error.
    assert!(matches!(
        r.crop_from_frame(&f.pixels[1..], [10.0, 10.0], &mut cut),
        Err(RenderError::BufferSize { .. })
    ));
    assert!(matches!(
        r.crop_from_frame(&f.pixels, [f64::NAN, 10.0], &mut cut),
        Err(RenderError::InvalidConfig { .. })
    ));
    Ok(())
}
