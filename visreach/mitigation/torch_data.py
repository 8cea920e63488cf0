"""A `torch.utils.data.Dataset` over a `visreach dataset` file, for training one's own monitor."""

from __future__ import annotations

from pathlib import Path

import torch

from . import dataset


class BRTDataset(torch.utils.data.Dataset):
    """(observation, label, state) tensors of one split (0 train, 1 held out, None both), in memory."""

    def __init__(self, path: str | Path, split: int | None = 0):
        self.records = dataset.read(Path(path), split=split)

    def __len__(self) -> int:
        return len(self.records.label)

    def __getitem__(self, i: int):
        r = self.records
        return (torch.as_tensor(r.observations[i]), torch.tensor(bool(r.label[i])),
                torch.as_tensor(r.states[i]))
