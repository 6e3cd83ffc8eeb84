"""The network's configuration: :class:`ModelConfig` (frozen; stored in every checkpoint)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

from ldyno.config import merge, to_dict


MAX_ASPECT_MISMATCH = 0.1   # relative difference of width/height ratios up to which a frame is simply resized to
                            #   the model input; beyond it the input takes the frame's aspect ratio (input_size_for)


@dataclass(frozen=True)
class ModelConfig:
    """Shape and size of LdynoNet (FeatureNet → AttentionNet → PoseNet). Defaults: the shipped checkpoint's shape,
    ≈0.3 M parameters."""

    input_width: int = 384        # frames are resized to this width before the network (752 → 384, ≈2×), the
                                  #   shipped checkpoint's (the former default, 192×120 with stride 8 and two
                                  #   encoder stages, costs about the same)
    input_height: int = 240       # ... and this height (480 → 240); must be a multiple of `stride`
    pair_gap: int = 1             # frames between the two images of a pair: the net sees frame k−pair_gap with frame
                                  #   k (at 20 Hz a gap of 1 is 50 ms of motion)
    stride: int = 16              # FeatureNet output stride: one cell = stride×stride input pixels
                                  #   (2 ** (len(encoder_channels) + 1): 15×24 cells at 384×240)
    encoder_channels: tuple[int, ...] = (8, 16, 32)  # siamese (shared) per-image conv stages, each stride 2
    feature_channels: int = 64    # C of the fused pair feature map C×M×N
    attention_layers: int = 1     # self-attention (transformer encoder) layers over the M×N cells
    attention_heads: int = 4      # heads per attention layer
    attention_ff: int = 128       # hidden width of each attention layer's feed-forward block
    descriptor_dim: int = 128     # size of the attention-pooled descriptor of a pair
    lstm_hidden: int = 128        # PoseNet LSTM hidden size
    lstm_layers: int = 1          # PoseNet LSTM layers
    t_scale_m: float = 0.05       # PoseNet translation output unit (m): outputs are O(1) in these units
    r_scale_rad: float = 0.02     # PoseNet rotation output unit (rad)

    @property
    def grid_shape(self) -> tuple[int, int]:
        """(M, N) = (rows, cols) of the cell grid."""
        return self.input_height // self.stride, self.input_width // self.stride

    def input_size_for(self, frame_hw: tuple[int, int]) -> tuple[int, int]:
        """(width, height) the network runs at on frames of ``frame_hw`` (H, W): the configured input when the
        frame's aspect ratio is within ``MAX_ASPECT_MISMATCH`` of it (a plain resize), else an input of about the
        same area (the same cost, about as many cells) with the frame's aspect ratio, each side a multiple of
        ``stride`` (a 1241×376 KITTI frame: 544×160, 10×34 cells; a 512×512 TUM-VI frame: 304×304)."""
        h, w = (int(v) for v in frame_hw)
        want, got = self.input_width / self.input_height, w / h
        if abs(got / want - 1.0) <= MAX_ASPECT_MISMATCH:
            return self.input_width, self.input_height
        area, s = self.input_width * self.input_height, self.stride
        return (max(s, round((area * got) ** 0.5 / s) * s), max(s, round((area / got) ** 0.5 / s) * s))

    def grid_for(self, frame_hw: tuple[int, int]) -> tuple[int, int]:
        """(M, N) of the score grid on frames of ``frame_hw`` (:meth:`input_size_for`)."""
        w, h = self.input_size_for(frame_hw)
        return h // self.stride, w // self.stride

    def validate(self) -> "ModelConfig":
        from ldyno.errors import InputError
        if self.pair_gap < 1:
            raise InputError(f"model.pair_gap must be >= 1, got {self.pair_gap}")
        n_stages = len(self.encoder_channels) + 1
        if self.stride != 2 ** n_stages:
            raise InputError(f"model.stride {self.stride} must be 2**(len(encoder_channels)+1) = {2 ** n_stages}")
        if self.input_width % self.stride or self.input_height % self.stride:
            raise InputError(f"model input {self.input_width}x{self.input_height} is not a multiple of "
                             f"stride {self.stride}")
        if self.feature_channels % self.attention_heads:
            raise InputError(f"model.feature_channels {self.feature_channels} is not divisible by "
                             f"attention_heads {self.attention_heads}")
        return self


def check_score_rule(smoothing: float, min_frames: int, neighbour_min: float, keys: tuple[str, str, str],
                     source=None) -> None:
    """The one range check of the attention scores' filter (:class:`ldyno.model.inference.ScoreFilter`), wherever
    it is configured (``run``'s ``attention_*``, ``train``'s ``val_*``): an EMA weight in [0, 1), a minimum over an
    integer ≥ 1 frames and a neighbourhood weight in [0, 1]. ``keys`` name the three settings in the error."""
    from ldyno.errors import InputError
    if isinstance(smoothing, bool) or not isinstance(smoothing, (int, float)) or not 0.0 <= smoothing < 1.0:
        raise InputError(f"{keys[0]} must be in [0, 1), got {smoothing!r}", source)
    if isinstance(min_frames, bool) or not isinstance(min_frames, int) or min_frames < 1:
        raise InputError(f"{keys[1]} must be an integer >= 1, got {min_frames!r}", source)
    if (isinstance(neighbour_min, bool) or not isinstance(neighbour_min, (int, float))
            or not 0.0 <= neighbour_min <= 1.0):
        raise InputError(f"{keys[2]} must be in [0, 1], got {neighbour_min!r}", source)


def model_config_from_dict(d: Mapping[str, Any], source: str = "checkpoint") -> ModelConfig:
    return merge(ModelConfig(), d, source=source).validate()


def config_differences(a: Any, b: Any, prefix: str = "") -> list[str]:
    """Dotted names of the keys whose values differ between two configs (dataclasses or dicts)."""
    da = a if isinstance(a, dict) else to_dict(a)
    db = b if isinstance(b, dict) else to_dict(b)
    out: list[str] = []
    for key in sorted(set(da) | set(db)):
        va, vb = da.get(key), db.get(key)
        if isinstance(va, dict) and isinstance(vb, dict):
            out += config_differences(va, vb, f"{prefix}{key}.")
        elif va != vb:
            out.append(f"{prefix}{key} ({va!r} vs {vb!r})")
    return out
