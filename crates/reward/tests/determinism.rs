//! The training path (`ContextBatch`: env + phase tracker + reward + same-step autoreset, what the
//! Python vector env steps) gives the same bits on 1, 2 and 3 threads.

#![allow(clippy::unwrap_used)]

use vlpr_reward::{Context, ContextBatch, EpisodeStep, Fault, RewardConfig};
use vlpr_sim::anatomy::{AnatomyKind, Difficulty};
use vlpr_sim::rng::SplitMix64;
use vlpr_sim::{Scenario, SimConfig, TargetChoice};

type Trace = Vec<(
    Vec<u32>,
    Vec<u64>,
    Vec<bool>,
    Vec<bool>,
    Vec<usize>,
    Vec<Vec<u32>>,
)>;

fn run(context: Context, threads: usize) -> (Vec<u32>, Trace) {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    pool.install(|| {
        let n = 6;
        let mut sim = SimConfig::default();
        sim.episode.max_steps = 15;
        // max_steps is only a floor with the scaled limits (issue 11): keep the short episodes
        sim.episode.scale_limits = false;
        let sc = Scenario::Randomized {
            kinds: AnatomyKind::ALL.to_vec(),
            target: TargetChoice::Random,
            difficulty: Difficulty::Easy,
        };
        let mut b =
            ContextBatch::new(sim, sc, n, context, RewardConfig::shipped().unwrap(), true).unwrap();
        let obs0 = b.reset(11).unwrap().iter().map(|x| x.to_bits()).collect();
        let mut rng = SplitMix64::new(3);
        let mut trace = Vec::new();
        for t in 0..40 {
            if t == 7 {
                b.envs_mut()[2].inject_fault(Fault::Diverge);
            }
            let acts: Vec<[f64; 2]> = (0..n)
                .map(|_| [rng.range(-0.3, 1.0), rng.range(-1.0, 1.0)])
                .collect();
            let probs: Vec<[f64; 4]> = (0..n)
                .map(|i| [0.25 + 0.01 * i as f64, 0.25, 0.25, 0.25 - 0.01 * i as f64])
                .collect();
            let p = (context == Context::External).then_some(probs.as_slice());
            let out: Vec<EpisodeStep> = b.step(&acts, p).unwrap();
            trace.push((
                out.iter()
                    .flat_map(|o| o.obs.iter().copied())
                    .map(f32::to_bits)
                    .collect(),
                out.iter().map(|o| o.reward.total.to_bits()).collect(),
                out.iter().map(EpisodeStep::terminated).collect(),
                out.iter().map(EpisodeStep::truncated).collect(),
                out.iter()
                    .map(|o| o.oracle.index() * 4 + o.rule.index())
                    .collect(),
                out.iter()
                    .map(|o| {
                        o.final_obs
                            .as_ref()
                            .map_or(vec![], |f| f.iter().map(|x| x.to_bits()).collect())
                    })
                    .collect(),
            ));
        }
        assert_eq!(b.diverged_episodes(), 1);
        (obs0, trace)
    })
}

#[test]
fn the_training_path_is_independent_of_the_thread_count() {
    for ctx in [Context::Oracle, Context::External] {
        let one = run(ctx, 1);
        let resets: usize = one
            .1
            .iter()
            .map(|s| s.5.iter().filter(|f| !f.is_empty()).count())
            .sum();
        assert!(
            resets >= 6,
            "expected autoresets within 40 steps, got {resets}"
        );
        for threads in [2, 3] {
            let other = run(ctx, threads);
            assert_eq!(
                one.0, other.0,
                "{ctx}: reset observations differ on {threads} threads"
            );
            for (t, (a, b)) in one.1.iter().zip(&other.1).enumerate() {
                assert_eq!(
                    a, b,
                    "{ctx}: step {t} differs between 1 and {threads} threads"
                );
            }
        }
    }
}
