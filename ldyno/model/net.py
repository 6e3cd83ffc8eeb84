"""LdynoNet = FeatureNet + AttentionNet + PoseNet."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from ldyno.model.attention import AttentionNet
from ldyno.model.config import ModelConfig
from ldyno.model.featurenet import FeatureNet
from ldyno.model.posenet import PoseNet


@dataclass
class NetOutput:
    pose: torch.Tensor      # (B, P, 6) relative poses [t m, so3 log rad] of T_cam_k_cam_k+1
    scores: torch.Tensor    # (B, P, M, N) attention, sums to 1 over (M, N)
    logits: torch.Tensor    # (B, P, M, N) attention logits (pre-softmax)


class LdynoNet(nn.Module):
    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.cfg = cfg.validate()
        self.features = FeatureNet(cfg)
        self.attention = AttentionNet(cfg)
        self.pose = PoseNet(cfg)

    def pose_only_parameters(self) -> list[nn.Parameter]:
        """The parameters only the pose output depends on (the attention-pooled descriptor's projection and
        PoseNet): a loss on the attention logits alone gives them no gradient."""
        return [*self.attention.value.parameters(), *self.pose.parameters()]

    def attend(self, img0: torch.Tensor, img1: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Attention of single pairs.

        img0, img1: (B, 1, H, W) float in [0, 1], H×W = the config's input size.
        returns: scores (B, M, N), logits (B, M, N), descriptor (B, D).
        """
        return self.attention(self.features(img0, img1))

    def attend_encoded(self, f0: torch.Tensor, f1: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """:meth:`attend` of a pair whose images are already encoded (``self.features.encode``), so that a sequence
        encodes each frame once instead of twice; the same numbers to float rounding (``attend`` encodes both images
        as one batch).

        f0, f1: (B, c, H/4, W/4).
        returns: scores (B, M, N), logits (B, M, N), descriptor (B, D).
        """
        return self.attention(self.features.fuse_pair(f0, f1))

    def forward(self, frames: torch.Tensor) -> NetOutput:
        """Poses and attention for windows.

        frames: (B, W, H, W_img) float in [0, 1], W ≥ 2 frames per window, ``pair_gap`` frames apart.
        returns: NetOutput with P = W − 1 pairs per window.
        """
        b, w, h, wi = frames.shape
        p = w - 1
        img0 = frames[:, :-1].reshape(b * p, 1, h, wi)
        img1 = frames[:, 1:].reshape(b * p, 1, h, wi)
        scores, logits, desc = self.attend(img0, img1)
        m, n = scores.shape[-2:]
        pose = self.pose(desc.view(b, p, -1))
        return NetOutput(pose=pose, scores=scores.view(b, p, m, n), logits=logits.view(b, p, m, n))


def count_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())
