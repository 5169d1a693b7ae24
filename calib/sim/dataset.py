"""torch Dataset over SimSampler (the only module of calib.sim that imports torch).

Each item is a dict of tensors: image float32 (3, H, W) in [0, 1], xyz float32 (N, 3), intensity (N,),
K (3, 3), D (n,), T_cam_lidar (4, 4) float32, plus ``index``. Points are subsampled (or padded by
repetition) to ``num_points`` so items batch with the default collate; ``num_points=None`` keeps all
(use a custom collate then). Workers each build their own scenes; item i is the same in any worker.
"""

from __future__ import annotations

import numpy as np
import torch
from torch.utils.data import Dataset

from calib.sim.sampler import SimSampler


class SimDataset(Dataset):
    """Synthetic samples as tensors; ``sampler_kwargs`` go to SimSampler (image_size, lidar_model, ...)."""

    def __init__(self, seed: int, length: int = 10_000, num_points: int | None = 40_960, **sampler_kwargs) -> None:
        self.seed, self.length, self.num_points = int(seed), int(length), num_points
        self.sampler_kwargs = sampler_kwargs
        self._sampler: SimSampler | None = None

    def __len__(self) -> int:
        return self.length

    @property
    def sampler(self) -> SimSampler:
        if self._sampler is None:  # built lazily so each DataLoader worker has its own scene cache
            self._sampler = SimSampler(self.seed, num_samples=self.length, **self.sampler_kwargs)
        return self._sampler

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        d = self.sampler.sample(int(index))
        xyz, inten = d["xyz"], d["intensity"]
        if self.num_points is not None and len(xyz):
            rng = np.random.default_rng([self.seed, int(index), 3])
            replace = len(xyz) < self.num_points
            sel = rng.choice(len(xyz), self.num_points, replace=replace)
            xyz, inten = xyz[sel], inten[sel]
        return {
            "image": torch.from_numpy(d["image"]).permute(2, 0, 1).float() / 255.0,
            "xyz": torch.from_numpy(np.ascontiguousarray(xyz)),
            "intensity": torch.from_numpy(np.ascontiguousarray(inten)),
            "K": torch.from_numpy(d["K"]).float(),
            "D": torch.from_numpy(np.r_[d["D"], np.zeros(max(0, 5 - len(d["D"])))][:5]).float(),
            "T_cam_lidar": torch.from_numpy(d["T_cam_lidar"]).float(),
            "index": torch.tensor(int(index)),
        }
