"""ψθ: the keypoint network learned with REINFORCE (paper appendix C, "Model Details").

RGB 128×128 → VGG-style convs (64, 128, 256, 512 channels; 3×3, padding 1, ReLU, 2×2 max-pool
after each) → a 1×1 conv down to 32 channels at 8×8 (the paper's 2×2 kernel with padding 2
would not keep the 8×8 map it reports) → two U-Net up-blocks (16, then 4 channels, each doubling the
resolution and concatenating the matching encoder features) → 1×1 conv to one logit map per
keypoint → softmax over the 32×32 grid. Each output cell is a 4×4-pixel *superpixel* of the
input; its 3D target is the mean of the back-projected depth points inside it
(``superpixel_points``).

``decoder_norm`` (default): each of the up-blocks' 3×3 convs is followed by a per-channel
GroupNorm (one group per channel) before its ReLU, as U-Net blocks commonly are. Without it (the
appendix's layers as listed) the 4-channel block feeding the head dies under REINFORCE with Adam
at the paper's 1e-3: within five updates its ReLUs went dark on the handle's cells (17 % → 0 % of
units active), the logits over the handle became one constant and the gradient fell from 5e-2
to 1e-8, so the choice stayed uniform for good (``baselines/probe_keypoint_decoder.py``,
``docs/experiments.md``). Normalised, the block stays about half active.
"""

from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F

GRID = 32  #: output cells per side
CELL = 4  #: input pixels per cell side (128 / 32)


def _conv(c_in: int, c_out: int, norm: bool = False) -> nn.Sequential:
    """3×3 conv (padding 1), optionally a per-channel GroupNorm, ReLU."""
    layers = [nn.Conv2d(c_in, c_out, 3, padding=1)] + ([nn.GroupNorm(c_out, c_out)] if norm else []) + [nn.ReLU(inplace=True)]
    return nn.Sequential(*layers)


class UpBlock(nn.Module):
    """Upsample ×2, concatenate the skip features, two 3×3 convs (``norm``: each normalised)."""

    def __init__(self, c_in: int, c_skip: int, c_out: int, norm: bool = False):
        super().__init__()
        self.up = nn.ConvTranspose2d(c_in, c_out, 2, stride=2)
        self.convs = nn.Sequential(_conv(c_out + c_skip, c_out, norm), _conv(c_out, c_out, norm))

    def forward(self, x: torch.Tensor, skip: torch.Tensor) -> torch.Tensor:
        return self.convs(torch.cat([self.up(x), skip], dim=1))


class KeypointNet(nn.Module):
    """Image (B, 3, 128, 128) in [0, 1] → logits (B, num_keypoints, 32, 32)."""

    def __init__(self, num_keypoints: int = 1, decoder_norm: bool = True):
        super().__init__()
        if num_keypoints < 1:
            raise ValueError(f"num_keypoints={num_keypoints} must be >= 1")
        self.num_keypoints = num_keypoints
        self.decoder_norm = bool(decoder_norm)
        self.enc = nn.ModuleList([_conv(3, 64), _conv(64, 128), _conv(128, 256), _conv(256, 512)])
        self.bottleneck = nn.Sequential(nn.Conv2d(512, 32, 1), nn.ReLU(inplace=True))
        self.up1 = UpBlock(32, 256, 16, self.decoder_norm)  # 8 → 16, skip from the 256-channel 16×16 level
        self.up2 = UpBlock(16, 128, 4, self.decoder_norm)  # 16 → 32, skip from the 128-channel 32×32 level
        self.head = nn.Conv2d(4, num_keypoints, 1)

    @staticmethod
    def has_decoder_norm(state_dict: dict) -> bool:
        """Whether a state dict is of a ψθ with ``decoder_norm`` (its up-blocks hold GroupNorm
        parameters; a checkpoint from before the option has none)."""
        return any(k.startswith(("up1.convs.", "up2.convs.")) and k.endswith(".1.weight") for k in state_dict)

    @classmethod
    def from_state_dict(cls, state_dict: dict) -> "KeypointNet":
        """A ψθ of the state dict's shape (keypoints from the head, ``decoder_norm`` from its
        parameters) with its weights loaded."""
        if "head.weight" not in state_dict:
            raise ValueError(f"not a KeypointNet state dict (no head.weight; keys {sorted(state_dict)[:4]}...)")
        net = cls(num_keypoints=int(state_dict["head.weight"].shape[0]), decoder_norm=cls.has_decoder_norm(state_dict))
        net.load_state_dict(state_dict)
        return net

    def forward(self, rgb: torch.Tensor) -> torch.Tensor:
        if rgb.ndim != 4 or rgb.shape[1:] != (3, 128, 128):
            raise ValueError(f"KeypointNet expects images of shape (B, 3, 128, 128), got {tuple(rgb.shape)}")
        feats = []
        x = rgb
        for conv in self.enc:
            x = F.max_pool2d(conv(x), 2)
            feats.append(x)  # 64×64, 32×32, 16×16, 8×8
        x = self.bottleneck(x)
        x = self.up1(x, feats[2])
        x = self.up2(x, feats[1])
        return self.head(x)

    @staticmethod
    def distribution(logits: torch.Tensor) -> torch.distributions.Categorical:
        """Categorical over the 32×32 cells, one per (image, keypoint)."""
        return torch.distributions.Categorical(logits=logits.flatten(2))


def superpixel_points(points: torch.Tensor, valid: torch.Tensor, cells: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Mean 3D point of each chosen superpixel.

    ``points`` (B, 128, 128, 3): back-projected pixels, world frame, m; ``valid`` (B, 128, 128)
    bool: pixels that count (object pixels with depth); ``cells`` (B, K) long, flat cell indices
    in [0, 1024). Returns (targets (B, K, 3), ok (B, K) bool); a cell with no valid pixel gives
    ok=False and the mean of the image's valid points instead (never NaN).
    """
    b, h, w, _ = points.shape
    if (h, w) != (GRID * CELL, GRID * CELL):
        raise ValueError(f"points must be {GRID * CELL}×{GRID * CELL}, got {h}×{w}")
    if cells.min() < 0 or cells.max() >= GRID * GRID:
        raise ValueError(f"cell indices must be in [0, {GRID * GRID}), got [{int(cells.min())}, {int(cells.max())}]")
    tiles = points.reshape(b, GRID, CELL, GRID, CELL, 3).permute(0, 1, 3, 2, 4, 5).reshape(b, GRID * GRID, CELL * CELL, 3)
    vmask = valid.reshape(b, GRID, CELL, GRID, CELL).permute(0, 1, 3, 2, 4).reshape(b, GRID * GRID, CELL * CELL).float()
    idx = cells[:, :, None, None].expand(-1, -1, CELL * CELL, 3)
    chosen = torch.gather(tiles, 1, idx)  # (B, K, 16, 3)
    m = torch.gather(vmask, 1, cells[:, :, None].expand(-1, -1, CELL * CELL))  # (B, K, 16)
    count = m.sum(-1)
    ok = count > 0
    mean = (chosen * m[..., None]).sum(2) / count.clamp(min=1)[..., None]
    vflat = valid.reshape(b, -1, 1).float()
    fallback = (points.reshape(b, -1, 3) * vflat).sum(1) / vflat.sum(1).clamp(min=1)
    return torch.where(ok[..., None], mean, fallback[:, None, :]), ok
