"""Fixed, saved perturbations: the initial guess per sample, point noise and image occlusion per condition.

Everything random is drawn from a per-sample seed (``calib.train.protocols.sample_seed(seed, index)``) and
written to ``inits.json``; a run given that file reuses it verbatim, so two runs and two models see the
same test set. Conditions follow the paper's Table 4: Gaussian point noise sigma (m) on every coordinate,
and square occlusion patches of a given side (px) painted black.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from calib.errors import InputError
from calib.train.protocols import PROTOCOLS, sample_init, sample_seed

OCCLUSION_PATCHES = 20  # patches per image; the paper gives only their size, 20 hide 0.9% (16 px) to 3.5%
# (32 px) of a KITTI image, enough to cut matches without hiding the scene
INITS_VERSION = 1


@dataclass(frozen=True)
class Condition:
    """One robustness setting: noise_m (Gaussian sigma per coordinate, m), occlusion_px (patch side, px)."""

    noise_m: float
    occlusion_px: int

    @property
    def label(self) -> str:
        return f"noise_{self.noise_m:g}_occlusion_{self.occlusion_px}x{self.occlusion_px}"


def _cond_seed(s: int, cond: Condition, what: int) -> int:
    ss = np.random.SeedSequence([s, what, int(round(cond.noise_m * 1e6)), int(cond.occlusion_px)])
    return int(ss.generate_state(1)[0])


@dataclass
class InitStore:
    """The saved perturbations of one test set: ``{key: {index, sample_seed, T_init, conditions}}``."""

    protocol: str
    seed: int
    samples: dict = field(default_factory=dict)
    frozen: bool = False  # True when loaded from a file: every key must already be in it

    def init_for(self, key: str, index: int, T_gt: np.ndarray) -> np.ndarray:
        """T_init (4, 4) of a sample: saved, or drawn per the protocol from its per-sample seed."""
        if key in self.samples:
            return np.asarray(self.samples[key]["T_init"], dtype=np.float64)
        if self.frozen:
            raise InputError(f"sample {key!r} is not in the saved inits: the data differ from the saved "
                             "run; evaluate the same --data or drop --inits")
        s = sample_seed(self.seed, index)
        T = sample_init(T_gt, self.protocol, np.random.default_rng(s))
        self.samples[key] = {"index": index, "sample_seed": s, "T_init": T.tolist(), "conditions": {}}
        return T

    def condition_for(self, key: str, cond: Condition, shape_hw: tuple[int, int]) -> dict:
        """``{noise_seed, boxes}``: the seed of the point noise and the occlusion patches [[x0, y0, side]]."""
        entry = self.samples[key]
        if cond.label in entry["conditions"]:
            return entry["conditions"][cond.label]
        if self.frozen:
            raise InputError(f"condition {cond.label} of {key!r} is not in the saved inits: use the saved "
                             "--noise/--occlusion values or drop --inits")
        s = int(entry["sample_seed"])
        boxes = []
        if cond.occlusion_px > 0:
            rng = np.random.default_rng(_cond_seed(s, cond, 2))
            H, W = shape_hw
            side = int(cond.occlusion_px)
            xs = rng.integers(0, max(W - side, 1), OCCLUSION_PATCHES)
            ys = rng.integers(0, max(H - side, 1), OCCLUSION_PATCHES)
            boxes = [[int(x), int(y), side] for x, y in zip(xs, ys)]
        c = {"noise_seed": _cond_seed(s, cond, 1), "boxes": boxes}
        entry["conditions"][cond.label] = c
        return c

    def to_json(self) -> dict:
        return {"version": INITS_VERSION, "protocol": self.protocol, "seed": self.seed,
                "samples": self.samples}

    def save(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.to_json(), indent=1, sort_keys=True))


def load_inits(path: str | Path, protocol: str, seed: int | None = None) -> InitStore:
    """Read a saved ``inits.json``; its protocol must match the requested one."""
    try:
        d = json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise InputError(f"cannot read saved inits {path}: {err}; pass the inits.json an earlier run wrote") from err
    if d.get("version") != INITS_VERSION or "samples" not in d:
        raise InputError(f"{path} is not an inits.json of this version ({INITS_VERSION}); rerun without --inits")
    if d["protocol"] != protocol:
        raise InputError(f"{path} holds protocol {d['protocol']!r}, not {protocol!r}: pass --protocol {d['protocol']}")
    if seed is not None and int(seed) != int(d["seed"]):
        raise InputError(f"{path} was drawn with seed {d['seed']}, not {seed}: drop --seed or --inits")
    return InitStore(protocol, int(d["seed"]), d["samples"], frozen=True)


def new_inits(protocol: str, seed: int) -> InitStore:
    if protocol not in PROTOCOLS:
        raise InputError(f"unknown protocol {protocol!r}: use one of {', '.join(PROTOCOLS)}")
    return InitStore(protocol, int(seed))


def add_point_noise(xyz: np.ndarray, sigma_m: float, noise_seed: int) -> np.ndarray:
    """xyz (N, 3) plus N(0, sigma^2) on every coordinate (float64)."""
    xyz = np.asarray(xyz, dtype=np.float64)
    if sigma_m <= 0:
        return xyz
    return xyz + np.random.default_rng(noise_seed).normal(0.0, sigma_m, xyz.shape)


def occlude(image: np.ndarray, boxes: list) -> np.ndarray:
    """A copy of image (H, W, 3) with every [x0, y0, side] patch painted black."""
    if not boxes:
        return image
    out = image.copy()
    for x0, y0, side in boxes:
        out[y0:y0 + side, x0:x0 + side] = 0
    return out
