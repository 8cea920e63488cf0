"""TinyTaxiNet: the fully connected ReLU network 128-16-8-8-2 of the TaxiNet case study.

Input: the 8x16 TinyTaxiNet features (see `preprocess.py`), flattened row by row to 128 values.
Output: (cte in m, he in deg).
"""

from __future__ import annotations

import torch
from torch import nn

from .architecture import LAYERS, OUTPUTS  # noqa: F401  (OUTPUTS: imported from here)


class TinyTaxiNet(nn.Module):
    def __init__(self):
        super().__init__()
        mods: list[nn.Module] = []
        for i, (a, b) in enumerate(zip(LAYERS, LAYERS[1:])):
            mods.append(nn.Linear(a, b))
            if i < len(LAYERS) - 2:
                mods.append(nn.ReLU())
        self.net = nn.Sequential(*mods)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """features [B, 128] -> [B, 2] = (cte m, he deg)."""
        return self.net(x)
