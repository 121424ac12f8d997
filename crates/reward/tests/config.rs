//! Config loading: the shipped file, partial files, and every error variant.
#![allow(clippy::unwrap_used)]

use vlpr_reward::*;

#[test]
fn shipped_toml_parses_and_equals_default() {
    let shipped = RewardConfig::from_toml_str(DEFAULT_TOML).unwrap();
    assert_eq!(shipped, RewardConfig::default());
    assert_eq!(RewardConfig::shipped().unwrap(), RewardConfig::default());
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/reward.toml");
    assert_eq!(
        RewardConfig::from_file(path).unwrap(),
        RewardConfig::default()
    );
    RewardConfig::default().validate().unwrap();
}

#[test]
fn empty_and_partial_files_fall_back_to_defaults() {
    assert_eq!(
        RewardConfig::from_toml_str("").unwrap(),
        RewardConfig::default()
    );
    let cfg = RewardConfig::from_toml_str("[terminal]\nsuccess_bonus = 10.0\n").unwrap();
    assert_eq!(cfg.terminal.success_bonus, 10.0);
    assert_eq!(cfg.terminal.failure_penalty, 50.0);
    assert_eq!(cfg.weights, PhaseWeights::default());
    let cfg = RewardConfig::from_toml_str(
        "[weights.bifurcation]\nprog = 0.1\nsafe = 0.2\ndev = 0.3\nbend = 0.4\n",
    )
    .unwrap();
    assert_eq!(cfg.weights.bifurcation.matrix(), [[0.1, 0.2], [0.3, 0.4]]);
    assert_eq!(cfg.weights.cruise, PhaseWeights::default().cruise);
}

#[test]
fn unknown_key_is_named() {
    let err =
        RewardConfig::from_toml_str("[risk]\nlambda_tau = 0.1\nlambda_x = 1.0\n").unwrap_err();
    assert!(
        matches!(&err, RewardError::UnknownKey { key, .. } if key == "lambda_x"),
        "{err}"
    );
    assert!(err.to_string().contains("lambda_x"));
    let err = RewardConfig::from_toml_str("[riskk]\n").unwrap_err();
    assert!(
        matches!(&err, RewardError::UnknownKey { key, .. } if key == "riskk"),
        "{err}"
    );
    let err = RewardConfig::from_toml_str(
        "[weights.cruise]\nprog = 1\nsafe = 1\ndev = 1\nbend = 1\nspeed = 2\n",
    )
    .unwrap_err();
    assert!(
        matches!(&err, RewardError::UnknownKey { key, .. } if key == "speed"),
        "{err}"
    );
}

#[test]
fn negative_lambda() {
    let err = RewardConfig::from_toml_str("[risk]\nlambda_e = -0.3\n").unwrap_err();
    assert!(
        matches!(&err, RewardError::NegativeLambda { field, value } if field == "risk.lambda_e" && *value == -0.3),
        "{err}"
    );
}

#[test]
fn non_finite_numbers_are_named() {
    let err = RewardConfig::from_toml_str("[risk]\nlambda_kappa = nan\n").unwrap_err();
    assert!(
        matches!(&err, RewardError::NonFinite { field, .. } if field == "risk.lambda_kappa"),
        "{err}"
    );
    let err = RewardConfig::from_toml_str("[terminal]\nsuccess_bonus = inf\n").unwrap_err();
    assert!(
        matches!(&err, RewardError::NonFinite { field, .. } if field == "terminal.success_bonus"),
        "{err}"
    );
    let err =
        RewardConfig::from_toml_str("[static_weights]\nprog = 1\nsafe = nan\ndev = 1\nbend = 1\n")
            .unwrap_err();
    assert!(
        matches!(&err, RewardError::NonFinite { field, .. } if field == "static_weights.safe"),
        "{err}"
    );
}

#[test]
fn negative_weights_and_thresholds() {
    let err = RewardConfig::from_toml_str(
        "[weights.retraction]\nprog = 0\nsafe = -1\ndev = 1\nbend = 1\n",
    )
    .unwrap_err();
    assert!(
        matches!(&err, RewardError::Negative { field, .. } if field == "weights.retraction.safe"),
        "{err}"
    );
    let err = RewardConfig::from_toml_str("[terminal]\nfailure_penalty = -5.0\n").unwrap_err();
    assert!(
        matches!(&err, RewardError::Negative { field, .. } if field == "terminal.failure_penalty"),
        "{err}"
    );
    let err = RewardConfig::from_toml_str("[oracle]\nbifurcation_ahead_mm = -1.0\n").unwrap_err();
    assert!(
        matches!(&err, RewardError::Negative { field, .. } if field == "oracle.bifurcation_ahead_mm"),
        "{err}"
    );
}

#[test]
fn malformed_toml_and_wrong_types() {
    let err = RewardConfig::from_toml_str("[risk\n").unwrap_err();
    assert!(matches!(err, RewardError::Parse { .. }), "{err}");
    let err = RewardConfig::from_toml_str("[risk]\nlambda_tau = \"big\"\n").unwrap_err();
    assert!(matches!(err, RewardError::Parse { .. }), "{err}");
    // a phase table must give all four weights
    let err = RewardConfig::from_toml_str("[weights.cruise]\nprog = 1.0\n").unwrap_err();
    assert!(matches!(err, RewardError::Parse { .. }), "{err}");
}

#[test]
fn missing_file_is_io_with_path() {
    let err = RewardConfig::from_file("/nonexistent/reward.toml").unwrap_err();
    assert!(
        matches!(&err, RewardError::Io { path, .. } if path.ends_with("reward.toml")),
        "{err}"
    );
    assert!(err.to_string().contains("/nonexistent/reward.toml"));
}

#[test]
fn bad_probabilities_name_row_and_sum() {
    let cfg = RewardConfig::default();
    let err = context_reward(&[0.5, 0.5, 0.5, 0.0], &Phi::default(), 0.0, &cfg).unwrap_err();
    assert!(
        matches!(err, RewardError::NotADistribution { row: 0, sum, .. } if sum == 1.5),
        "{err}"
    );
    assert!(err.to_string().contains("1.5"));
    let err = context_reward(&[1.5, -0.5, 0.0, 0.0], &Phi::default(), 0.0, &cfg).unwrap_err();
    assert!(
        matches!(err, RewardError::NotADistribution { min, .. } if min == -0.5),
        "{err}"
    );
}
