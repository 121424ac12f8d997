"""The procedural loss against hand-computed values; the temporal term's pairing."""

from __future__ import annotations

import math

import pytest
import torch

from vlpr_bridge.classifier.loss import LossWeights, consecutive_pairs, entropy, procedural_loss, temporal_term


def test_cross_entropy_and_entropy_by_hand() -> None:
    logits = torch.tensor([[0.0, 0.0, 0.0, 0.0], [math.log(3.0), 0.0, 0.0, 0.0]])
    labels = torch.tensor([2, 0])
    z = torch.zeros(2, 3)
    # p0 uniform: CE = log 4, H = log 4; p1 = (1/2, 1/6, 1/6, 1/6): CE = log 2,
    # H = 1/2 log 2 + 3 · 1/6 log 6
    h1 = 0.5 * math.log(2.0) + 0.5 * math.log(6.0)
    t = procedural_loss(logits, z, labels, torch.tensor([0, 1]), torch.tensor([0, 0]), LossWeights(1.0, 1.0, 0.0))
    assert float(t["ce"]) == pytest.approx((math.log(4.0) + math.log(2.0)) / 2, abs=1e-6)
    assert float(t["entropy"]) == pytest.approx((math.log(4.0) + h1) / 2, abs=1e-6)
    assert entropy(logits).tolist() == pytest.approx([math.log(4.0), h1], abs=1e-6)


def test_total_subtracts_entropy_unless_paper_sign() -> None:
    logits = torch.tensor([[1.0, 0.0, -1.0, 0.5], [0.2, 0.1, 0.0, -0.3], [2.0, 0.0, 0.0, 0.0]])
    labels = torch.tensor([0, 1, 0])
    z = torch.tensor([[0.0, 0.0], [1.0, 2.0], [4.0, 4.0]])
    ep, st = torch.tensor([5, 5, 5]), torch.tensor([0, 1, 2])
    w = LossWeights(ce=0.7, temporal=0.3, entropy=0.2)
    t = procedural_loss(logits, z, labels, ep, st, w)
    # pairs (0,1), (1,2): ‖(1,2)‖² = 5, ‖(3,2)‖² = 13 → mean 9
    assert float(t["temporal"]) == pytest.approx(9.0)
    assert int(t["pairs"]) == 2
    expect = 0.7 * float(t["ce"]) + 0.3 * 9.0 - 0.2 * float(t["entropy"])
    assert float(t["loss"]) == pytest.approx(expect, rel=1e-6)
    tp = procedural_loss(logits, z, labels, ep, st, LossWeights(0.7, 0.3, 0.2, paper_sign=True))
    assert float(tp["loss"]) == pytest.approx(expect + 0.4 * float(t["entropy"]), rel=1e-6)


def test_entropy_gradient_raises_entropy() -> None:
    # the confidence penalty alone: a gradient step must increase H(p)
    logits = torch.tensor([[3.0, 0.0, 0.0, 0.0]], requires_grad=True)
    t = procedural_loss(logits, torch.zeros(1, 2), torch.tensor([0]), torch.tensor([0]), torch.tensor([0]), LossWeights(0.0, 0.0, 1.0))
    t["loss"].backward()
    assert logits.grad is not None
    h0 = float(entropy(logits.detach()))
    h1 = float(entropy(logits.detach() - 0.1 * logits.grad))
    assert h1 > h0


def test_pairs_only_same_episode_consecutive_steps() -> None:
    # batch order shuffled; episodes 1 and 2 both have step 3 and 4; episode 2 has a gap 4 → 6
    episode = torch.tensor([2, 1, 1, 2, 2, 3, 1])
    step = torch.tensor([4, 3, 5, 3, 6, 0, 4])
    a, b = consecutive_pairs(episode, step)
    got = sorted((int(episode[i]), int(step[i]), int(episode[j]), int(step[j])) for i, j in zip(a, b))
    assert got == [(1, 3, 1, 4), (1, 4, 1, 5), (2, 3, 2, 4)]


def test_temporal_term_ignores_cross_episode_neighbours() -> None:
    z = torch.tensor([[0.0], [10.0], [1.0]])
    # sample 1 is the next step index but another episode: only (0, 2) pairs
    term, n = temporal_term(z, torch.tensor([0, 1, 0]), torch.tensor([7, 8, 8]))
    assert n == 1 and float(term) == pytest.approx(1.0)
    term, n = temporal_term(z, torch.tensor([0, 1, 2]), torch.tensor([0, 1, 2]))
    assert n == 0 and float(term) == 0.0
