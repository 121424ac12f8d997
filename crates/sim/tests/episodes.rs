//! Episode-level integration tests: no tunnelling through the vessel wall under random actions,
//! bitwise determinism (seeds, snapshots, thread counts), the episode contract and config errors.
//! These check physical / engineering facts, not snapshots of our own output, and never time anything.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use vlpr_sim::anatomy::{AnatomyKind, generate};
use vlpr_sim::batch::{Autoreset, BatchEnv, BatchStep, episode_seed};
use vlpr_sim::features::OBS_DIM;
use vlpr_sim::rng::SplitMix64;
use vlpr_sim::{EndReason, Env, Scenario, SimConfig, SimError, StepInfo, TargetChoice};

const ALL_KINDS: [AnatomyKind; 3] = [
    AnatomyKind::Coronary,
    AnatomyKind::Carotid,
    AnatomyKind::Renal,
];

fn fixed_env(kind: AnatomyKind, target: TargetChoice) -> Env {
    Env::new(
        SimConfig::default(),
        Scenario::fixed(generate(kind, None), target),
    )
    .expect("env")
}

/// A random admissible action with a forward bias so that the wire explores deep into the tree.
fn biased_action(rng: &mut SplitMix64) -> [f64; 2] {
    [rng.range(-0.4, 1.0), rng.range(-1.0, 1.0)]
}

fn node_bits(env: &Env) -> Vec<[u64; 3]> {
    env.wire()
        .expect("wire")
        .nodes_mm()
        .iter()
        .map(|p| [p.x.to_bits(), p.y.to_bits(), p.z.to_bits()])
        .collect()
}

fn obs_bits(env: &Env) -> Vec<u32> {
    env.observation()
        .expect("obs")
        .to_flat()
        .iter()
        .map(|v| v.to_bits())
        .collect()
}

type Trace = Vec<(Result<StepInfo, String>, Vec<[u64; 3]>)>;

/// Steps `env` with each action, recording the outcome (info or error text) and the node bits.
fn record(env: &mut Env, actions: &[[f64; 2]]) -> Trace {
    actions
        .iter()
        .map(|a| {
            let r = env.step(*a).cloned().map_err(|e| e.to_string());
            (r, node_bits(env))
        })
        .collect()
}

fn action_seq(seed: u64, n: usize) -> Vec<[f64; 2]> {
    let mut rng = SplitMix64::new(seed);
    (0..n).map(|_| biased_action(&mut rng)).collect()
}

// ---------------------------------------------------------------------------------------------
// 1. No tunnelling
// ---------------------------------------------------------------------------------------------

/// Runs `total_steps` random admissible actions in the reference anatomy, cycling the targets, and
/// checks after every step that no wire node's surface lies outside the lumen by more than 10 % of
/// the wire radius. Returns the worst clearance (mm, with margin = wire radius) and the radius.
fn no_tunnelling(kind: AnatomyKind, total_steps: usize) -> (f64, f64) {
    no_tunnelling_in(
        &format!("{kind:?}"),
        generate(kind, None),
        kind as u64,
        total_steps,
    )
    .0
}

/// Random-action episodes over every target of `anatomy`, checking that no node leaves the lumen;
/// returns (worst clearance, wire radius) and the mean node count.
fn no_tunnelling_in(
    kind: &str,
    anatomy: vlpr_sim::anatomy::Anatomy,
    salt: u64,
    total_steps: usize,
) -> ((f64, f64), f64) {
    let n_targets = anatomy.targets.len();
    assert!(n_targets > 0, "{kind:?} has no targets");
    let mut envs: Vec<Env> = (0..n_targets)
        .map(|i| {
            Env::new(
                SimConfig::default(),
                Scenario::fixed(anatomy.clone(), TargetChoice::Index(i)),
            )
            .expect("env")
        })
        .collect();
    let mut rng = SplitMix64::new(0xC0FFEE ^ salt);
    let mut episode = 0usize;
    let mut seed = 1000 * (salt + 1);
    let mut nodes_sum = 0usize;
    let mut cur = 0usize;
    envs[cur].reset(seed).expect("reset");
    let mut worst = f64::NEG_INFINITY;
    let mut worst_at = (0u64, 0u32, 0usize);
    let mut radius = 0.0;
    let mut max_inserted: f64 = 0.0;
    let mut ends = [0usize; 5];
    let check = |env: &Env,
                 seed: u64,
                 worst: &mut f64,
                 worst_at: &mut (u64, u32, usize),
                 radius: &mut f64| {
        let wire = env.wire().expect("wire");
        let world = env.world().expect("world");
        let r = wire.radius_mm();
        *radius = r;
        let step = env.info().expect("info").step;
        for (k, p) in wire.nodes_mm().iter().enumerate() {
            assert!(
                p.iter().all(|v| v.is_finite()),
                "{kind:?} seed {seed} step {step}: node {k} is not finite: {p:?}"
            );
            let q = world.lumen.query_global(p, r);
            if q.clearance_mm > *worst {
                *worst = q.clearance_mm;
                *worst_at = (seed, step, k);
            }
            assert!(
                q.clearance_mm <= 0.1 * r,
                "{kind:?} tunnelling: seed {seed} target {} step {step} node {k}/{} at {p:?}: clearance {:.4} mm > 0.1 r = {:.4} mm (segment {}, lumen radius {:.3} mm)",
                world.target(),
                wire.nodes_mm().len(),
                q.clearance_mm,
                0.1 * r,
                q.segment,
                q.radius_mm
            );
        }
    };
    check(&envs[cur], seed, &mut worst, &mut worst_at, &mut radius);
    for _ in 0..total_steps {
        let a = biased_action(&mut rng);
        let info = match envs[cur].step(a) {
            Ok(i) => i.clone(),
            Err(e) => panic!(
                "{kind:?} seed {seed}: SimError at step {}: {e}",
                envs[cur].info().map_or(0, |i| i.step + 1)
            ),
        };
        max_inserted = max_inserted.max(info.inserted_mm);
        nodes_sum += envs[cur].wire().map_or(0, |w| w.nodes_mm().len());
        check(&envs[cur], seed, &mut worst, &mut worst_at, &mut radius);
        if info.end != EndReason::Running {
            ends[info.end as usize] += 1;
            episode += 1;
            cur = episode % n_targets;
            seed += 1;
            envs[cur].reset(seed).expect("reset");
            check(&envs[cur], seed, &mut worst, &mut worst_at, &mut radius);
        }
    }
    eprintln!(
        "{kind:?}: {total_steps} steps, {episode} episodes ended [running, success, step-limit, unsafe-force, unsafe-penetration] = {ends:?}, \
         max inserted {max_inserted:.1} mm, worst clearance {worst:.3e} mm = {:.4} r (r = {radius} mm) at (seed, step, node) = {worst_at:?}",
        worst / radius
    );
    ((worst, radius), nodes_sum as f64 / total_steps as f64)
}

/// The femoral-to-arch anatomy of `anatomies/femoral-arch` (paths of about 630 mm).
fn femoral_arch() -> vlpr_sim::anatomy::Anatomy {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../anatomies/femoral-arch/params.toml"
    );
    let text = std::fs::read_to_string(path).expect("params");
    let a = toml::from_str::<vlpr_sim::anatomy::CarotidParams>(&text)
        .expect("CarotidParams")
        .build();
    a.validate().expect("valid");
    a
}

#[test]
fn the_long_paths_graded_rod_stays_in_the_lumen() {
    // Every target path is longer than `graded_above_path_mm`, so its episodes run on the graded
    // rod: about half the nodes of a uniform one, and still no node leaves the lumen.
    let anatomy = femoral_arch();
    let wc = SimConfig::default().wire_035;
    for t in 0..anatomy.targets.len() {
        assert!(anatomy.target_path(t).unwrap().length_mm() > wc.graded_above_path_mm);
    }
    let ((worst, r), nodes) = no_tunnelling_in("femoral-arch", anatomy, 7, 1500);
    assert!(worst <= 0.1 * r, "worst clearance {worst}");
    let mut env = Env::new(
        SimConfig::default(),
        Scenario::fixed(femoral_arch(), TargetChoice::Index(0)),
    )
    .unwrap();
    env.reset(3).unwrap();
    for _ in 0..200 {
        env.step([1.0, 0.0]).unwrap();
    }
    let w = env.wire().unwrap();
    let uniform = (w.inserted_mm() / wc.segment_mm).round() + 1.0;
    eprintln!(
        "femoral-arch: {nodes:.1} nodes on average; {} at {:.0} mm inserted (uniform: {uniform})",
        w.nodes_mm().len(),
        w.inserted_mm()
    );
    assert!((w.nodes_mm().len() as f64) < 0.7 * uniform);
}

#[test]
fn the_generators_short_paths_keep_the_uniform_rod() {
    // Their paths are shorter than `graded_above_path_mm`: every edge but the last (proximal)
    // one is exactly `segment_mm`, as the results in docs/ were computed on.
    for kind in [
        AnatomyKind::Coronary,
        AnatomyKind::Carotid,
        AnatomyKind::Renal,
    ] {
        let mut env = fixed_env(kind, TargetChoice::Random);
        let seg = SimConfig::default()
            .wire_config(env_preset(kind))
            .segment_mm;
        env.reset(5).unwrap();
        for _ in 0..150 {
            if env.step([1.0, 0.2]).unwrap().end != EndReason::Running {
                break;
            }
        }
        let w = env.wire().unwrap();
        let nodes = w.nodes_mm();
        let expect = ((w.inserted_mm() / seg).round() as usize).max(1) + 1;
        assert_eq!(
            nodes.len(),
            expect,
            "{kind:?}: {} nodes at {} mm",
            nodes.len(),
            w.inserted_mm()
        );
    }
}

fn env_preset(kind: AnatomyKind) -> vlpr_sim::wire::WirePreset {
    generate(kind, None).wire.parse().unwrap()
}

#[test]
fn no_tunnelling_coronary() {
    no_tunnelling(AnatomyKind::Coronary, 10_000);
}

#[test]
fn no_tunnelling_carotid() {
    no_tunnelling(AnatomyKind::Carotid, 10_000);
}

#[test]
fn no_tunnelling_renal() {
    no_tunnelling(AnatomyKind::Renal, 10_000);
}

// ---------------------------------------------------------------------------------------------
// 2. Determinism
// ---------------------------------------------------------------------------------------------

#[test]
fn same_seed_same_bytes() {
    for kind in ALL_KINDS {
        let actions = action_seq(17, 60);
        let mut a = fixed_env(kind, TargetChoice::Random);
        let mut b = fixed_env(kind, TargetChoice::Random);
        let ia = a.reset(42).unwrap().clone();
        let ib = b.reset(42).unwrap().clone();
        assert_eq!(ia, ib, "{kind:?}: reset infos differ");
        assert_eq!(node_bits(&a), node_bits(&b), "{kind:?}: reset nodes differ");
        let ra = record(&mut a, &actions);
        let rb = record(&mut b, &actions);
        for (t, (x, y)) in ra.iter().zip(&rb).enumerate() {
            assert_eq!(x.0, y.0, "{kind:?}: step {} infos differ", t + 1);
            assert_eq!(x.1, y.1, "{kind:?}: step {} nodes differ bitwise", t + 1);
        }
        assert_eq!(obs_bits(&a), obs_bits(&b), "{kind:?}: observations differ");
    }
}

#[test]
fn different_seeds_different_initial_states() {
    for kind in ALL_KINDS {
        let mut env = fixed_env(kind, TargetChoice::Index(0));
        let i1 = env.reset(1).unwrap().clone();
        let n1 = node_bits(&env);
        let i2 = env.reset(2).unwrap().clone();
        let n2 = node_bits(&env);
        assert_ne!(n1, n2, "{kind:?}: seeds 1 and 2 give the same initial wire");
        assert!(
            i1.inserted_mm != i2.inserted_mm || i1.bend_dir != i2.bend_dir,
            "{kind:?}: seeds 1 and 2 give the same initial insertion and rotation"
        );
        // And resetting with a seed again reproduces it exactly.
        let i1b = env.reset(1).unwrap().clone();
        assert_eq!(i1, i1b);
        assert_eq!(n1, node_bits(&env));
    }
}

// ---------------------------------------------------------------------------------------------
// 3. Snapshot / restore
// ---------------------------------------------------------------------------------------------

#[test]
fn snapshot_restore_replays_bitwise() {
    for kind in ALL_KINDS {
        let mut env = fixed_env(kind, TargetChoice::Index(0));
        env.reset(7).unwrap();
        let actions = action_seq(99, 40);
        for a in &actions[..20] {
            env.step(*a).unwrap();
        }
        let snap = env.snapshot().expect("snapshot");
        let obs_at_snap = obs_bits(&env);
        let first = record(&mut env, &actions[20..]);
        env.restore(&snap);
        assert_eq!(
            obs_bits(&env),
            obs_at_snap,
            "{kind:?}: observation after restore differs"
        );
        let second = record(&mut env, &actions[20..]);
        for (t, (x, y)) in first.iter().zip(&second).enumerate() {
            assert_eq!(x.0, y.0, "{kind:?}: replayed step {} info differs", t + 21);
            assert_eq!(
                x.1,
                y.1,
                "{kind:?}: replayed step {} nodes differ bitwise",
                t + 21
            );
        }
        // Restoring into a fresh env (same config) works too.
        let mut fresh = fixed_env(kind, TargetChoice::Index(0));
        fresh.restore(&snap);
        let third = record(&mut fresh, &actions[20..]);
        assert_eq!(first, third, "{kind:?}: replay in a fresh env differs");
    }
}

// ---------------------------------------------------------------------------------------------
// 4. Threads and batch envs
// ---------------------------------------------------------------------------------------------

fn batch_actions(n_env: usize, steps: usize) -> Vec<Vec<[f64; 2]>> {
    let mut rng = SplitMix64::new(0xBA7C4);
    (0..steps)
        .map(|_| (0..n_env).map(|_| biased_action(&mut rng)).collect())
        .collect()
}

fn run_batch(
    cfg: &SimConfig,
    scenario: &Scenario,
    n: usize,
    actions: &[Vec<[f64; 2]>],
) -> (Vec<StepInfo>, Vec<BatchStep>) {
    let mut b = BatchEnv::new(cfg.clone(), scenario.clone(), n, Autoreset::SameStep).unwrap();
    let r = b.reset(1234).unwrap();
    let steps = actions.iter().map(|a| b.step(a).unwrap()).collect();
    (r, steps)
}

fn assert_batch_eq(x: &[BatchStep], y: &[BatchStep], what: &str) {
    assert_eq!(x.len(), y.len());
    for (t, (p, q)) in x.iter().zip(y).enumerate() {
        assert_eq!(p.infos, q.infos, "{what}: step {t} infos differ");
        let pb: Vec<u32> = p.obs.iter().map(|v| v.to_bits()).collect();
        let qb: Vec<u32> = q.obs.iter().map(|v| v.to_bits()).collect();
        assert_eq!(pb, qb, "{what}: step {t} obs differ bitwise");
        let fb = |f: &Vec<Option<Vec<f32>>>| {
            f.iter()
                .map(|o| {
                    o.as_ref()
                        .map(|v| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>())
                })
                .collect::<Vec<_>>()
        };
        assert_eq!(
            fb(&p.final_obs),
            fb(&q.final_obs),
            "{what}: step {t} final obs differ"
        );
    }
}

#[test]
fn batch_is_independent_of_thread_count() {
    let n = 8;
    let scenario = Scenario::fixed(generate(AnatomyKind::Coronary, None), TargetChoice::Random);
    let actions = batch_actions(n, 40);
    // A short step limit so that autoresets happen inside the 40 steps.
    let mut cfg = SimConfig::default();
    cfg.episode.max_steps = 15;
    cfg.episode.scale_limits = false;
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap()
        .install(|| run_batch(&cfg, &scenario, n, &actions));
    let two = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap()
        .install(|| run_batch(&cfg, &scenario, n, &actions));
    let resets: usize = one
        .1
        .iter()
        .map(|s| s.final_obs.iter().filter(|f| f.is_some()).count())
        .sum();
    assert!(
        resets >= n,
        "expected autoresets within 40 steps, got {resets}"
    );
    assert_eq!(one.0, two.0, "reset infos differ between 1 and 2 threads");
    assert_batch_eq(&one.1, &two.1, "1 vs 2 threads");
    assert_eq!(one.1[0].obs.len(), n * OBS_DIM);
}

#[test]
fn batch_equals_independent_envs() {
    let n = 4;
    let base = 1234;
    let scenario = Scenario::Randomized {
        kinds: ALL_KINDS.to_vec(),
        target: TargetChoice::Random,
        difficulty: vlpr_sim::anatomy::Difficulty::Easy,
    };
    let actions = batch_actions(n, 30);
    let mut cfg = SimConfig::default();
    cfg.episode.max_steps = 12;
    cfg.episode.scale_limits = false;
    let (reset_infos, steps) = run_batch(&cfg, &scenario, n, &actions);
    let mut envs: Vec<Env> = (0..n)
        .map(|_| Env::new(cfg.clone(), scenario.clone()).unwrap())
        .collect();
    let mut episodes = vec![0u64; n];
    for (i, env) in envs.iter_mut().enumerate() {
        let info = env.reset(episode_seed(base, i, 0)).unwrap();
        assert_eq!(
            *info, reset_infos[i],
            "env {i}: reset info differs from the batch"
        );
    }
    let mut resets = 0;
    for (t, acts) in actions.iter().enumerate() {
        for (i, env) in envs.iter_mut().enumerate() {
            let info = env.step(acts[i]).unwrap().clone();
            assert_eq!(
                info, steps[t].infos[i],
                "step {t} env {i}: info differs from the batch"
            );
            let mut obs = obs_bits(env);
            if info.end != EndReason::Running {
                let fin = steps[t].final_obs[i]
                    .as_ref()
                    .expect("batch must autoreset an ended env");
                assert_eq!(
                    obs,
                    fin.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                    "step {t} env {i}: final obs differs"
                );
                episodes[i] += 1;
                resets += 1;
                env.reset(episode_seed(base, i, episodes[i])).unwrap();
                obs = obs_bits(env);
            } else {
                assert!(steps[t].final_obs[i].is_none());
            }
            let batch_obs: Vec<u32> = steps[t].obs[i * OBS_DIM..(i + 1) * OBS_DIM]
                .iter()
                .map(|v| v.to_bits())
                .collect();
            assert_eq!(
                obs, batch_obs,
                "step {t} env {i}: obs differs from the batch"
            );
        }
    }
    assert!(
        resets >= n,
        "expected every env to autoreset at least once, got {resets}"
    );
    eprintln!(
        "batch_equals_independent_envs: {resets} autoresets in {} steps × {n} envs",
        actions.len()
    );
}

// ---------------------------------------------------------------------------------------------
// 5. Episode contract
// ---------------------------------------------------------------------------------------------

#[test]
fn reset_starts_a_running_episode() {
    for kind in ALL_KINDS {
        let mut env = fixed_env(kind, TargetChoice::Random);
        assert!(
            env.step([1.0, 0.0]).is_err(),
            "stepping before reset must be an error"
        );
        for seed in 0..3 {
            let info = env.reset(seed).unwrap();
            assert_eq!(info.step, 0);
            assert_eq!(info.end, EndReason::Running);
            assert_eq!(info.contact_steps, 0);
        }
    }
}

#[test]
fn out_of_range_actions_are_clipped() {
    for kind in ALL_KINDS {
        let mut a = fixed_env(kind, TargetChoice::Index(0));
        let mut b = fixed_env(kind, TargetChoice::Index(0));
        a.reset(5).unwrap();
        b.reset(5).unwrap();
        let raw: [[f64; 2]; 5] = [
            [3.0, -7.5],
            [1.0000001, 0.3],
            [-0.2, 1e9],
            [-5.0, -0.5],
            [2.0, 2.0],
        ];
        for (t, r) in raw.iter().enumerate() {
            let clipped = [r[0].clamp(-1.0, 1.0), r[1].clamp(-1.0, 1.0)];
            let ia = a.step(*r).unwrap().clone();
            let ib = b.step(clipped).unwrap().clone();
            assert_eq!(
                ia, ib,
                "{kind:?} step {t}: action {r:?} differs from its clipped {clipped:?}"
            );
            assert_eq!(node_bits(&a), node_bits(&b));
        }
    }
}

#[test]
fn non_finite_actions_are_errors() {
    let mut env = fixed_env(AnatomyKind::Coronary, TargetChoice::Index(0));
    env.reset(3).unwrap();
    let before = env.info().unwrap().clone();
    let nodes = node_bits(&env);
    for bad in [
        [f64::NAN, 0.0],
        [0.0, f64::NAN],
        [f64::INFINITY, 0.0],
        [0.0, f64::NEG_INFINITY],
    ] {
        let r = env.step(bad);
        assert!(
            matches!(r, Err(SimError::InvalidAction(_))),
            "action {bad:?} gave {r:?}"
        );
    }
    // A rejected action leaves the state untouched.
    assert_eq!(*env.info().unwrap(), before);
    assert_eq!(node_bits(&env), nodes);
    assert_eq!(env.step([0.5, 0.0]).unwrap().step, 1);
}

#[test]
fn stepping_after_the_end_is_an_error() {
    let mut cfg = SimConfig::default();
    cfg.episode.max_steps = 5;
    cfg.episode.scale_limits = false;
    let mut env = Env::new(
        cfg,
        Scenario::fixed(generate(AnatomyKind::Carotid, None), TargetChoice::Index(0)),
    )
    .unwrap();
    env.reset(11).unwrap();
    let mut last = EndReason::Running;
    for t in 1..=5 {
        let info = env.step([0.3, 0.1]).unwrap();
        assert_eq!(info.step, t);
        last = info.end;
        if last != EndReason::Running {
            break;
        }
    }
    assert_ne!(
        last,
        EndReason::Running,
        "episode must end by max_steps = 5"
    );
    assert!(
        env.step([0.3, 0.1]).is_err(),
        "stepping after {last:?} must be an error"
    );
    // Reset recovers.
    assert_eq!(env.reset(12).unwrap().end, EndReason::Running);
    assert!(env.step([0.3, 0.1]).is_ok());
}

#[test]
fn inserted_length_and_contact_counter_invariants() {
    let mut total_contacts = 0;
    for kind in ALL_KINDS {
        let mut env = fixed_env(kind, TargetChoice::Random);
        let min = env.config().episode.min_inserted_mm;
        let max = env.config().episode.max_inserted_mm;
        let mut rng = SplitMix64::new(77);
        let mut seed = 100;
        let mut prev = env.reset(seed).unwrap().clone();
        let mut contacts = 0;
        let mut at_min = 0;
        for t in 0..600 {
            // Phases: pull back hard (to hit the lower limit), then random, biased forward.
            let a = if (t / 50) % 3 == 0 {
                [-1.0, rng.range(-1.0, 1.0)]
            } else {
                biased_action(&mut rng)
            };
            let info = env.step(a).unwrap().clone();
            assert!(
                info.inserted_mm >= min - 1e-9,
                "{kind:?} seed {seed} step {}: inserted {} < min {min}",
                info.step,
                info.inserted_mm
            );
            assert!(info.inserted_mm <= max + 1e-9);
            if info.inserted_mm <= min + 1e-6 {
                at_min += 1;
            }
            assert_eq!(info.step, prev.step + 1);
            assert!(
                info.contact_steps >= prev.contact_steps,
                "contact_steps decreased"
            );
            assert_eq!(
                info.contact_steps,
                prev.contact_steps + u32::from(info.contact),
                "{kind:?} seed {seed} step {}: contact_steps {} -> {} with contact = {}",
                info.step,
                prev.contact_steps,
                info.contact_steps,
                info.contact
            );
            contacts += u32::from(info.contact);
            let obs = env.observation().unwrap().to_flat();
            assert_eq!(obs.len(), OBS_DIM);
            assert!(
                obs.iter().all(|v| v.is_finite()),
                "{kind:?} seed {seed} step {}: non-finite observation {obs:?}",
                info.step
            );
            let mut buf = vec![0f32; OBS_DIM];
            env.observation_into(&mut buf).unwrap();
            assert_eq!(buf, obs);
            if info.end != EndReason::Running {
                seed += 1;
                prev = env.reset(seed).unwrap().clone();
                assert_eq!(prev.contact_steps, 0);
            } else {
                prev = info;
            }
        }
        assert!(
            at_min > 0,
            "{kind:?}: the lower insertion limit was never reached"
        );
        eprintln!(
            "{kind:?}: {contacts} contact steps of 600, {at_min} steps at the lower insertion limit"
        );
        total_contacts += contacts;
    }
    // The counter check above must not be vacuous.
    assert!(total_contacts > 0, "no wall contact in 1800 random steps");
}

#[test]
fn randomized_scenario_resets_and_steps() {
    let scenario = Scenario::Randomized {
        kinds: ALL_KINDS.to_vec(),
        target: TargetChoice::Random,
        difficulty: vlpr_sim::anatomy::Difficulty::Easy,
    };
    let mut env = Env::new(SimConfig::default(), scenario).unwrap();
    let mut names = Vec::new();
    for seed in 1u64..=9 {
        let info = env.reset(seed).unwrap().clone();
        assert_eq!(info.step, 0);
        assert_eq!(info.end, EndReason::Running);
        names.push(env.world().unwrap().anatomy.name.clone());
        for t in 1..=20 {
            let info = env.step([0.6, 0.2]).unwrap().clone();
            assert_eq!(info.step, t);
            assert!(
                env.observation()
                    .unwrap()
                    .to_flat()
                    .iter()
                    .all(|v| v.is_finite())
            );
            if info.end != EndReason::Running {
                break;
            }
        }
    }
    eprintln!("randomized scenario anatomies for seeds 1..=9: {names:?}");
    let mut kinds = names.clone();
    kinds.sort();
    kinds.dedup();
    assert_eq!(
        kinds.len(),
        3,
        "seeds 1..=9 should draw all three anatomy kinds, got {names:?}"
    );
}

// ---------------------------------------------------------------------------------------------
// 6. Config errors
// ---------------------------------------------------------------------------------------------

#[test]
fn unknown_config_key_is_a_parse_error_naming_it() {
    match SimConfig::from_toml_str("[episode]\nbogus = 1\n") {
        Err(SimError::ConfigParse { message, .. }) => assert!(
            message.contains("bogus"),
            "message does not name the key: {message}"
        ),
        other => panic!("expected ConfigParse, got {other:?}"),
    }
}

#[test]
fn negative_translation_is_invalid_config_naming_the_field() {
    match SimConfig::from_toml_str("[episode]\nmax_translate_mm = -1.0\n") {
        Err(SimError::InvalidConfig(msg)) => assert!(
            msg.contains("max_translate_mm"),
            "message does not name the field: {msg}"
        ),
        other => panic!("expected InvalidConfig, got {other:?}"),
    }
    let mut cfg = SimConfig::default();
    cfg.episode.max_translate_mm = -3.0;
    match Env::new(
        cfg,
        Scenario::fixed(
            generate(AnatomyKind::Coronary, None),
            TargetChoice::Index(0),
        ),
    ) {
        Err(SimError::InvalidConfig(msg)) => assert!(msg.contains("max_translate_mm"), "{msg}"),
        Err(e) => panic!("expected InvalidConfig, got {e:?}"),
        Ok(_) => panic!("Env::new accepted a negative max_translate_mm"),
    }
}

#[test]
fn default_toml_equals_default_config() {
    let parsed = SimConfig::from_toml_str(vlpr_sim::config::DEFAULT_TOML).unwrap();
    assert_eq!(parsed, SimConfig::default());
}

/// The classifier cues in s_geo are the step info's distances (the oracle labels from those): next
/// bifurcation /10 mm (clamped to 3), since the last one /5 mm (clamped to 3), remaining path /15 mm
/// (clamped to 20, so that progress stays visible on every reference path, the longest carotid one
/// included). The observation uses the step info's projection, so the two never disagree.
#[test]
fn s_geo_distances_are_the_step_infos() {
    for kind in ALL_KINDS {
        for seed in 0..4u64 {
            let mut env = fixed_env(kind, TargetChoice::Random);
            env.reset(seed).unwrap();
            let mut rng = SplitMix64::new(seed + 11);
            for step in 0..120 {
                let o = env.observation().unwrap();
                let info = env.info().unwrap().clone();
                let g = o.s_geo;
                assert!(
                    info.remaining_mm < 300.0,
                    "{kind:?}: a path beyond the clamp"
                );
                let rem = (info.remaining_mm / 15.0).min(20.0) as f32;
                let next = info
                    .next_bifurcation_mm
                    .map_or(3.0, |d| (d / 10.0).min(3.0)) as f32;
                let since = info
                    .since_bifurcation_mm
                    .map_or(3.0, |d| (d / 5.0).min(3.0)) as f32;
                assert_eq!(
                    (g[2], g[3], g[4]),
                    (next, since, rem),
                    "{kind:?} seed {seed} step {step}: s_geo distances differ from the step info"
                );
                assert_eq!(
                    (o.progress_mm, o.deviation_mm),
                    (info.progress_mm, info.deviation_mm)
                );
                if env.step(biased_action(&mut rng)).unwrap().end != EndReason::Running {
                    break;
                }
            }
        }
    }
}

#[test]
fn penetration_beyond_the_tolerance_ends_the_episode_as_unsafe_penetration() {
    let run = |radii: f64| {
        let mut cfg = SimConfig::default();
        cfg.episode.unsafe_penetration_radii = radii;
        let a = generate(AnatomyKind::Coronary, None);
        let mut env = Env::new(cfg, Scenario::fixed(a, TargetChoice::Index(0))).unwrap();
        env.reset(2).unwrap();
        let mut contact_seen = false;
        for _ in 0..300 {
            let info = env.step([1.0, 0.4]).unwrap().clone();
            contact_seen |= info.contact;
            if info.end != EndReason::Running {
                return (info.end, contact_seen, info.contact);
            }
        }
        (EndReason::Running, contact_seen, false)
    };
    // a margin of half a radius inside the wall: a node pressed against the wall ends it
    let (end, _, contact) = run(-0.5);
    assert_eq!(end, EndReason::UnsafePenetration);
    assert!(contact);
    // the default tolerance never ends this push (the solver keeps nodes within 0.1 radii)
    let (end, contact_seen, _) = run(1.0);
    assert_ne!(end, EndReason::UnsafePenetration);
    assert!(contact_seen);
}

// ---------------------------------------------------------------------------------------------
// Progress and deviation stay physical in a real-like tree (a realistic Slicer export).

fn real_like_carotid() -> &'static vlpr_sim::anatomy::Anatomy {
    static A: std::sync::OnceLock<vlpr_sim::anatomy::Anatomy> = std::sync::OnceLock::new();
    A.get_or_init(|| {
        let dir = std::env::temp_dir().join(format!("vlpr-episodes-real-{}", std::process::id()));
        vlpr_sim::anatomy::write_realistic_slicer_export(
            &generate(AnatomyKind::Carotid, Some(3)),
            &dir,
            &vlpr_sim::anatomy::RealisticExport::with_seed(7),
        )
        .unwrap();
        let a = vlpr_sim::anatomy::load_anatomy(&dir).unwrap();
        let _ = std::fs::remove_dir_all(&dir);
        a
    })
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig { cases: 6, ..Default::default() })]
    /// Random actions with long withdrawals: the reported progress never exceeds the inserted
    /// length plus the widest lumen radius passed, and the deviation is never larger than the tip's distance to the reachable path
    /// plus the lumen radius there (the local projection is kept only inside the path's lumen).
    #[test]
    fn progress_is_bounded_by_the_inserted_length(seed in 0u64..1_000_000, target in 0usize..3) {
        let a = real_like_carotid().clone();
        let mut env = Env::new(SimConfig::default(), Scenario::fixed(a, TargetChoice::Index(target))).unwrap();
        env.reset(seed).unwrap();
        let mut rng = SplitMix64::new(seed ^ 0x5EED);
        for k in 0..160 {
            // Phases of pushing and of withdrawing, with random rotation.
            let push = (k / 40) % 2 == 0;
            let a0 = if push { rng.range(-0.2, 1.0) } else { rng.range(-1.0, 0.2) };
            let info = env.step([a0, rng.range(-1.0, 1.0)]).unwrap().clone();
            let path = &env.world().unwrap().path;
            let slack = path.arc_mm.iter().zip(&path.radii_mm).filter(|(a, _)| **a <= info.inserted_mm)
                .map(|(_, r)| *r).fold(path.at_arc(info.inserted_mm).1, f64::max);
            proptest::prop_assert!(info.progress_mm >= 0.0 && info.progress_mm <= info.inserted_mm + slack + 1e-9,
                "step {k}: progress {} with {} inserted (+ radius {slack})", info.progress_mm, info.inserted_mm);
            let tip = nalgebra::Vector3::from(info.tip_mm);
            let (gs, ge) = path.project(&tip, Some((0.5 * info.inserted_mm, 0.5 * info.inserted_mm + 1.0)));
            let r = path.at_arc(info.progress_mm).1;
            proptest::prop_assert!(info.deviation_mm <= ge + r + 1.0 + 1e-9 || info.progress_mm >= info.inserted_mm + slack - 1e-9,
                "step {k}: deviation {} vs nearest reachable {ge} at {gs}", info.deviation_mm);
            proptest::prop_assert!(info.inserted_mm <= env.limits().unwrap().max_inserted_mm + 1e-9);
            if info.end != EndReason::Running {
                break;
            }
        }
    }
}

#[test]
fn limits_follow_the_path_length_and_the_wire() {
    let ep = SimConfig::default().episode;
    // Short generated paths keep the configured floors (300 steps, 500 mm).
    let l = ep.limits_for(90.0, 1500.0);
    assert_eq!((l.max_steps, l.max_inserted_mm), (300, 500.0));
    // A 600 mm femoral-to-arch path: 3 x 600 / 3 steps and 1.5 x 600 + 50 mm of wire.
    let l = ep.limits_for(600.0, 1500.0);
    assert_eq!(l.max_steps, 600);
    assert!((l.max_inserted_mm - 950.0).abs() < 1e-9);
    // Never more wire than the wire has.
    assert!((ep.limits_for(1200.0, 1500.0).max_inserted_mm - 1500.0).abs() < 1e-9);
    let mut fixed = ep.clone();
    fixed.scale_limits = false;
    assert_eq!(fixed.limits_for(600.0, 1500.0).max_steps, 300);
    // The env applies them per episode.
    let tube = vlpr_sim::anatomy::Anatomy::straight_tube(700.0, 8.0, "0.035");
    let mut env = Env::new(
        SimConfig::default(),
        Scenario::fixed(tube, TargetChoice::Index(0)),
    )
    .unwrap();
    env.reset(1).unwrap();
    let lim = env.limits().unwrap();
    assert!(
        lim.max_steps >= 690 && lim.max_inserted_mm > 1000.0,
        "{lim:?}"
    );
}
