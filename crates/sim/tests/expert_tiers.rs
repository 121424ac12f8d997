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
