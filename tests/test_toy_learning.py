"""Evidence that the method learns: toy problems solved in seconds on a CPU.

Three grasp modes per image, one observed per sample (the paper's setting, Fig. 3):
with C = 3 the channels split the modes; with C = 1 one heatmap spreads over them.
"""

import numpy as np
import pytest
import torch

from multigrasp.heatmaps import gaussian_torch
from multigrasp.heatmaps import peaks as heatmap_peaks
from multigrasp.losses import certainty_loss, hand_loss, position_loss
from multigrasp.models.certainty import CertaintyConfig, CertaintyNet
from multigrasp.models.hand import HandConfig, HandNet
from multigrasp.models.position import PositionConfig, PositionNet

S = 32
MODES = np.array([[16.0, 7.0], [25.0, 17.0], [9.0, 24.0]])  # (u, v) relative to the object

pytestmark = pytest.mark.slow  # toy learning: ~1 minute on 2 cores


def _toy_batch(rng, n):
    """A square 'object' at a random shift; the observed grasp: one of three places on it."""
    shift = rng.integers(-3, 4, size=(n, 2)).astype(np.float64)
    x = np.zeros((n, 1, S, S), np.float32)
    for i, (du, dv) in enumerate(shift):
        u0, v0 = int(8 + du), int(8 + dv)
        x[i, 0, v0 : v0 + 17, u0 : u0 + 17] = -1.0  # nearer than the background
        x[i, 0, int(17 + dv) : int(18 + dv), int(26 + du)] = -0.8  # a side bump
    mode = rng.integers(0, 3, n)
    uv = MODES[mode] + shift
    y = gaussian_torch(torch.tensor(uv[:, None], dtype=torch.float32), S)[:, 0]
    return torch.tensor(x), y, shift


def _train_position(C, steps=300, warmup=120, w=1.0, seed=0, **net_cfg):
    """The default recipe: Eq. 2 alone for ``warmup`` steps, then Eq. 1 with w = 1."""
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    net = PositionNet(PositionConfig(channels=C, widths=(8, 16, 32), **net_cfg))
    opt = torch.optim.Adam(net.parameters(), lr=3e-3)
    for step in range(steps):
        x, y, _ = _toy_batch(rng, 16)
        loss, *_ = position_loss(net(x), y, w=0.0 if step < warmup else w)
        opt.zero_grad()
        loss.backward()
        opt.step()
    return net.eval()


def test_three_channels_learn_three_modes():
    net = _train_position(3)
    x, _, shift = _toy_batch(np.random.default_rng(99), 16)
    with torch.no_grad():
        phi = net(x)
    peaks = heatmap_peaks(phi).numpy()  # (16, 3, 2)
    for b in range(16):
        d = np.linalg.norm(peaks[b][:, None] - (MODES + shift[b])[None], axis=-1)  # (C, modes)
        owner = d.argmin(axis=1)
        assert sorted(owner) == [0, 1, 2], f"channels {owner} do not cover the three modes"
        assert d.min(axis=1).max() <= 2.0


def test_one_channel_spreads_over_the_modes():
    net = _train_position(1, warmup=0)
    x, _, shift = _toy_batch(np.random.default_rng(99), 8)
    with torch.no_grad():
        phi = net(x)[:, 0].numpy()
    for b in range(8):
        at_modes = [phi[b, int(v), int(u)] for u, v in MODES + shift[b]]
        # every mode gets a sizeable share of the peak: a multi-peak heatmap (Fig. 3 b)
        assert min(at_modes) > 0.25 * phi[b].max()


def test_eq1_from_the_first_step_at_the_half_state_collapses():
    # the failure docs/training.md describes: w = 1 from step 0 with the channels
    # starting alike at 0.5 drives them to saturation; the recipe (warm-up, output bias)
    # is what avoids it
    net = _train_position(3, steps=150, warmup=0, init_bias=0.0, head_init_std=0.01)
    x, _, shift = _toy_batch(np.random.default_rng(99), 8)
    with torch.no_grad():
        phi = net(x).numpy()
    useful = 0
    for b in range(8):
        for c in range(3):
            v, u = np.unravel_index(phi[b, c].argmax(), phi[b, c].shape)
            d = np.linalg.norm(MODES + shift[b] - [u, v], axis=1).min()
            flat = phi[b, c].max() - np.median(phi[b, c]) < 0.5
            useful += int(d <= 2.0 and not flat)
    assert useful < 8 * 3 * 0.5  # most channels are no longer a peak at a mode


def _hand_batch(rng, n):
    x, _, shift = _toy_batch(rng, n)
    uv = torch.tensor(MODES[rng.integers(0, 3, n)] + shift, dtype=torch.float32)
    heat = gaussian_torch(uv[:, None], S)
    # the hand: a disk of radius 5 px centred 4 px left of the grasp point
    g = torch.arange(S, dtype=torch.float32)
    du = g[None, None, :] - (uv[:, 0, None, None] - 4)
    dv = g[None, :, None] - uv[:, 1, None, None]
    region = (du**2 + dv**2 <= 25).float()
    depth = torch.where(region > 0, torch.full_like(region, 600.0), torch.full_like(region, 5000))
    return x, heat, region, depth


def test_hand_network_learns_a_mask_well_above_chance():
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    net = HandNet(HandConfig(widths=(8, 16, 32)))
    opt = torch.optim.Adam(net.parameters(), lr=3e-3)
    for _ in range(250):
        x, heat, region, depth = _hand_batch(rng, 32)
        out = net(x, heat)
        loss, *_ = hand_loss(out["region_logit"], 1000 + 100 * out["depth"], region, depth)
        opt.zero_grad()
        loss.backward()
        opt.step()
    x, heat, region, depth = _hand_batch(np.random.default_rng(5), 32)
    with torch.no_grad():
        pred = net.eval()(x, heat)["region_logit"] > 0
    inter = (pred & (region > 0)).sum().item()
    union = (pred | (region > 0)).sum().item()
    # a disk of 81 px at a random place in 1024 px overlaps the truth by IoU ~ 0.04
    assert inter / union > 0.6


def test_certainty_separates_afforded_from_lookalike():
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    net = CertaintyNet(CertaintyConfig(widths=(8, 16, 32)))
    opt = torch.optim.Adam(net.parameters(), lr=3e-3)

    def batch(r, n):
        x, _, shift = _toy_batch(r, n)
        good = r.random(n) < 0.5
        on = MODES[r.integers(0, 3, n)] + shift
        off = np.array([[3.0, 3.0]]) + shift  # air above-left of the object
        uv = torch.tensor(np.where(good[:, None], on, off)[:, None], dtype=torch.float32)
        return x, gaussian_torch(uv, S), torch.tensor(good, dtype=torch.float32)

    for _ in range(150):
        x, heat, lab = batch(rng, 32)
        loss = certainty_loss(net(x, heat)[:, None], lab[:, None])
        opt.zero_grad()
        loss.backward()
        opt.step()
    x, heat, lab = batch(np.random.default_rng(7), 64)
    with torch.no_grad():
        acc = ((net.eval()(x, heat) > 0).float() == lab).float().mean().item()
    assert acc > 0.95


@pytest.mark.parametrize("C", [1, 3, 5])
def test_position_net_any_channel_count(C):
    net = PositionNet(PositionConfig(channels=C))
    out = net(torch.zeros(2, 1, 64, 64))
    assert out.shape == (2, C, 64, 64) and (out > 0).all() and (out < 1).all()
