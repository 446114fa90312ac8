"""Training augmentation (paper section IV-A; redtail `TrailAugLayer`, spec 2.2-2.3), batched on tensors.

Input and output are the networks' form: float (N, 3, H, W), BGR, 0..255, on any device (CPU or GPU).
Per batch: scale jitter + random crop + rotation (one resampling, corners filled by reflection, not black),
horizontal flip with the label swap 0 <-> 2 on both heads, Gaussian blur with probability ``blur_prob``,
then the four PIL-style enhancers (saturation, contrast, brightness, sharpness) in a random order.

Parameters are drawn first (``sample_params``) and applied second (``apply``), so each step can be tested
and a preview can show what was drawn. Deviation from redtail, on purpose: scale jitter and random crops
are on (redtail's ``scale_and_crop(scaleMax, scaleMax)`` bug switched them off).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F

from ..errors import BadInputError


@dataclass(frozen=True)
class AugmentConfig:
    """Defaults are the paper's (section IV-A); ``blur_prob`` and integer angles come from redtail's code."""

    hflip: bool = True
    contrast: float = 0.2  # factor ~ U(1 - r, 1 + r)
    brightness: float = 0.2
    saturation: float = 0.4  # paper 0.4; redtail's code 0.3
    sharpness: float = 0.3
    scale_min: float = 0.9
    scale_max: float = 1.2
    crop: bool = True  # random crop offset inside the scaled image
    rotate_deg: float = 15.0
    integer_angles: bool = False  # redtail: np.random.randint(-15, 15) -> integers in [-15, 14]
    blur_prob: float = 0.1
    blur_sigma: float = 1.0  # PIL GaussianBlur(radius=1)
    # Not the paper's: an extra virtual yaw ~ U(-d, d) deg (a horizontal shift of a camera with ``hfov_deg``)
    # for frames without an orientation label only (lateral-rig frames), whose lateral label a yaw leaves
    # unchanged: the lateral head reads a small yaw as an offset (model card, "Known failure modes"), and this
    # teaches it that a yaw alone is no offset.
    lateral_yaw_deg: float = 0.0
    hfov_deg: float = 60.0  # the simulator's rig cameras


AUGMENT_PRESETS: dict[str, AugmentConfig] = {
    "paper": AugmentConfig(),
    # redtail's param_str (saturation 0.3, integer angles), but with the scale/crop bug fixed.
    "redtail": AugmentConfig(saturation=0.3, integer_angles=True),
    # The paper's, without image rotation: a roll of up to 15 deg moves the trail at the image bottom sideways by
    # up to ~23 px, the size of what a 0.5 m lateral offset moves it (~60 px). The rigs keep their own roll
    # (normal, std 2 deg). For experiments on the lateral head (model card, "Tried and did not help"), not the
    # paper's recipe.
    "paper-norotate": AugmentConfig(rotate_deg=0.0),
    # The paper's plus a virtual yaw of up to 6 deg on lateral-rig frames (model card, "Tried and did not help").
    "paper-yaw6": AugmentConfig(lateral_yaw_deg=6.0),
    # The paper's without its geometric jitter (scale, crops, rotation): flips with the label swap, the colour
    # enhancers and blur only, so the frames keep the camera's exact geometry. For refitting the lateral head on a
    # frozen trunk (stage lo), whose readout of where the trail lies the geometric jitter blurs.
    "photometric": AugmentConfig(scale_min=1.0, scale_max=1.0, crop=False, rotate_deg=0.0),
    "none": AugmentConfig(hflip=False, contrast=0.0, brightness=0.0, saturation=0.0, sharpness=0.0,
                          scale_min=1.0, scale_max=1.0, crop=False, rotate_deg=0.0, blur_prob=0.0),
}

ENHANCERS = ("saturation", "contrast", "brightness", "sharpness")


def augment_preset(name: str) -> AugmentConfig:
    try:
        return AUGMENT_PRESETS[name]
    except KeyError:
        raise BadInputError(f"unknown augmentation preset {name!r}; choose one of {sorted(AUGMENT_PRESETS)}") from None


@dataclass
class AugmentParams:
    """What was drawn for one batch (all tensors of length N, on the CPU)."""

    scale: torch.Tensor
    offset: torch.Tensor  # (N, 2) crop offset in normalised coordinates (x, y)
    angle_deg: torch.Tensor
    flip: torch.Tensor  # bool
    blur: torch.Tensor  # bool
    factors: dict[str, torch.Tensor]  # enhancer name -> factor
    order: tuple[str, ...]  # enhancer order for the whole batch (as redtail: shuffled once per batch)
    blur_sigma: float = 1.0
    yaw_deg: torch.Tensor | None = None  # (N,) virtual yaw, applied to frames without a vo label only
    hfov_deg: float = 60.0  # the camera's, to turn a yaw into an image shift


def sample_params(n: int, cfg: AugmentConfig, generator: torch.Generator | None = None) -> AugmentParams:
    g = generator

    def uniform(lo: float, hi: float) -> torch.Tensor:
        return lo + (hi - lo) * torch.rand(n, generator=g)

    scale = uniform(cfg.scale_min, cfg.scale_max)
    if cfg.crop:
        # The output window (half-size 1/scale in normalised units) may slide anywhere inside the scaled
        # image; when zooming out (scale < 1) allow the same margin, the border is reflected content.
        room = (1.0 - 1.0 / scale).abs()
        offset = (torch.rand(n, 2, generator=g) * 2 - 1) * room[:, None]
    else:
        offset = torch.zeros(n, 2)
    if cfg.integer_angles:
        r = int(cfg.rotate_deg)
        angle = torch.randint(-r, r, (n,), generator=g).float() if r > 0 else torch.zeros(n)
    else:
        angle = uniform(-cfg.rotate_deg, cfg.rotate_deg)
    flip = (torch.rand(n, generator=g) < 0.5) if cfg.hflip else torch.zeros(n, dtype=torch.bool)
    blur = torch.rand(n, generator=g) < cfg.blur_prob
    factors = {name: uniform(1.0 - getattr(cfg, name), 1.0 + getattr(cfg, name)) for name in ENHANCERS}
    perm = torch.randperm(len(ENHANCERS), generator=g).tolist()
    # Drawn last, so every other parameter is the same as without it for the same generator state.
    yaw = uniform(-cfg.lateral_yaw_deg, cfg.lateral_yaw_deg) if cfg.lateral_yaw_deg > 0 else None
    return AugmentParams(scale, offset, angle, flip, blur, factors, tuple(ENHANCERS[i] for i in perm), cfg.blur_sigma,
                         yaw, cfg.hfov_deg)


def swap_sides(labels: torch.Tensor) -> torch.Tensor:
    """The label change of a mirror image: left <-> right (0 <-> 2), centre and absent (-1) unchanged."""
    return torch.where(labels >= 0, 2 - labels, labels)


def apply(images: torch.Tensor, vo: torch.Tensor, lo: torch.Tensor, p: AugmentParams):
    """Apply drawn parameters to a batch. Returns (images, vo, lo); the inputs are not modified."""
    x = images.float()
    dev = x.device
    offset = p.offset.to(dev)
    if p.yaw_deg is not None:
        # A yaw of a pinhole camera moves the image centre by tan(yaw) / tan(hfov / 2) half-widths; it would
        # change an orientation label, so only frames without one turn.
        shift = torch.tan(torch.deg2rad(p.yaw_deg.to(dev))) / math.tan(math.radians(p.hfov_deg) / 2)
        offset = offset + torch.stack([shift * (vo.to(dev) < 0), torch.zeros_like(shift)], dim=1)
    x = _affine(x, p.scale.to(dev), offset, p.angle_deg.to(dev))
    flip = p.flip.to(dev)
    if bool(flip.any()):
        x = torch.where(flip[:, None, None, None], x.flip(-1), x)
        vo = torch.where(flip.to(vo.device), swap_sides(vo), vo)
        lo = torch.where(flip.to(lo.device), swap_sides(lo), lo)
    if bool(p.blur.any()):
        idx = p.blur.nonzero().squeeze(1).to(dev)
        x = x.index_copy(0, idx, gaussian_blur(x.index_select(0, idx), p.blur_sigma))
    for name in p.order:
        f = p.factors[name].to(dev)
        if bool((f != 1.0).any()):
            x = ENHANCE_FN[name](x, f)
    return x, vo, lo


def augment(images: torch.Tensor, vo: torch.Tensor, lo: torch.Tensor, cfg: AugmentConfig,
            generator: torch.Generator | None = None):
    """Draw parameters and apply them: the one call a training step needs."""
    return apply(images, vo, lo, sample_params(images.shape[0], cfg, generator))


# --- geometry -------------------------------------------------------------------------------------------

def _affine(x: torch.Tensor, scale: torch.Tensor, offset: torch.Tensor, angle_deg: torch.Tensor) -> torch.Tensor:
    """Zoom by ``scale`` about the image centre shifted by ``offset``, rotated by ``angle_deg`` (CCW)."""
    if bool((scale == 1).all() and (offset == 0).all() and (angle_deg == 0).all()):
        return x
    n, _, h, w = x.shape
    a = torch.deg2rad(angle_deg)
    cos, sin = torch.cos(a), torch.sin(a)
    # Rotation is defined in pixels; grid_sample works in normalised coordinates (x by W/2, y by H/2), so
    # theta = D^-1 R D / scale with D = diag(W/2, H/2). A positive angle turns the content CCW on screen.
    r = h / w
    theta = torch.zeros(n, 2, 3, device=x.device, dtype=x.dtype)
    theta[:, 0, 0] = cos / scale
    theta[:, 0, 1] = sin * r / scale
    theta[:, 1, 0] = -sin / r / scale
    theta[:, 1, 1] = cos / scale
    theta[:, :, 2] = offset.to(x.dtype)
    grid = F.affine_grid(theta, list(x.shape), align_corners=False)
    return F.grid_sample(x, grid, mode="bilinear", padding_mode="reflection", align_corners=False)


def gaussian_blur(x: torch.Tensor, sigma: float) -> torch.Tensor:
    """Separable Gaussian (radius 2 sigma, replicated border) as shifted sums: depthwise conv2d is slow on CPU."""
    radius = max(1, int(math.ceil(2 * sigma)))
    t = torch.arange(-radius, radius + 1, dtype=torch.float64)
    k = torch.exp(-(t**2) / (2 * sigma**2))
    k = (k / k.sum()).tolist()
    pad = F.pad(x, (radius, radius, radius, radius), mode="replicate")
    h, w = x.shape[-2:]
    y = sum(k[i] * pad[..., :, i:i + w] for i in range(len(k)))
    return sum(k[i] * y[..., i:i + h, :] for i in range(len(k)))


# --- PIL ImageEnhance semantics: out = degenerate + f * (img - degenerate), clipped to 0..255 --------------

# ITU-R 601 luma (PIL's "L" conversion), in BGR channel order.
_LUMA_BGR = (0.114, 0.587, 0.299)


def luma(x: torch.Tensor) -> torch.Tensor:
    w = torch.tensor(_LUMA_BGR, device=x.device, dtype=x.dtype).view(1, 3, 1, 1)
    return (x * w).sum(1, keepdim=True)


def _blend(degenerate: torch.Tensor, x: torch.Tensor, f: torch.Tensor) -> torch.Tensor:
    return (degenerate + f.view(-1, 1, 1, 1) * (x - degenerate)).clamp(0.0, 255.0)


def saturation(x: torch.Tensor, f: torch.Tensor) -> torch.Tensor:
    return _blend(luma(x), x, f)


def contrast(x: torch.Tensor, f: torch.Tensor) -> torch.Tensor:
    return _blend(luma(x).mean(dim=(2, 3), keepdim=True), x, f)


def brightness(x: torch.Tensor, f: torch.Tensor) -> torch.Tensor:
    return _blend(torch.zeros_like(x), x, f)


def sharpness(x: torch.Tensor, f: torch.Tensor) -> torch.Tensor:
    # PIL's SMOOTH kernel [[1,1,1],[1,5,1],[1,1,1]]/13 = (3x3 box sum + 4 * centre) / 13; the one-pixel
    # border keeps the original values (as PIL). Shifted sums, not conv2d, for CPU speed.
    rows = x[..., :, :-2] + x[..., :, 1:-1] + x[..., :, 2:]
    box = rows[..., :-2, :] + rows[..., 1:-1, :] + rows[..., 2:, :]
    smooth = x.clone()
    smooth[..., 1:-1, 1:-1] = (box + 4.0 * x[..., 1:-1, 1:-1]) / 13.0
    return _blend(smooth, x, f)


ENHANCE_FN = {"saturation": saturation, "contrast": contrast, "brightness": brightness, "sharpness": sharpness}
