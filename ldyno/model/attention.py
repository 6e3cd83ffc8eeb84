"""AttentionNet: self-attention over the M×N cells; one score per cell, softmax over *space*.

The reference release applies its softmax over a size-1 axis, which makes every score 1. Here the
logits of all M·N cells of a pair are normalised together (``softmax(dim=-1)`` over the flattened
grid), so scores sum to 1 over space and rank the cells; the scores then weight the cells' values
into one attention-pooled pair descriptor, so the pose loss can only use what attention keeps.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from ldyno.model.config import ModelConfig


def sinusoidal_position_encoding(m: int, n: int, dim: int) -> torch.Tensor:
    """2-D sine/cosine encoding: (M·N, dim); half the channels encode the row, half the column."""
    if dim % 4:
        raise ValueError(f"position encoding dim {dim} must be a multiple of 4")
    q = dim // 4
    freq = torch.exp(-math.log(100.0) * torch.arange(q, dtype=torch.float32) / q)   # (q,)
    rows = torch.arange(m, dtype=torch.float32)[:, None] * freq * (math.pi / max(m, 1))  # (M, q)
    cols = torch.arange(n, dtype=torch.float32)[:, None] * freq * (math.pi / max(n, 1))  # (N, q)
    er = torch.cat([rows.sin(), rows.cos()], 1)[:, None, :].expand(m, n, 2 * q)
    ec = torch.cat([cols.sin(), cols.cos()], 1)[None, :, :].expand(m, n, 2 * q)
    return torch.cat([er, ec], -1).reshape(m * n, dim)


class AttentionNet(nn.Module):
    def __init__(self, cfg: ModelConfig):
        super().__init__()
        c = cfg.feature_channels
        m, n = cfg.grid_shape
        self.register_buffer("pos", sinusoidal_position_encoding(m, n, c), persistent=False)
        self._grid = (m, n)
        self._pos_other: dict[tuple, torch.Tensor] = {}   # encodings of other grids (other aspect ratios)
        self.pos_proj = nn.Linear(c, c)
        layer = nn.TransformerEncoderLayer(c, cfg.attention_heads, cfg.attention_ff, dropout=0.0,
                                           batch_first=True, norm_first=True)
        self.encoder = nn.TransformerEncoder(layer, cfg.attention_layers, enable_nested_tensor=False)
        self.score = nn.Sequential(nn.LayerNorm(c), nn.Linear(c, 1))
        self.value = nn.Linear(c, cfg.descriptor_dim)

    def logits(self, feat: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Per-cell logits and attended tokens.

        feat: (B, C, M, N) pair feature map.
        returns: logits (B, M·N), tokens (B, M·N, C).
        """
        m, n = feat.shape[-2:]
        tokens = feat.flatten(2).transpose(1, 2)                  # (B, M·N, C)
        tokens = self.encoder(tokens + self.pos_proj(self._position(m, n)))   # real self-attention across cells
        return self.score(tokens).squeeze(-1), tokens

    def _position(self, m: int, n: int) -> torch.Tensor:
        """(M·N, C) position encoding of an M×N grid: the trained grid's buffer, or the same formula (rows and
        columns each spanning [0, π)) on another grid. Traced (``inference._traced``), ``m`` and ``n`` are
        0-dim tensors: taken as ints, the encoding is the eager one, a constant of the trace at its size."""
        m, n = int(m), int(n)
        if (m, n) == self._grid:
            return self.pos
        key = (m, n, self.pos.device)      # the device too: the module may have moved since
        if key not in self._pos_other:
            self._pos_other[key] = sinusoidal_position_encoding(m, n, self.pos.shape[1]).to(self.pos.device)
        return self._pos_other[key]

    def forward(self, feat: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Scores and attention-pooled descriptor.

        feat: (B, C, M, N).
        returns: scores (B, M, N) summing to 1 over (M, N); logits (B, M, N); descriptor (B, D).
        """
        b, _, m, n = feat.shape
        logits, tokens = self.logits(feat)
        scores = torch.softmax(logits, dim=-1)                    # normalised over the M·N cells
        desc = torch.einsum("bk,bkd->bd", scores, self.value(tokens))
        return scores.view(b, m, n), logits.view(b, m, n), desc
