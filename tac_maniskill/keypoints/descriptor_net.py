"""Fully convolutional dense-descriptor network (Dense Object Nets, plain torch) and its
checkpoint format.

``DescriptorNet``: RGB (B, 3, H, W) uint8 or float in [0, 1] -> descriptors (B, D, H, W). A small
U-Net: four encoder stages (full, 1/2, 1/4, 1/8 resolution, ``width`` x 1, 2, 4, 8 channels,
two 3x3 convs each, the first strided), two dilated 3x3 convs at 1/8 (receptive field ~110 px,
most of a 128x128 image), and three decoder stages (bilinear upsampling, 1x1 lateral
projection of the skip, summed, one 3x3 conv), then a 1x1 conv to D channels. GroupNorm +
ReLU. Input side and descriptor dimension are free (H, W multiples of 8). With the defaults
(``width=16``, D=3) it has ~0.4 M parameters (~1.6 MB) and costs ~0.35 GMAC per 128x128 image.

Checkpoints (``save_checkpoint`` / ``load_checkpoint``) are a dict with ``format``
(``CHECKPOINT_FORMAT``), ``family``, ``config`` (the constructor arguments), ``state_dict`` and
free-form ``info`` (training provenance); loading checks the format, the family and the shapes
and raises ``DescriptorCheckpointError`` on any mismatch rather than loading a wrong model.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch
from torch import nn
import torch.nn.functional as F

if TYPE_CHECKING:  # numpy is imported where it is used
    import numpy as np

__all__ = [
    "CHECKPOINT_FORMAT",
    "DescriptorCheckpointError",
    "DescriptorNet",
    "save_checkpoint",
    "load_checkpoint",
]

CHECKPOINT_FORMAT = "tac_maniskill.dense_descriptors.v1"
RGB_MEAN = (0.5, 0.5, 0.5)
RGB_STD = (0.25, 0.25, 0.25)


class DescriptorCheckpointError(ValueError):
    """A descriptor checkpoint that does not fit what is asked of it (family, shape, format)."""


def _conv(cin: int, cout: int, stride: int = 1, dilation: int = 1, groups: int = 4) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(cin, cout, 3, stride=stride, padding=dilation, dilation=dilation, bias=False),
        nn.GroupNorm(min(groups, cout), cout),
        nn.ReLU(inplace=True),
    )


class DescriptorNet(nn.Module):
    def __init__(self, descriptor_dim: int = 3, width: int = 16, normalize: bool = False):
        """``descriptor_dim``: D (the reference implementation uses 3); ``width``: channels of the
        first stage; ``normalize``: L2-normalise each pixel's descriptor (off in the reference)."""
        super().__init__()
        if descriptor_dim < 1 or width < 4:
            raise ValueError(f"descriptor_dim must be >= 1 and width >= 4, got {descriptor_dim}, {width}")
        self.config = {"descriptor_dim": int(descriptor_dim), "width": int(width), "normalize": bool(normalize)}
        c = width
        self.enc1 = nn.Sequential(_conv(3, c), _conv(c, c))
        self.enc2 = nn.Sequential(_conv(c, 2 * c, 2), _conv(2 * c, 2 * c))
        self.enc3 = nn.Sequential(_conv(2 * c, 4 * c, 2), _conv(4 * c, 4 * c))
        self.enc4 = nn.Sequential(_conv(4 * c, 8 * c, 2), _conv(8 * c, 8 * c), _conv(8 * c, 8 * c, dilation=2), _conv(8 * c, 8 * c, dilation=4))
        self.lat3, self.top3, self.dec3 = nn.Conv2d(4 * c, 4 * c, 1), nn.Conv2d(8 * c, 4 * c, 1), _conv(4 * c, 4 * c)
        self.lat2, self.top2, self.dec2 = nn.Conv2d(2 * c, 2 * c, 1), nn.Conv2d(4 * c, 2 * c, 1), _conv(2 * c, 2 * c)
        self.lat1, self.top1, self.dec1 = nn.Conv2d(c, c, 1), nn.Conv2d(2 * c, c, 1), _conv(c, c)
        self.head = nn.Conv2d(c, descriptor_dim, 1)
        self.register_buffer("mean", torch.tensor(RGB_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(RGB_STD).view(1, 3, 1, 1), persistent=False)

    @property
    def descriptor_dim(self) -> int:
        return self.config["descriptor_dim"]

    def preprocess(self, rgb: torch.Tensor) -> torch.Tensor:
        """(B, H, W, 3) or (B, 3, H, W), uint8 or float in [0, 1] -> normalised (B, 3, H, W)."""
        if rgb.dim() == 3:
            rgb = rgb[None]
        if rgb.shape[-1] == 3 and rgb.shape[1] != 3:
            rgb = rgb.permute(0, 3, 1, 2)
        if rgb.shape[1] != 3:
            raise ValueError(f"expected RGB images (B, H, W, 3) or (B, 3, H, W), got {tuple(rgb.shape)}")
        x = rgb.float() / 255.0 if not rgb.is_floating_point() else rgb.float()
        return (x - self.mean) / self.std

    def forward(self, rgb: torch.Tensor) -> torch.Tensor:
        x = self.preprocess(rgb)
        h, w = x.shape[-2:]
        if h % 8 or w % 8:
            raise ValueError(f"image side must be a multiple of 8, got {h}x{w}")
        e1 = self.enc1(x)
        e2 = self.enc2(e1)
        e3 = self.enc3(e2)
        e4 = self.enc4(e3)
        d3 = self.dec3(self.lat3(e3) + F.interpolate(self.top3(e4), size=e3.shape[-2:], mode="bilinear", align_corners=False))
        d2 = self.dec2(self.lat2(e2) + F.interpolate(self.top2(d3), size=e2.shape[-2:], mode="bilinear", align_corners=False))
        d1 = self.dec1(self.lat1(e1) + F.interpolate(self.top1(d2), size=e1.shape[-2:], mode="bilinear", align_corners=False))
        out = self.head(d1)
        if self.config["normalize"]:
            out = F.normalize(out, dim=1)
        return out


def save_checkpoint(path: Path, net: DescriptorNet, family: str, info: dict[str, Any] | None = None, half: bool = False) -> None:
    """Write a model checkpoint (weights, config, family, provenance). ``half`` stores fp16
    weights (loaded back as fp32)."""
    state = {k: (v.half() if half and v.is_floating_point() else v).detach().cpu().clone() for k, v in net.state_dict().items()}
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    torch.save({"format": CHECKPOINT_FORMAT, "family": family, "config": dict(net.config), "state_dict": state, "info": info or {}}, path)


def load_checkpoint(path: Path, family: str | None = None, descriptor_dim: int | None = None) -> tuple[DescriptorNet, dict[str, Any]]:
    """Load a checkpoint written by ``save_checkpoint`` (or a training checkpoint holding one
    under ``"model"``) -> (net in eval mode, the checkpoint dict). Raises
    ``DescriptorCheckpointError`` when the file is not such a checkpoint, is for another family
    than ``family``, has another descriptor dimension than ``descriptor_dim``, or its weights do
    not fit the network its config describes."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"descriptor checkpoint {path} does not exist")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as exc:  # noqa: BLE001
        raise DescriptorCheckpointError(f"{path} is not a readable torch checkpoint: {exc}") from exc
    if isinstance(ckpt, dict) and "model" in ckpt and isinstance(ckpt["model"], dict) and "format" in ckpt["model"]:
        ckpt = ckpt["model"]
    if not isinstance(ckpt, dict) or ckpt.get("format") != CHECKPOINT_FORMAT:
        got = ckpt.get("format") if isinstance(ckpt, dict) else type(ckpt).__name__
        raise DescriptorCheckpointError(f"{path} is not a dense-descriptor checkpoint (format {got!r}, expected {CHECKPOINT_FORMAT!r})")
    if family is not None and ckpt.get("family") != family:
        raise DescriptorCheckpointError(f"{path} was trained for the {ckpt.get('family')!r} family, not {family!r}")
    config = ckpt.get("config", {})
    if descriptor_dim is not None and config.get("descriptor_dim") != descriptor_dim:
        raise DescriptorCheckpointError(f"{path} has descriptor dimension {config.get('descriptor_dim')}, expected {descriptor_dim}")
    try:
        net = DescriptorNet(**config)
        state = {k: v.float() if v.is_floating_point() else v for k, v in ckpt["state_dict"].items()}
        net.load_state_dict(state, strict=True)
    except (TypeError, RuntimeError, KeyError, ValueError) as exc:
        raise DescriptorCheckpointError(f"{path}: weights do not fit the network config {config}: {exc}") from exc
    net.eval()
    return net, ckpt


def descriptor_to_rgb(desc: torch.Tensor, mask: torch.Tensor | None = None, basis: dict | None = None) -> "np.ndarray":
    """False-colour image (H, W, 3) uint8 of a descriptor image (D, H, W): the first three
    principal components (D > 3) or the channels themselves, each stretched to its 1st-99th
    percentile over the image (or over ``mask``); pixels outside ``mask`` are dimmed.
    ``basis`` (from ``descriptor_colour_basis``) fixes the projection and the ranges, so that
    several images share one colour code."""
    import numpy as np

    d, h, w = desc.shape
    x = desc.detach().float().reshape(d, -1).T  # (HW, D)
    sel = mask.reshape(-1).bool() if mask is not None and mask.any() else torch.ones(len(x), dtype=torch.bool)
    b = basis or descriptor_colour_basis(desc, mask)
    x = (x - b["mean"]) @ b["proj"]
    img = ((x - b["lo"]) / (b["hi"] - b["lo"]).clamp_min(1e-6)).clamp(0, 1)
    if mask is not None:
        img = torch.where(sel[:, None], img, img * 0.25)
    return (img.reshape(h, w, 3).numpy() * 255).astype(np.uint8)


def descriptor_colour_basis(desc: torch.Tensor, mask: torch.Tensor | None = None) -> dict:
    """The colour projection of ``descriptor_to_rgb`` computed on one descriptor image."""
    d = desc.shape[0]
    x = desc.detach().float().reshape(d, -1).T
    sel = mask.reshape(-1).bool() if mask is not None and mask.any() else torch.ones(len(x), dtype=torch.bool)
    mu = x[sel].mean(0)
    if d > 3:
        _, _, v = torch.pca_lowrank(x[sel] - mu, q=3, center=False)
        proj = v[:, :3]
    else:
        proj = torch.eye(d, 3)
    y = (x[sel] - mu) @ proj
    return {"mean": mu, "proj": proj, "lo": torch.quantile(y, 0.01, dim=0), "hi": torch.quantile(y, 0.99, dim=0)}
