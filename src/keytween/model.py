"""The multi-level denoiser: a Conv1D U-Net over time predicting the clean motion x0.

Local guidance: e_k = MLP([K | m]) per frame, concatenated frame by frame with MLP(x_t) at the input,
so convolutions see each keyframe where it is. Global guidance: a Transformer encoder over the
constrained frames' e_k plus one learnable token (positional encoding of the frame index, padding
mask hiding frames without constraints); the token's output joins the text token features as the
keys/values of cross-attention in the U-Net blocks (motion features as queries). The timestep
embedding enters every residual block. Switches turn either pathway off for the ablation.

Interpolation (ModelConfig.interpolation): each keyed feature channel is also interpolated linearly
between its keyed frames (interpolate_keys); the local guidance sees that baseline on every frame it
covers, and the output adds a learned per-channel share of it, so with dense keys the network refines
the keys' interpolation instead of replacing it. Both start at zero, so a model fine-tuned with them
starts as the model it came from.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import torch
from torch import nn
from torch.nn import functional as F

from keytween.config import JsonConfig
from keytween.errors import InputError
from keytween.features import FEATURE_DIM
from keytween.limits import MAX_FRAMES
from keytween.settings import setting


@dataclass(frozen=True)
class ModelConfig(JsonConfig):
    """Architecture of the denoiser; saved beside every checkpoint."""

    KIND: ClassVar[str] = "model"

    feature_dim: int = setting(FEATURE_DIM, "motion features per frame (HumanML3D's)", low=1, high=4096)
    channels: int = setting(96, "U-Net width at full resolution", low=1, high=4096)
    channel_mults: tuple[int, ...] = setting(
        (1, 2, 2), "width of each level over channels; time is halved between levels", low=1, high=64, max_length=8
    )
    blocks_per_level: int = setting(1, "residual blocks per level", low=1, high=64)
    kernel_size: int = setting(5, "frames each convolution sees (odd)", low=1, high=63)
    keyframe_dim: int = setting(64, "D_k, the per-frame keyframe embedding", low=1, high=4096)
    text_dim: int = setting(384, "width of the text encoder's token features", low=1, high=4096)
    cond_dim: int = setting(128, "width of the global condition tokens (text tokens and keyframe token)", low=1,
                            high=4096)  # fmt: skip
    heads: int = setting(4, "attention heads (they divide cond_dim and each attending level's width)", low=1, high=64)
    keyframe_layers: int = setting(2, "Transformer layers over the keyframes", low=1, high=64)
    max_frames: int = setting(320, "longest motion the model makes", low=2, high=MAX_FRAMES, unit="frames")
    local_guidance: bool = setting(True, "frame-wise keyframe input (off: the ablation)")
    global_guidance: bool = setting(True, "keyframe Transformer token (off: the ablation)")
    attention_levels: tuple[int, ...] = setting((1, 2), "levels with cross-attention", low=0, high=63, max_length=64)
    # Condition on (and add a learned share of) the keys' per-channel linear interpolation: see the module.
    interpolation: bool = setting(False, "condition on the keys' interpolation and add a learned share of it")

    def __post_init__(self) -> None:
        super().__post_init__()
        if not self.channel_mults:
            raise InputError("the model needs at least one level (channel_mults)")
        if self.kernel_size % 2 == 0:
            raise InputError(f"the kernel size must be odd (it keeps the frames), got {self.kernel_size}")
        widths = [self.cond_dim] + [self.channels * self.channel_mults[level] for level in self.attention_levels
                                    if level < len(self.channel_mults)]  # fmt: skip
        if any(width % self.heads for width in widths):
            raise InputError(f"{self.heads} heads do not divide the attention widths {widths}")
        if self.interpolation and not self.local_guidance:
            raise InputError("interpolation needs local guidance (it enters the frame-wise keyframe input)")
        if any(level >= len(self.channel_mults) for level in self.attention_levels):
            raise InputError(f"attention levels {self.attention_levels} exceed the {len(self.channel_mults)} levels")
        object.__setattr__(self, "channel_mults", tuple(self.channel_mults))
        object.__setattr__(self, "attention_levels", tuple(self.attention_levels))

    @classmethod
    def of_size(cls, size: str, **changes) -> ModelConfig:
        """The config of a named size (MODEL_SIZES: tiny, small, default), with some settings changed (the
        ablation switches local_guidance / global_guidance, say)."""
        if size not in MODEL_SIZES:
            raise InputError(f"unknown model size '{size}'; choose one of {', '.join(MODEL_SIZES)}")
        return cls(**{**MODEL_SIZES[size], **changes})

    @property
    def length_multiple(self) -> int:
        """Sequence lengths must be multiples of this (the U-Net halves time between levels)."""
        return 2 ** (len(self.channel_mults) - 1)


def pad_length(frames: int, multiple: int) -> int:
    """frames rounded up to a multiple (the network's ModelConfig.length_multiple: sampling and training
    pad every sequence to one)."""
    return -(-frames // multiple) * multiple


# Named model sizes (keytween train --size): the settings that differ from ModelConfig's defaults. "tiny" is
# for tests (a few thousand parameters), "default" is what the shipped models have.
MODEL_SIZES: dict[str, dict] = {
    "tiny": {"channels": 16, "channel_mults": (1, 2), "keyframe_dim": 16, "cond_dim": 32, "heads": 2,
             "keyframe_layers": 1, "attention_levels": (1,)},
    "small": {"channels": 64, "channel_mults": (1, 2, 2), "keyframe_dim": 32, "cond_dim": 64, "heads": 4,
              "keyframe_layers": 1},
    "default": {},
}  # fmt: skip


def sinusoidal_embedding(positions: torch.Tensor, dim: int) -> torch.Tensor:
    """Sinusoidal features (..., dim) of integer or real positions (...)."""
    half = dim // 2
    frequencies = torch.exp(-math.log(10000.0) * torch.arange(half, device=positions.device) / half)
    angles = positions.float()[..., None] * frequencies
    return torch.cat([angles.sin(), angles.cos()], dim=-1)


def _mlp(in_dim: int, out_dim: int, hidden: int | None = None) -> nn.Sequential:
    hidden = hidden or out_dim
    return nn.Sequential(nn.Linear(in_dim, hidden), nn.SiLU(), nn.Linear(hidden, out_dim))


class FrameLayerNorm(nn.Module):
    """LayerNorm over the channels of each frame of (batch, channels, frames)."""

    def __init__(self, channels: int):
        super().__init__()
        self.norm = nn.LayerNorm(channels)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.norm(x.transpose(1, 2)).transpose(1, 2)


class ResBlock1d(nn.Module):
    """Two 1D convolutions with per-frame LayerNorm and SiLU; the timestep scales and shifts the middle."""

    def __init__(self, in_channels: int, out_channels: int, time_dim: int, kernel_size: int):
        super().__init__()
        self.norm1 = FrameLayerNorm(in_channels)
        self.conv1 = nn.Conv1d(in_channels, out_channels, kernel_size, padding=kernel_size // 2)
        self.time = nn.Linear(time_dim, 2 * out_channels)
        self.norm2 = FrameLayerNorm(out_channels)
        self.conv2 = nn.Conv1d(out_channels, out_channels, kernel_size, padding=kernel_size // 2)
        self.skip = nn.Conv1d(in_channels, out_channels, 1) if in_channels != out_channels else nn.Identity()

    def forward(self, x: torch.Tensor, time: torch.Tensor) -> torch.Tensor:
        """x (batch, channels, frames), time (batch, time_dim)."""
        h = self.conv1(F.silu(self.norm1(x)))
        scale, shift = self.time(F.silu(time)).unsqueeze(-1).chunk(2, dim=1)
        h = self.norm2(h) * (1 + scale) + shift
        h = self.conv2(F.silu(h))
        return h + self.skip(x)


class CrossAttention1d(nn.Module):
    """Motion frames (queries) attend to the global condition tokens (keys/values)."""

    def __init__(self, channels: int, cond_dim: int, heads: int):
        super().__init__()
        self.norm = FrameLayerNorm(channels)
        self.attention = nn.MultiheadAttention(channels, heads, kdim=cond_dim, vdim=cond_dim, batch_first=True)

    def forward(self, x: torch.Tensor, cond: torch.Tensor, cond_padding: torch.Tensor) -> torch.Tensor:
        """x (batch, channels, frames); cond (batch, tokens, cond_dim); cond_padding (batch, tokens) True = hidden."""
        query = self.norm(x).transpose(1, 2)
        return x + attend(self.attention, query, cond, cond_padding).transpose(1, 2)


def attend(attention: nn.MultiheadAttention, query: torch.Tensor, cond: torch.Tensor, padding: torch.Tensor):
    """attention(query, cond, cond, key_padding_mask=padding, need_weights=False)[0] for a batch-first module
    with its own key/value sizes: the operations of torch's forward for it, one by one (the same numbers),
    less its check of the mask's shape, whose first call imports sympy through torch.fx (half a second of
    every command's start). query (batch, frames, channels), cond (batch, tokens, cond_dim), padding
    (batch, tokens) True where hidden; returns (batch, frames, channels)."""
    query, key = query.transpose(1, 0), cond.transpose(1, 0)
    frames, batch, channels = query.shape
    tokens = key.shape[0]
    heads = attention.num_heads
    head_dim = channels // heads
    mask = torch.zeros_like(padding, dtype=query.dtype).masked_fill_(padding, float("-inf"))
    if attention._qkv_same_embed_dim:  # one packed weight: the query's rows, then key's and value's in one product
        weight_q, weight_kv = attention.in_proj_weight.split([channels, 2 * channels])
        bias_q, bias_kv = attention.in_proj_bias.split([channels, 2 * channels])
        q = F.linear(query, weight_q, bias_q)
        kv = F.linear(key, weight_kv, bias_kv).unflatten(-1, (2, channels)).unsqueeze(0).transpose(0, -2)
        kv = kv.squeeze(-2).contiguous()
        k, v = kv[0], kv[1]
    else:
        bias_q, bias_k, bias_v = attention.in_proj_bias.chunk(3)
        q = F.linear(query, attention.q_proj_weight, bias_q)
        k = F.linear(key, attention.k_proj_weight, bias_k)
        v = F.linear(key, attention.v_proj_weight, bias_v)
    q = q.view(frames, batch * heads, head_dim).transpose(0, 1)
    k = k.view(tokens, batch * heads, head_dim).transpose(0, 1)
    v = v.view(tokens, batch * heads, head_dim).transpose(0, 1)
    mask = mask.view(batch, 1, 1, tokens).expand(-1, heads, -1, -1).reshape(batch * heads, 1, tokens)
    mask = mask.unsqueeze(0) if mask.size(0) == 1 else mask.view(batch, heads, -1, tokens)
    out = F.scaled_dot_product_attention(
        q.view(batch, heads, frames, head_dim),
        k.view(batch, heads, tokens, head_dim),
        v.view(batch, heads, tokens, head_dim),
        mask,
        attention.dropout if attention.training else 0.0,
        False,
    )
    out = out.permute(2, 0, 1, 3).reshape(batch * frames, channels)
    out = F.linear(out, attention.out_proj.weight, attention.out_proj.bias)
    return out.view(frames, batch, out.size(1)).transpose(1, 0)


class KeyframeEncoder(nn.Module):
    """A Transformer over the constrained frames' embeddings and one learnable token; returns the token."""

    def __init__(self, config: ModelConfig):
        super().__init__()
        self.input = nn.Linear(config.keyframe_dim, config.cond_dim)
        self.token = nn.Parameter(torch.randn(1, 1, config.cond_dim) * 0.02)
        layer = nn.TransformerEncoderLayer(
            config.cond_dim, config.heads, dim_feedforward=2 * config.cond_dim, dropout=0.0, batch_first=True
        )
        self.encoder = nn.TransformerEncoder(layer, config.keyframe_layers, enable_nested_tensor=False)
        self.cond_dim = config.cond_dim

    def forward(self, keyframe_embedding: torch.Tensor, constrained: torch.Tensor) -> torch.Tensor:
        """keyframe_embedding (batch, frames, keyframe_dim), constrained (batch, frames) bool → (batch, cond_dim)."""
        # Only the constrained frames enter the Transformer: the padding mask hides the others from
        # attention, so leaving them out changes nothing but the work (a few keyframes instead of every
        # frame). Each row's constrained frames come first, in frame order; rows with fewer are padded.
        count = int(constrained.sum(1).max())
        frames = torch.argsort((~constrained).to(torch.uint8), dim=1, stable=True)[:, :count]
        kept = torch.gather(constrained, 1, frames)
        embedding = torch.gather(keyframe_embedding, 1, frames[..., None].expand(-1, -1, keyframe_embedding.shape[-1]))
        tokens = self.input(embedding) + sinusoidal_embedding(frames, self.cond_dim)
        tokens = torch.cat([self.token.expand(len(tokens), -1, -1), tokens], dim=1)
        hidden = torch.cat([torch.zeros_like(constrained[:, :1]), ~kept], dim=1)
        return self.encoder(tokens, src_key_padding_mask=hidden)[:, 0]


def interpolate_keys(keyframes: torch.Tensor, keyframe_mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Each channel's keyed values linearly interpolated between its keyed frames.

    keyframes, keyframe_mask (batch, frames, features) → (values, covered), both (batch, frames, features):
    covered is 1 from a channel's first keyed frame to its last (values are the keys there, the straight
    line between them elsewhere) and 0 before the first and after the last, where values are 0.
    """
    frames = keyframes.shape[1]
    index = torch.arange(frames, device=keyframes.device).view(1, frames, 1).expand_as(keyframes)
    keyed = keyframe_mask > 0
    before = torch.where(keyed, index, -1).cummax(dim=1).values
    after = torch.where(keyed, index, frames).flip(1).cummin(dim=1).values.flip(1)
    covered = (before >= 0) & (after < frames)
    start, end = before.clamp(0, frames - 1), after.clamp(0, frames - 1)
    low, high = keyframes.gather(1, start), keyframes.gather(1, end)
    weight = (index - start) / (end - start).clamp_min(1)
    values = torch.where(covered, low + (high - low) * weight.to(keyframes.dtype), 0.0)
    return values, covered.to(keyframes.dtype)


@dataclass
class Conditions:
    """What the denoiser is told, already on the model's device.

    keyframes (batch, frames, features): normalized target values, 0 where unconstrained;
    keyframe_mask (batch, frames, features) in {0, 1}; text_tokens (batch, tokens, text_dim);
    text_mask (batch, tokens) True for real tokens; frame_mask (batch, frames) True for real frames;
    drop_text (batch,) True to use the null text (classifier-free guidance and its training).
    keyed (batch, frames), optional: True where any entry of keyframe_mask is set; computed from it when
    None (a sampler whose mask is fixed for a whole run computes it once).
    """

    keyframes: torch.Tensor
    keyframe_mask: torch.Tensor
    text_tokens: torch.Tensor
    text_mask: torch.Tensor
    frame_mask: torch.Tensor
    drop_text: torch.Tensor
    keyed: torch.Tensor | None = None

    def keyed_frames(self) -> torch.Tensor:
        """(batch, frames) True where the frame has any constrained entry."""
        return (self.keyframe_mask > 0).any(-1) if self.keyed is None else self.keyed


@dataclass
class ConditionEncoding:
    """The network's encoding of Conditions: keyframe_embedding (batch, frames, keyframe_dim), None without
    local guidance; tokens (batch, tokens, cond_dim), the cross-attention keys/values; padding (batch,
    tokens) True = hidden; frame_mask (batch, frames) True for real frames; text: the text part of tokens
    and padding (null token and caption tokens), which encode() may reuse while only keyframe targets
    change; baseline (batch, frames, features), with ModelConfig.interpolation: the keys' interpolation
    (0 where it does not reach), a share of which the output adds."""

    keyframe_embedding: torch.Tensor | None
    tokens: torch.Tensor
    padding: torch.Tensor
    frame_mask: torch.Tensor
    text: tuple[torch.Tensor, torch.Tensor] | None = None
    baseline: torch.Tensor | None = None

    def rows(self, rows: slice) -> ConditionEncoding:
        """The encoding of some batch rows."""
        embedding = None if self.keyframe_embedding is None else self.keyframe_embedding[rows]
        text = None if self.text is None else (self.text[0][rows], self.text[1][rows])
        baseline = None if self.baseline is None else self.baseline[rows]
        return ConditionEncoding(
            embedding, self.tokens[rows], self.padding[rows], self.frame_mask[rows], text, baseline
        )


class MotionUNet(nn.Module):
    """x̂0 = p(x_t, t, text, keyframes) over (batch, frames, features)."""

    def __init__(self, config: ModelConfig = ModelConfig()):
        super().__init__()
        self.config = config
        c = config.channels
        time_dim = 4 * c
        self.time_embedding = _mlp(c, time_dim)
        self.input_mlp = _mlp(config.feature_dim, c)
        uses_keyframes = config.local_guidance or config.global_guidance
        self.keyframe_mlp = _mlp(2 * config.feature_dim, config.keyframe_dim) if uses_keyframes else None
        self.keyframe_encoder = KeyframeEncoder(config) if config.global_guidance else None
        self.interpolation_mlp = None
        if config.interpolation:
            self.interpolation_mlp = _mlp(2 * config.feature_dim, config.keyframe_dim)
            self.interpolation_gate = nn.Parameter(torch.zeros(config.feature_dim))
            nn.init.zeros_(self.interpolation_mlp[-1].weight)
            nn.init.zeros_(self.interpolation_mlp[-1].bias)
        self.text_projection = nn.Linear(config.text_dim, config.cond_dim)
        self.null_text = nn.Parameter(torch.randn(1, 1, config.cond_dim) * 0.02)
        in_channels = c + (config.keyframe_dim if config.local_guidance else 0)
        self.stem = nn.Conv1d(in_channels, c, config.kernel_size, padding=config.kernel_size // 2)

        widths = [c * m for m in config.channel_mults]
        self.down = nn.ModuleList()
        self.downsample = nn.ModuleList()
        skips = []
        current = c
        for level, width in enumerate(widths):
            blocks = nn.ModuleList()
            for _ in range(config.blocks_per_level):
                blocks.append(self._stage(current, width, level, time_dim))
                current = width
            self.down.append(blocks)
            skips.append(current)
            last = level == len(widths) - 1
            self.downsample.append(nn.Identity() if last else nn.Conv1d(current, current, 3, stride=2, padding=1))
        self.middle = self._stage(current, current, len(widths) - 1, time_dim)
        self.up = nn.ModuleList()
        self.upsample = nn.ModuleList()
        for level in reversed(range(len(widths))):
            width = widths[level]
            blocks = nn.ModuleList()
            for i in range(config.blocks_per_level):
                blocks.append(self._stage(current + (skips[level] if i == 0 else 0), width, level, time_dim))
                current = width
            self.up.append(blocks)
            self.upsample.append(nn.Identity() if level == 0 else nn.Conv1d(current, current, 3, padding=1))
        self.out = nn.Conv1d(current, config.feature_dim, config.kernel_size, padding=config.kernel_size // 2)

    def _stage(self, in_channels: int, out_channels: int, level: int, time_dim: int) -> nn.ModuleDict:
        stage = nn.ModuleDict({"res": ResBlock1d(in_channels, out_channels, time_dim, self.config.kernel_size)})
        if level in self.config.attention_levels:
            stage["attn"] = CrossAttention1d(out_channels, self.config.cond_dim, self.config.heads)
        return stage

    @staticmethod
    def _run(stage: nn.ModuleDict, h, time, cond, cond_padding):
        h = stage["res"](h, time)
        if "attn" in stage:
            h = stage["attn"](h, cond, cond_padding)
        return h

    def encode_text(self, conditions: Conditions) -> tuple[torch.Tensor, torch.Tensor]:
        """The caption's part of the global condition: tokens (batch, 1 + text tokens, cond_dim), the null
        token first, and their padding (True = hidden)."""
        text = self.text_projection(conditions.text_tokens)
        drop = conditions.drop_text[:, None]
        null = self.null_text.expand(len(text), 1, -1)
        # Null text: a learned token alone (real tokens hidden), so dropping never leaks caption length.
        return torch.cat([null, text], dim=1), torch.cat([~drop, ~conditions.text_mask | drop], dim=1)

    def embed_keyframes(self, conditions: Conditions, keyed: torch.Tensor) -> torch.Tensor:
        """e_k = MLP([K | m]) (batch, frames, keyframe_dim). A frame without constraints has the input 0,
        so its embedding is MLP(0) for every such frame: the MLP runs on the keyed frames only."""
        feature_dim = conditions.keyframes.shape[-1]
        empty = self.keyframe_mlp(conditions.keyframes.new_zeros(1, 2 * feature_dim))
        embedding = empty.expand(*keyed.shape, -1).clone()
        rows = keyed.nonzero(as_tuple=True)
        if len(rows[0]):
            mask = conditions.keyframe_mask[rows]
            embedding[rows] = self.keyframe_mlp(torch.cat([conditions.keyframes[rows] * mask, mask], -1))
        return embedding

    def encode(
        self, conditions: Conditions, text: tuple[torch.Tensor, torch.Tensor] | None = None
    ) -> ConditionEncoding:
        """What the network takes from the conditions; it does not depend on x_t or t, so a sampler may
        reuse it at every step where the conditions are unchanged. `text`: an earlier encoding's .text for
        the same captions and drop flags, reused (a sampler re-encodes only when keyframe targets change)."""
        text = self.encode_text(conditions) if text is None else text
        keyframe_embedding = baseline = None
        tokens, padding = [text[0]], [text[1]]
        if self.keyframe_mlp is not None:
            keyed = conditions.keyed_frames()
            keyframe_embedding = self.embed_keyframes(conditions, keyed)
            if self.keyframe_encoder is not None:
                constrained = keyed & conditions.frame_mask
                tokens.append(self.keyframe_encoder(keyframe_embedding, constrained)[:, None])
                padding.append(torch.zeros_like(text[1][:, :1]))
        if self.interpolation_mlp is not None:
            mask = conditions.keyframe_mask * conditions.frame_mask[..., None]
            baseline, covered = interpolate_keys(conditions.keyframes * mask, mask)
            keyframe_embedding = keyframe_embedding + self.interpolation_mlp(torch.cat([baseline, covered], -1))
        return ConditionEncoding(
            keyframe_embedding if self.config.local_guidance else None,
            torch.cat(tokens, dim=1),
            torch.cat(padding, dim=1),
            conditions.frame_mask,
            text,
            baseline,
        )

    def forward(self, noisy: torch.Tensor, timesteps: torch.Tensor, conditions: Conditions) -> torch.Tensor:
        """noisy (batch, frames, features), timesteps (batch,) → predicted clean motion, same shape."""
        return self.denoise(noisy, timesteps, self.encode(conditions))

    def denoise(self, noisy: torch.Tensor, timesteps: torch.Tensor, encoding: ConditionEncoding) -> torch.Tensor:
        """forward() with the conditions already encoded: noisy (batch, frames, features), timesteps (batch,)."""
        batch, frames, _ = noisy.shape
        if frames % self.config.length_multiple:
            raise InputError(f"{frames} frames is not a multiple of {self.config.length_multiple}; pad first")
        if frames > self.config.max_frames:
            raise InputError(f"{frames} frames exceeds this model's maximum of {self.config.max_frames}")
        time = self.time_embedding(sinusoidal_embedding(timesteps, self.config.channels))
        cond, cond_padding = encoding.tokens, encoding.padding
        h = self.input_mlp(noisy)
        if encoding.keyframe_embedding is not None:
            h = torch.cat([h, encoding.keyframe_embedding], dim=-1)
        h = self.stem((h * encoding.frame_mask[..., None]).transpose(1, 2))
        skips = []
        for blocks, down in zip(self.down, self.downsample, strict=True):
            for stage in blocks:
                h = self._run(stage, h, time, cond, cond_padding)
            skips.append(h)
            h = down(h)
        h = self._run(self.middle, h, time, cond, cond_padding)
        for blocks, up in zip(self.up, self.upsample, strict=True):
            h = torch.cat([h, skips.pop()], dim=1)
            for stage in blocks:
                h = self._run(stage, h, time, cond, cond_padding)
            if not isinstance(up, nn.Identity):
                h = up(F.interpolate(h, scale_factor=2.0, mode="nearest"))
        out = self.out(F.silu(h)).transpose(1, 2)
        if encoding.baseline is not None:
            out = out + self.interpolation_gate * encoding.baseline
        return out

    def num_parameters(self) -> int:
        """Number of trainable parameters."""
        return sum(p.numel() for p in self.parameters() if p.requires_grad)
