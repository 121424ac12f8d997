"""A tiny phase classifier of our own, to test the `model` context hook (the real one is separate)."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import torch
from torch import nn


class TinyClassifier(nn.Module):
    """p(g | o_t) = softmax(W [mean(image)/255, s_pose, g_goal, s_geo] + b), fixed random weights."""

    def __init__(self) -> None:
        super().__init__()
        torch.manual_seed(0)
        self.head = nn.Linear(1 + 12 + 4 + 8, 4)
        self.calls = 0

    @torch.no_grad()
    def __call__(self, o: Mapping[str, np.ndarray]) -> np.ndarray:  # type: ignore[override]
        self.calls += 1
        img = torch.as_tensor(o["image"], dtype=torch.float32).mean(dim=(1, 2)).unsqueeze(-1) / 255.0
        x = torch.cat([img, torch.as_tensor(o["s_pose"]), torch.as_tensor(o["g_goal"]), torch.as_tensor(o["s_geo"])], dim=-1)
        return torch.softmax(self.head(x).double(), dim=-1).numpy()
