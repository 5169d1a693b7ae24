"""Network configurations: ``paper`` (the paper's sizes), ``cpu`` (the shipped default), ``tiny`` (tests).

Plain frozen dataclass with a comment per field; ``get_config(name, **overrides)`` is the one factory.
Ablation switches (paper Table 4 style) live here so a checkpoint records how it was trained.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace


@dataclass(frozen=True)
class NetConfig:
    name: str = "cpu"
    # --- input ---
    image_area: int = 160 * 512  # network image pixels; any input is resized to this area, aspect kept
    image_multiple: int = 16  # network image sides are multiples of the coarse stride
    voxel_m: float = 0.2  # voxel grid before sampling (paper: 0.1 m)
    num_points: int = 4096  # points sampled after the voxel grid (paper: 20480)
    max_range_m: float = 80.0  # farther returns are dropped (sparse, rarely matched)
    # --- encoders ---
    point_encoder: str = "pointnet2"  # "pointnet2" (set abstraction, fast) | "dgcnn" (paper)
    num_fine: int = 768  # fine points (the 3D side of fine matching)
    sa_k: int = 16  # neighbours per fine point in the first set abstraction / DGCNN k
    fine_dim: int = 64  # fine feature width, both modalities
    image_block: str = "basic"  # "basic" (ResNet18-style) | "bottleneck" (ResNet50)
    image_blocks: tuple = (1, 1, 1)  # residual blocks at strides 4, 8, 16
    image_widths: tuple = (24, 48, 64)  # channels at strides 4, 8, 16 (before the bottleneck expansion)
    stem_width: int = 24
    # --- superpoints / superpixels / transformer ---
    num_superpoints: int = 192  # FPS centres over the fine points
    group_k: int = 12  # fine points grouped into each superpoint (radius-limited kNN)
    group_radius_m: float = 4.0  # superpoint radius r (Eq. 8); kNN beyond r is dropped
    dim: int = 64  # transformer width
    heads: int = 4
    layers: int = 2  # each layer: self-attention (both modalities) + cross-attention (both ways)
    proj_dim: int = 64  # SL projection head output (paper: 256)
    fine_window: int = 3  # fine search window, in coarse cells per side, centred on the matched cell
    coarse_temp: float = 0.1  # dual-softmax temperature
    tau: float = 0.1  # NT-Xent temperature (Eq. 1, 5)
    top_k: int = 128  # at most this many superpoints kept as matches at inference ...
    inview_threshold: float = 0.5  # ... those with in-view probability above this ...
    min_matches: int = 16  # ... but never fewer than this many (by score)
    prior_inview: bool = True  # in-view score also sees where the prior projects the superpoint
    direction_prior: bool = True  # coarse similarity += g * cos(superpoint direction, superpixel ray), g learned
    # --- ablations ---
    use_sl: bool = True  # --no-sl drops the contrastive module (Eq. 1-7)
    two_stage: bool = True  # --single-stage: correspondences are superpoint centres <-> cell centres
    use_dpnp: bool = True  # --no-dpnp drops L_proj (Eq. 16-18)
    use_dc: bool = True  # --no-dc: fixed lambdas instead of GradNorm
    # --- training ---
    lr: float = 1e-3
    lr_decay: float = 0.25  # x0.25 ...
    lr_decay_every: int = 5  # ... every 5 "epochs" (epoch_steps steps each)
    epoch_steps: int = 2000
    lambdas: tuple = (0.5, 0.5, 0.5)  # contrast, match, proj (paper: lambda = 0.5)
    lambda_pose_t: float = 0.5  # lambda in L_pose (Eq. 16)
    gradnorm_alpha: float = 1.5  # GradNorm asymmetry (Chen et al. 2018)
    gradnorm_lr: float = 0.025
    gradnorm_every: int = 4  # GradNorm update every n steps (each costs one partial backward per task)
    dpnp_iters: int = 5  # LM iterations in training (started at the truth, so few are needed)

    def to_dict(self) -> dict:
        d = asdict(self)
        return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}


_CONFIGS = {
    "cpu": NetConfig(),
    "tiny": NetConfig(
        name="tiny", image_area=64 * 192, voxel_m=0.3, num_points=768, num_fine=256, sa_k=8, fine_dim=16,
        image_blocks=(1, 1, 1), image_widths=(8, 16, 24), stem_width=8, num_superpoints=48, group_k=8,
        dim=32, heads=2, layers=1, proj_dim=16, top_k=48, epoch_steps=50,
    ),
    "paper": NetConfig(
        name="paper", image_area=160 * 512, voxel_m=0.1, num_points=20480, point_encoder="dgcnn",
        num_fine=4096, sa_k=20, fine_dim=128, image_block="bottleneck", image_blocks=(3, 4, 6),
        image_widths=(64, 128, 256), stem_width=64, num_superpoints=1024, group_k=16, dim=256, heads=8,
        layers=4, proj_dim=256, top_k=512, epoch_steps=20000,
    ),
}

CONFIG_NAMES = tuple(_CONFIGS)


def get_config(name: str = "cpu", **overrides) -> NetConfig:
    """The named config with ``overrides`` (field=value) applied; unknown names raise ValueError."""
    if name not in _CONFIGS:
        raise ValueError(f"unknown network config {name!r}: use one of {', '.join(CONFIG_NAMES)}")
    cfg = _CONFIGS[name]
    if overrides:
        fields = set(cfg.to_dict())
        bad = set(overrides) - fields
        if bad:
            raise ValueError(f"unknown config fields {sorted(bad)}")
        overrides = {k: tuple(v) if isinstance(v, list) else v for k, v in overrides.items()}
        cfg = replace(cfg, **overrides)
    return cfg


def config_from_dict(d: dict) -> NetConfig:
    """Rebuild a config saved with ``to_dict`` (checkpoints, resolved run configs)."""
    d = dict(d)
    name = d.pop("name", "cpu")
    base = get_config(name if name in _CONFIGS else "cpu")
    known = {k: v for k, v in d.items() if k in base.to_dict()}
    return replace(base, name=name, **{k: tuple(v) if isinstance(v, list) else v for k, v in known.items()})
