//! The scripted expert on randomised anatomies of the difficulty tiers (the reference where the
//! paper has manual operation): it must vary its roll after each failed pass of a side branch,
//! or it loops forever (it scored 1/10 on these randomised carotid episodes before that).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use vlpr_sim::anatomy::{AnatomyKind, Difficulty};
use vlpr_sim::expert::Expert;
use vlpr_sim::{EndReason, Env, Scenario, SimConfig, TargetChoice};

fn successes(kind: AnatomyKind, difficulty: Difficulty, seeds: std::ops::Range<u64>) -> usize {
    let sc = Scenario::Randomized {
        kinds: vec![kind],
        target: TargetChoice::Random,
        difficulty,
    };
    let mut env = Env::new(SimConfig::default(), sc).unwrap();
    let mut ok = 0;
    for seed in seeds {
        env.reset(seed).unwrap();
        let mut expert = Expert::default();
        loop {
            let a = expert.act(&env);
            let info = env.step(a).unwrap();
            if info.end != EndReason::Running {
                ok += usize::from(info.end == EndReason::Success);
                break;
            }
        }
    }
    ok
}

#[test]
fn expert_passes_side_branches_of_randomised_carotids() {
    let n = successes(AnatomyKind::Carotid, Difficulty::Easy, 8_000_000..8_000_010);
    assert!(n >= 8, "expert {n}/10 on randomised easy carotids");
}

/// One episode of a randomised easy carotid; whether the expert reached the target.
fn reaches(seed: u64) -> bool {
    let sc = Scenario::Randomized {
        kinds: vec![AnatomyKind::Carotid],
        target: TargetChoice::Random,
        difficulty: Difficulty::Easy,
    };
    let mut env = Env::new(SimConfig::default(), sc).unwrap();
    env.reset(seed).unwrap();
    let mut expert = Expert::default();
    loop {
        let a = expert.act(&env);
        let info = env.step(a).unwrap();
        if info.end != EndReason::Running {
            return info.end == EndReason::Success;
        }
    }
}

/// Randomised easy carotids (arch types and aortas of the widened generators) whose target is the
/// RCCA, through the brachiocephalic trunk's terminal split beside the RSA: the old expert turned
/// its bend toward the RCCA's own direction across the shaft, which is small where the RCCA runs
/// nearly straight on, and ran out of steps on all three (0/3); it now aims at the path past the
/// parent's wall and away from the sibling. (Episodes of the tuning range 500,000+k.)
#[test]
fn expert_takes_the_rcca_beside_the_rsa_at_a_brachiocephalic_split() {
    let seeds = [500_008, 500_014, 500_055];
    let n = seeds.iter().filter(|&&s| reaches(s)).count();
    assert!(n >= 2, "expert {n}/3 on these randomised RCCA episodes");
}

/// Randomised coronary instance 11: the LAD turns about 24° just before D1 leaves it at 46°. The
/// expert hooks the D1 ostium on withdrawal, the next push folds the tip back out into the LAD, and
/// the old expert repeated that hook-push-slip cycle identically until the step limit (1/5 on these
/// seeds). Losing a hooked ostium now counts as a failed attempt, so the next one changes the roll
/// and the approach.
#[test]
fn expert_varies_its_approach_after_losing_a_hooked_ostium() {
    let anatomy = vlpr_sim::anatomy::generate(AnatomyKind::Coronary, Some(11));
    let d1 = anatomy.targets.iter().position(|t| t.name == "D1").unwrap();
    let mut env = Env::new(
        SimConfig::default(),
        Scenario::fixed(anatomy, TargetChoice::Index(d1)),
    )
    .unwrap();
    let mut n = 0;
    for seed in 1000..1005 {
        env.reset(seed).unwrap();
        let mut expert = Expert::default();
        loop {
            let info = env.step(expert.act(&env)).unwrap();
            if info.end != EndReason::Running {
                n += usize::from(info.end == EndReason::Success);
                break;
            }
        }
    }
    assert!(n >= 4, "expert {n}/5 on D1 of coronary instance 11");
}
