"""Training configuration: :class:`TrainConfig` (frozen; saved as RUN/config.yaml and in checkpoints)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from ldyno.model.config import ModelConfig, check_score_rule


@dataclass(frozen=True)
class AugmentConfig:
    """Training augmentation (seeded): photometric per frame, and an optional mirror image of whole windows."""

    brightness: float = 0.1       # additive offset drawn from ±brightness (image in [0, 1])
    contrast: float = 0.2         # gain around 0.5 drawn from 1 ± contrast
    gamma: float = 0.2            # exponent drawn from exp(±gamma)
    noise_std: float = 0.01       # std of additive Gaussian pixel noise
    hflip: float = 0.5            # probability that a window is mirrored left-right: frames, cell labels and pose
                                  #   targets (t_x and the rotation about y and z change sign) alike; 0 = off


@dataclass(frozen=True)
class ConsistencyConfig:
    """Per-cell consistency labels from ORB matches checked against the IMU proxy's epipolar geometry."""

    orb_features: int = 1000      # ORB keypoints per full-size frame
    match_ratio: float = 0.8      # Lowe ratio for mutual nearest-neighbour matching
    label_gaps: tuple[int, ...] = (8,)   # labels of pair (k, k+1) come from matching frame k+1−gap with k+1 under
                                  # the composed proxies, for each gap (counts summed): a longer baseline shows slow
                                  # independent motion better (validation seeds 200-202, match-label recall 0.31 at
                                  # gap 4, 0.48 at 8, 0.62 at 16, precision 0.80-0.83 at all)
    consistent_px: float = 1.0    # Sampson distance (px, undistorted) below which a match is consistent
    inconsistent_px: float = 2.0  # ... above which it is inconsistent (between: no label)
    min_translation_m: float = 0.002  # below this baseline use the rotation-only (homography) error instead
    unlabelled_target: float = 0.25   # target of cells without matches: below consistent textured cells (at 0.5 the
                                      #   mask learnt to keep textureless cells: validation informedness 0.29 vs 0.37)
    unlabelled_weight: float = 0.1    # ... and its BCE weight (0 = ignore cells without matches)
    inconsistent_cell_count: int = 2  # ≥ 1: a cell with at least this many inconsistent matches (all gaps together)
                                      #   is labelled inconsistent outright (target 0), as a moving object's cell also
                                      #   holds matches that happen to look consistent; 0 = off (target = consistent
                                      #   share). 2 with label_gaps (8,): the mask ranks moving objects below
                                      #   textureless cells (validation informedness 0.514 vs 0.482; checkpoint README)
    inconsistent_weight: float = 8.0  # BCE weight of a fully inconsistent cell (linear in 1 − target from 1):
                                      # moving objects look consistent in some pairs, so their evidence counts more
                                      # (8 since the session-31 checkpoint: at 4 and lr 1e-4 the later epochs
                                      # bought static recall with moving keypoints; checkpoint README)


@dataclass(frozen=True)
class TrainConfig:
    """Everything `ldyno-vio train` needs besides the data paths and the output folder."""

    model: ModelConfig = field(default_factory=ModelConfig)   # network shape (stored in the checkpoint)
    objective: Literal["pose", "pose+consistency", "consistency"] = "consistency"  # loss: the paper's pose MSE,
                                  #   + the per-cell consistency BCE, or the BCE alone (PoseNet untrained; the
                                  #   shipped recipe: pose+consistency and pose validated worse)
    epochs: int = 8               # total epochs (a resumed run continues up to this number)
    window: int = 5               # frames per training window (window − 1 relative poses)
    window_stride: int = 4        # step between the first frames of consecutive training windows (4: each pair
                                  #   once per epoch with window 5; more epochs in the same CPU time)
    batch_size: int = 8           # windows per optimiser step (per process under DDP)
    lr: float = 1e-4              # AdamW learning rate (at 1e-3 the validation mask metric peaked after epoch 1,
                                  #   at 2e-4 it swung from epoch to epoch; 1e-4 since the session-31 checkpoint)
    lr_schedule: Literal["constant", "cosine"] = "cosine"  # per epoch: constant, or cosine from lr (epoch 1)
                                  #   down to lr · lr_min_ratio (last epoch); a --resume to more epochs re-plans it
    lr_min_ratio: float = 0.1     # the cosine schedule's final fraction of lr
    weight_decay: float = 1e-4    # AdamW weight decay
    weight_average: float = 0.0   # decay per optimiser step of an exponential moving average of the weights
                                  #   (ldyno.training.averaging); validation, best.pt and the saved weights use
                                  #   the average, the optimiser the raw weights; 0 = off (the raw weights)
    beta: float = 1.0             # rotation weight in the pose MSE (both terms in model output units)
    consistency_weight: float = 2.0  # weight of the per-cell BCE term (objective pose+consistency)
    val_fraction: float = 0.2     # last fraction (by time) of each sequence kept for validation
    proxy_init: Literal["vio", "estimate", "groundtruth"] = "vio"  # IMU proxy windows' start state: vio = the
                                  #   project's VIO on the full image (own sensors; ldyno.proxies.vio_estimate);
                                  #   estimate = IMU-only from a still start (drifts); groundtruth = the truth
                                  #   (an evaluation aid, never the default)
    val_keep_ratio: float = 0.51  # validation mask metric (--val-path sequences): the mask's kept area, as run's
    val_smoothing: float = 0.0    # ... its attention smoothing (run's attention_smoothing default)
    val_min_frames: int = 5       # ... its minimum over recent frames (run's attention_min_frames default)
    val_neighbour_min: float = 0.5  # ... and its 3×3 neighbourhood minimum's weight (run's attention_neighbour_min)
    val_select: Literal["informedness", "dynamic_ratio"] = "informedness"  # the metric that picks RUN/best.pt:
                                  #   static recall − dynamic recall of the mask (highest; 0 = full image or
                                  #   random), or the dynamic share of its keypoints alone (lowest; blind to a
                                  #   mask that keeps textureless cells)
    seed: int = 0                 # seeds weights, data order and augmentation
    augment: AugmentConfig = field(default_factory=AugmentConfig)          # photometric augmentation
    consistency: ConsistencyConfig = field(default_factory=ConsistencyConfig)  # consistency labels

    def validate(self) -> "TrainConfig":
        from ldyno.errors import InputError
        self.model.validate()
        if self.window < 2:
            raise InputError(f"train.window must be >= 2, got {self.window}")
        if self.epochs < 1 or self.batch_size < 1 or self.window_stride < 1:
            raise InputError("train.epochs, batch_size and window_stride must be >= 1")
        gaps = self.consistency.label_gaps
        if not gaps or min(gaps) < 1 or len(set(gaps)) != len(gaps):
            raise InputError(f"train.consistency.label_gaps must be distinct integers >= 1, got {list(gaps)}")
        if self.consistency.inconsistent_cell_count < 0:
            raise InputError("train.consistency.inconsistent_cell_count must be >= 0")
        if not 0.0 < self.val_keep_ratio <= 1.0:
            raise InputError(f"train.val_keep_ratio must be in (0, 1], got {self.val_keep_ratio}")
        check_score_rule(self.val_smoothing, self.val_min_frames, self.val_neighbour_min,
                         ("train.val_smoothing", "train.val_min_frames", "train.val_neighbour_min"))
        if not 0.0 <= self.weight_average < 1.0:
            raise InputError(f"train.weight_average must be in [0, 1), got {self.weight_average}")
        if not 0.0 <= self.lr_min_ratio <= 1.0:
            raise InputError(f"train.lr_min_ratio must be in [0, 1], got {self.lr_min_ratio}")
        if not 0.0 <= self.augment.hflip <= 1.0:
            raise InputError(f"train.augment.hflip must be in [0, 1], got {self.augment.hflip}")
        if not 0.0 < self.val_fraction < 1.0:
            raise InputError(f"train.val_fraction must be in (0, 1), got {self.val_fraction}")
        return self
