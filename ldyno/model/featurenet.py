"""FeatureNet: a small CNN (trained from scratch) that turns a frame pair into a C×M×N cell feature map.

Design: a *siamese* encoder (the same weights for both images) brings each frame to stride 4; the two
maps are then fused by concatenating ``[f0, f1, f1 − f0]`` and one more stride-2 stage plus a 3×3
conv produce the pair map at stride 8. Sharing the encoder keeps the parameter count and the cost
low and makes the per-image features comparable, so the difference channel is an appearance-change
(motion) signal per location; fusing before the last stage lets each cell see the change across its
own block, which is what both the pose regression and a consistency judgement need.
"""

from __future__ import annotations

import torch
from torch import nn

from ldyno.model.config import ModelConfig


def _conv(cin: int, cout: int, stride: int) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, 3, stride=stride, padding=1, bias=False),
                         nn.BatchNorm2d(cout), nn.ReLU(inplace=True))


class FeatureNet(nn.Module):
    def __init__(self, cfg: ModelConfig):
        super().__init__()
        layers: list[nn.Module] = []
        cin = 1
        for c in cfg.encoder_channels:
            layers += [_conv(cin, c, 2), _conv(c, c, 1)] if c == cfg.encoder_channels[-1] else [_conv(cin, c, 2)]
            cin = c
        self.encoder = nn.Sequential(*layers)
        self.fuse = nn.Sequential(_conv(3 * cin, cfg.feature_channels, 2),
                                  _conv(cfg.feature_channels, cfg.feature_channels, 1))

    def forward(self, img0: torch.Tensor, img1: torch.Tensor) -> torch.Tensor:
        """Pair feature map.

        img0, img1: (B, 1, H, W) float in [0, 1] (frames k and k+1).
        returns: (B, C, M, N) with M = H / stride, N = W / stride.
        """
        b = img0.shape[0]
        f = self.encode(torch.cat([img0, img1], 0))          # (2B, c, H/4, W/4), shared weights
        return self.fuse_pair(f[:b], f[b:])

    def encode(self, img: torch.Tensor) -> torch.Tensor:
        """One image's half of the siamese encoder (a sequence encodes each frame once: it is the second image of
        one pair and the first of the next).

        img: (B, 1, H, W) float in [0, 1].
        returns: (B, c, H/4, W/4), c = the last encoder stage's channels.
        """
        return self.encoder(img - 0.5)

    def fuse_pair(self, f0: torch.Tensor, f1: torch.Tensor) -> torch.Tensor:
        """Pair feature map from two encoded images.

        f0, f1: (B, c, H/4, W/4) from :meth:`encode` (frames k and k+1).
        returns: (B, C, M, N).
        """
        return self.fuse(torch.cat([f0, f1, f1 - f0], 1))
