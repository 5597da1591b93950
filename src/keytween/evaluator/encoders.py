"""The two encoders into one latent space: motion (linear, two stride-2 convolutions, a CLS Transformer)
and caption (linear, a CLS Transformer over frozen text-encoder tokens)."""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from keytween.evaluator.config import DOWNSAMPLE_STAGES, INPUT_CHANNELS, EvaluatorConfig


def sinusoids(length: int, width: int, device: torch.device) -> torch.Tensor:
    """Transformer sinusoidal positions (length, width): any length, nothing learned."""
    position = torch.arange(length, device=device, dtype=torch.float32)[:, None]
    frequency = torch.exp(torch.arange(0, width, 2, device=device, dtype=torch.float32) * (-math.log(1e4) / width))
    table = torch.zeros(length, width, device=device)
    table[:, 0::2] = torch.sin(position * frequency)
    table[:, 1::2] = torch.cos(position * frequency)
    return table


class ClsTransformer(nn.Module):
    """Tokens (batch, tokens, width) with mask (batch, tokens) True where real → the CLS output (batch, width)."""

    def __init__(self, width: int, layers: int, heads: int, ff_dim: int, dropout: float):
        super().__init__()
        self.cls = nn.Parameter(torch.randn(width) * 0.02)
        layer = nn.TransformerEncoderLayer(
            width, heads, ff_dim, dropout, activation="gelu", batch_first=True, norm_first=True
        )
        self.encoder = nn.TransformerEncoder(layer, layers, enable_nested_tensor=False)
        self.norm = nn.LayerNorm(width)

    def forward(self, tokens: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        batch, length, width = tokens.shape
        tokens = tokens + sinusoids(length, width, tokens.device)
        x = torch.cat([self.cls.expand(batch, 1, width), tokens], dim=1)
        real = torch.cat([torch.ones(batch, 1, dtype=torch.bool, device=mask.device), mask], dim=1)
        return self.norm(self.encoder(x, src_key_padding_mask=~real)[:, 0])


class MotionEncoder(nn.Module):
    """Normalised features (batch, rows, 259) with row_mask (batch, rows) → unit latents (batch, latent_dim)."""

    def __init__(self, config: EvaluatorConfig):
        super().__init__()
        width = config.width
        self.project = nn.Linear(INPUT_CHANNELS, width)
        self.downsample = nn.ModuleList(
            nn.Conv1d(width, width, 3, stride=2, padding=1) for _ in range(DOWNSAMPLE_STAGES)
        )
        self.body = ClsTransformer(width, config.motion_layers, config.heads, config.ff_dim, config.dropout)
        self.out = nn.Linear(width, config.latent_dim)

    def forward(self, features: torch.Tensor, row_mask: torch.Tensor) -> torch.Tensor:
        x, mask = self.project(features), row_mask
        for conv in self.downsample:
            # Zeroed padding reads as the convolution's own zero padding: batching changes nothing.
            x = x * mask[..., None]
            x = F.gelu(conv(x.transpose(1, 2))).transpose(1, 2)
            mask = mask[:, ::2]  # output j is real when its centre row 2j is
        return F.normalize(self.out(self.body(x, mask)), dim=-1)


class CaptionEncoder(nn.Module):
    """Frozen text-encoder tokens (batch, tokens, text_dim) with token_mask → unit latents (batch, latent_dim)."""

    def __init__(self, config: EvaluatorConfig):
        super().__init__()
        self.project = nn.Linear(config.text_dim, config.width)
        self.body = ClsTransformer(config.width, config.text_layers, config.heads, config.ff_dim, config.dropout)
        self.out = nn.Linear(config.width, config.latent_dim)

    def forward(self, tokens: torch.Tensor, token_mask: torch.Tensor) -> torch.Tensor:
        return F.normalize(self.out(self.body(self.project(tokens), token_mask)), dim=-1)
