"""Grasp-position heatmaps: Gaussian maps (NumPy and torch), their peaks, the "peak near
an afforded place" label, and shifted copies.

Heatmaps are float in [0, 1] with peak 1 at the grasp pixel (conventions); pixels are
``(u, v)`` = (column, row) of the square crop.
"""

from __future__ import annotations

import numpy as np
import torch

from multigrasp.conventions import HEATMAP_SIGMA_PX


def gaussian(uv: np.ndarray, size: int, sigma: float = HEATMAP_SIGMA_PX) -> np.ndarray:
    """Gaussian heatmap (size, size) float32, peak 1 at crop pixel ``uv`` = (u, v)."""
    g = np.arange(size, dtype=np.float32)
    gu = np.exp(-0.5 * ((g - uv[0]) / sigma) ** 2)
    gv = np.exp(-0.5 * ((g - uv[1]) / sigma) ** 2)
    return (gv[:, None] * gu[None, :]).astype(np.float32)


def gaussian_torch(uv: torch.Tensor, size: int, sigma: float = HEATMAP_SIGMA_PX) -> torch.Tensor:
    """(B, N, 2) crop pixels -> (B, N, S, S) Gaussian heatmaps with peak 1."""
    g = torch.arange(size, dtype=uv.dtype, device=uv.device)
    gu = torch.exp(-0.5 * ((g - uv[..., 0:1]) / sigma) ** 2)
    gv = torch.exp(-0.5 * ((g - uv[..., 1:2]) / sigma) ** 2)
    return gv[..., :, None] * gu[..., None, :]


def places(uv: np.ndarray, size: int) -> np.ndarray:
    """The pixelwise maximum of the Gaussians at the finite rows of ``uv`` (N, 2); zeros
    when there is none (a figure of every afforded place at once)."""
    ok = np.isfinite(uv).all(1)
    if not ok.any():
        return np.zeros((size, size))
    return np.max([gaussian(p, size) for p in uv[ok]], axis=0)


def peaks(phi: torch.Tensor) -> torch.Tensor:
    """(B, C, S, S) -> (B, C, 2) sub-pixel (u, v) of each channel's maximum, in ``phi``'s
    dtype.

    The maximum's pixel (the first one in row-major order on ties), moved along u and
    along v to the vertex of the parabola through the map's log at it and its two
    neighbours: a Gaussian's exact centre, at most half a pixel from the pixel. At the
    crop's border the pixel itself. On the held-out types this takes 0.1 px off the
    position error (docs/evaluation.md)."""
    S = phi.shape[-1]
    flat = phi.flatten(2).argmax(-1)
    u, v = flat % S, flat // S
    logp = phi.flatten(2).clamp_min(torch.finfo(phi.dtype).tiny).log()
    return torch.stack([u + _vertex(logp, flat, u, 1, S), v + _vertex(logp, flat, v, S, S)], -1)


def _vertex(logp: torch.Tensor, flat: torch.Tensor, at: torch.Tensor, step: int, S: int):
    """The offset (B, C) of the parabola's vertex through ``logp`` (B, C, S * S) at the
    flat indices ``flat`` -/+ ``step``, where ``at`` (the coordinate) is inside."""
    inside = (at > 0) & (at < S - 1)
    lo, mid, hi = (
        logp.gather(2, torch.where(inside, flat + d, flat)[..., None])[..., 0]
        for d in (-step, 0, step)
    )
    curve = lo - 2 * mid + hi  # < 0 at a maximum that is not at the border
    off = 0.5 * (lo - hi) / torch.where(curve < 0, curve, torch.ones_like(curve))
    return torch.where(inside & (curve < 0), off.clamp(-0.5, 0.5), torch.zeros_like(off))


def near_labels(peak_uv, afforded_uv, afforded_ok, tol_px: float) -> torch.Tensor:
    """1 where a channel's peak (B, C, 2) lies within ``tol_px`` of any afforded position
    (B, A, 2) that ``afforded_ok`` (B, A) marks real -> (B, C) float."""
    d = torch.linalg.norm(peak_uv[:, :, None] - afforded_uv[:, None], dim=-1)  # (B, C, A)
    d = torch.where(afforded_ok[:, None], d, torch.full_like(d, float("inf")))
    return (d.min(-1).values <= tol_px).float()


def shifted(h: torch.Tensor, shift: torch.Tensor) -> torch.Tensor:
    """(N, S, S) maps moved by integer (du, dv) pixels (N, 2), zeros shifted in."""
    N, S, _ = h.shape
    g = torch.arange(S, device=h.device)
    su = g[None, :] - shift[:, 0:1]  # (N, S) source column of each output column
    sv = g[None, :] - shift[:, 1:2]
    ok = ((su >= 0) & (su < S))[:, None, :] & ((sv >= 0) & (sv < S))[:, :, None]
    rows = sv.clamp(0, S - 1)[:, :, None].expand(N, S, S)
    cols = su.clamp(0, S - 1)[:, None, :].expand(N, S, S)
    out = h[torch.arange(N, device=h.device)[:, None, None], rows, cols]
    return torch.where(ok, out, torch.zeros_like(out))
