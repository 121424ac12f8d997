"""The procedural classifier's training objective (paper, Methodology B), with the entropy sign fixed.

``L = λ1·L_proc + λ2·L_temp − λ3·L_ent``:

- ``L_proc = −mean log p(g*_t | o_t)`` (cross-entropy, optionally class-weighted),
- ``L_temp = mean over pairs (t, t+1) of ‖z_{t+1} − z_t‖²₂``, the pairs being the samples of the batch
  that belong to the SAME episode and have consecutive step indices (nothing else is paired),
- ``L_ent = mean H(p(· | o_t))``, ``H = −Σ_g p log p``.

The paper writes ``+ λ3·L_ent`` in a minimised loss, which drives the entropy down, i.e. towards
overconfidence, the opposite of its stated purpose ("to prevent overconfident predictions"). We
subtract it (a confidence penalty, Pereyra et al. 2017), so a positive ``λ3`` rewards entropy; pass
``paper_sign=True`` to get the equation as printed.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F


@dataclass(frozen=True)
class LossWeights:
    """λ1 (cross-entropy), λ2 (temporal), λ3 (entropy; subtracted unless ``paper_sign``)."""

    ce: float = 1.0
    temporal: float = 0.01
    entropy: float = 0.05
    paper_sign: bool = False


def consecutive_pairs(episode: torch.Tensor, step: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Index pairs (a, b) of the batch with ``episode[a] == episode[b]`` and ``step[b] == step[a] + 1``.

    Works on any batch order; duplicates of a (episode, step) key pair with the first copy only.
    """
    episode = episode.reshape(-1).long()
    step = step.reshape(-1).long()
    n = episode.numel()
    if n < 2:
        e = torch.zeros(0, dtype=torch.long, device=episode.device)
        return e, e
    # Unique, order-preserving key per sample: (episode, step) → one int64.
    smin = step.min()
    span = int((step.max() - smin).item()) + 2
    key = (episode - episode.min()) * span + (step - smin)
    order = torch.argsort(key, stable=True)
    sk = key[order]
    pos = torch.searchsorted(sk, key + 1)
    found = (pos < n) & (sk[pos.clamp(max=n - 1)] == key + 1)
    a = torch.nonzero(found).reshape(-1)
    b = order[pos[a]]
    return a, b


def entropy(logits: torch.Tensor) -> torch.Tensor:
    """H(p) per sample, nats, p = softmax(logits)."""
    logp = F.log_softmax(logits, dim=-1)
    return -(logp.exp() * logp).sum(dim=-1)


def temporal_term(z: torch.Tensor, episode: torch.Tensor, step: torch.Tensor) -> tuple[torch.Tensor, int]:
    """Mean ‖z_b − z_a‖² over :func:`consecutive_pairs`; 0 when there is none. Returns (term, pairs)."""
    a, b = consecutive_pairs(episode, step)
    if a.numel() == 0:
        return z.sum() * 0.0, 0
    return ((z[b] - z[a]) ** 2).sum(dim=-1).mean(), int(a.numel())


def procedural_loss(
    logits: torch.Tensor,
    z: torch.Tensor,
    labels: torch.Tensor,
    episode: torch.Tensor,
    step: torch.Tensor,
    weights: LossWeights = LossWeights(),
    class_weight: torch.Tensor | None = None,
) -> dict[str, torch.Tensor]:
    """All terms and the total: keys ``loss``, ``ce``, ``temporal``, ``entropy``, ``pairs``."""
    ce = F.cross_entropy(logits, labels.long(), weight=class_weight)
    temp, pairs = temporal_term(z, episode, step)
    ent = entropy(logits).mean()
    sign = 1.0 if weights.paper_sign else -1.0
    total = weights.ce * ce + weights.temporal * temp + sign * weights.entropy * ent
    return {"loss": total, "ce": ce.detach(), "temporal": temp.detach(), "entropy": ent.detach(),
            "pairs": torch.tensor(pairs)}
