"""vlpr_bridge.reward against the golden numbers of crates/reward/tests/golden.rs."""

import numpy as np
import pytest

import vlpr_bridge as vb
from vlpr_bridge import reward


def test_risk_golden() -> None:
    assert reward.risk(10.0, 1.0, 0.5) == pytest.approx(0.29531191028128656, abs=1e-12)
    assert reward.risk(10.0, 1.0, -0.5) == pytest.approx(0.29531191028128656, abs=1e-12)
    assert reward.risk(0.0, 0.0, 0.0) == 0.0
    cfg = vb.RewardConfig.from_toml("[risk]\nlambda_tau = 0.1\nlambda_e = 0.5\nlambda_kappa = 2.0\n")
    assert reward.risk(5.0, 2.0, 0.5, config=cfg) == pytest.approx(0.8646647167633873, abs=1e-12)
    arr = reward.risk([10.0, 0.0], [1.0, 0.0], 0.5)
    assert isinstance(arr, np.ndarray) and arr.dtype == np.float64
    np.testing.assert_allclose(arr, [0.29531191028128656, 1 - np.exp(-0.25)], rtol=1e-12)


def test_weights_golden() -> None:
    np.testing.assert_allclose(reward.weights("cruise", 0.5), [[0.5, 0.00375], [0.02, 0.2]], rtol=1e-12)
    b = reward.weights(1, 0.5)
    np.testing.assert_allclose(b, [[0.3, 0.0075], [0.09, 0.75]], rtol=1e-12)
    assert reward.weights("retraction", 0.5)[0, 0] == 0.0
    np.testing.assert_allclose(reward.weights("final_align", 0.5)[:, 0], [0.25, 0.15], rtol=1e-12)
    assert reward.weights("cruise", 0.5).shape == (2, 2)


def test_context_reward_golden() -> None:
    phi = reward.phi(2.0, 11.0, 0.5, 0.2)
    np.testing.assert_allclose(phi, [[2.0, -11.0], [-0.5, -0.04]], rtol=1e-12)
    eye = np.eye(4)
    r = reward.context_reward(eye, np.stack([phi] * 4), np.full(4, 0.5))
    np.testing.assert_allclose(r, [0.94075, 0.4425, -0.1305, 0.329], rtol=1e-12, atol=1e-12)
    assert reward.context_reward([0.4, 0.3, 0.2, 0.1], phi, 0.5) == pytest.approx(0.51585, abs=1e-12)
    assert reward.static_reward(phi) == pytest.approx(1.833, abs=1e-12)
    assert reward.terminal_reward("success") == 50.0
    assert reward.terminal_reward("unsafe_force") == -50.0
    assert reward.terminal_reward("step_limit") == 0.0


def test_reward_errors() -> None:
    with pytest.raises(vb.InvalidInput, match="distribution"):
        reward.context_reward([[0.5, 0.5, 0.5, 0.0]], np.zeros((1, 2, 2)), [0.1])
    with pytest.raises(vb.InvalidInput):
        reward.risk(-1.0, 0.0, 0.0)
    with pytest.raises(vb.InvalidInput):
        reward.weights("cruising", 0.1)
    with pytest.raises(vb.InvalidInput):
        reward.context_reward(np.ones((2, 3)) / 3, np.zeros((2, 2, 2)), [0.1, 0.1])
    with pytest.raises(vb.InvalidConfig, match="nope"):
        vb.RewardConfig.from_toml("[risk]\nnope = 1\n")
    assert issubclass(vb.InvalidInput, vb.VlprError)


def test_config_may_be_a_path(tmp_path):
    from vlpr_bridge import reward

    p = tmp_path / "reward.toml"
    p.write_text("[risk]\nlambda_tau = 0.5\nlambda_e = 0.0\nlambda_kappa = 0.0\n")
    xi = reward.risk(2.0, 0.0, 0.0, config=p)
    assert abs(xi - (1.0 - __import__("math").exp(-1.0))) < 1e-12
    assert abs(reward.risk(2.0, 0.0, 0.0, config=str(p)) - xi) < 1e-15
    w = reward.weights("cruise", 0.25, config=p)
    assert w.shape == (2, 2)


def test_config_path_errors_are_typed(tmp_path):
    import pytest

    import vlpr_bridge
    from vlpr_bridge import reward

    p = tmp_path / "bad.toml"
    p.write_text("[risk]\nbogus = 1\n")
    with pytest.raises(vlpr_bridge.InvalidConfig):
        reward.risk(1.0, 0.0, 0.0, config=p)
