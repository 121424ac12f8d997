//! Cost per control step of the QP safety filter, by case: the policy's action already feasible
//! (no solve), an action the QP moves (box and coupled rows active), and an infeasible set (hold).
//!
//! `cargo run --release -p vlpr-robot --example safety_filter_bench -- [--steps N] [--seed S]`
//!
//! Prints one JSON line per case and a summary line last (µs per step: median, p99, mean; IPM
//! iterations mean).

use anyhow::{Context, Result};
use vlpr_robot::safety::filter::{
    FilterConfig, FilterDecision, FilterInput, RiskSignals, SafetyFilter, StrokeLimits,
};

struct Lcg(u64);
impl Lcg {
    fn unit(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
}

fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() - 1) as f64 * q).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let mut steps = 20_000usize;
    let mut seed = 1u64;
    let mut i = 1;
    while i < args.len() {
        match args[i].as_str() {
            "--steps" => {
                steps = args.get(i + 1).context("--steps needs a value")?.parse()?;
                i += 2;
            }
            "--seed" => {
                seed = args.get(i + 1).context("--seed needs a value")?.parse()?;
                i += 2;
            }
            other => anyhow::bail!("unknown argument {other:?} (use --steps N --seed S)"),
        }
    }
    let mut filter = SafetyFilter::new(FilterConfig::default(), 3.0, 30.0, 0.1)?;
    let mut rng = Lcg(seed);
    let mut summary = serde_json::Map::new();
    summary.insert("steps_per_case".into(), steps.into());
    for case in ["feasible", "projected", "infeasible"] {
        let mut us = Vec::with_capacity(steps);
        let mut iters = 0u64;
        let mut holds = 0usize;
        let mut modified = 0usize;
        for _ in 0..steps {
            let (action, inserted_mm, stroke, xi) = match case {
                "feasible" => (
                    [rng.unit() * 1.6 - 0.8, rng.unit() * 1.6 - 0.8],
                    100.0,
                    StrokeLimits::UNLIMITED,
                    0.1,
                ),
                // Out of the box, under moderate-to-high risk: box and coupled rows bind.
                "projected" => (
                    [rng.unit() * 4.0 - 2.0, rng.unit() * 4.0 - 2.0],
                    100.0,
                    StrokeLimits {
                        advance_max_mm: rng.unit() * 3.0,
                        retract_max_mm: 3.0,
                    },
                    0.5 + 0.5 * rng.unit(),
                ),
                _ => (
                    [rng.unit(), rng.unit()],
                    505.0 + rng.unit() * 10.0,
                    StrokeLimits {
                        advance_max_mm: 3.0,
                        retract_max_mm: 0.0,
                    },
                    0.0,
                ),
            };
            let out = filter.filter(&FilterInput {
                action,
                inserted_mm,
                stroke,
                risk: RiskSignals {
                    xi: Some(xi.min(0.999)),
                    ..RiskSignals::default()
                },
            })?;
            us.push(out.solve_us);
            iters += u64::from(out.iterations);
            match out.decision {
                FilterDecision::Hold(_) => holds += 1,
                FilterDecision::Act { modified: true, .. } => modified += 1,
                FilterDecision::Act { .. } => {}
            }
        }
        us.sort_by(f64::total_cmp);
        let mean = us.iter().sum::<f64>() / us.len().max(1) as f64;
        let line = serde_json::json!({
            "case": case,
            "steps": steps,
            "us_median": quantile(&us, 0.5),
            "us_p99": quantile(&us, 0.99),
            "us_mean": mean,
            "iterations_mean": iters as f64 / steps.max(1) as f64,
            "modified": modified,
            "holds": holds,
        });
        println!("{line}");
        summary.insert(format!("{case}_us_median"), quantile(&us, 0.5).into());
        summary.insert(format!("{case}_us_p99"), quantile(&us, 0.99).into());
    }
    println!("{}", serde_json::Value::Object(summary));
    Ok(())
}
