"""Train-time augmentation: one transform for every image and coordinate."""

import numpy as np
import pytest
import torch

from multigrasp.conventions import HAND_BACKGROUND_MM
from multigrasp.data.augment import AugmentConfig, random_transform, transform_points, warp
from multigrasp.data.dataset import GraspDataset
from multigrasp.heatmaps import gaussian as heatmap


def test_25_translation_patterns_and_ranges():
    rng = np.random.default_rng(0)
    shifts, angles, scales = set(), [], []
    for _ in range(2000):
        M, t = random_transform(rng)
        shifts.add(tuple(t))
        s = np.sqrt(abs(np.linalg.det(M)))
        scales.append(s)
        angles.append(np.degrees(np.arctan2(M[1, 0], M[0, 0])))
    assert len(shifts) == 25 and max(max(abs(x) for x in st) for st in shifts) == 4.0
    assert 0.94 <= min(scales) and max(scales) <= 1.06
    assert max(np.abs(angles)) <= 20.0 and max(np.abs(angles)) > 19.0


def test_image_warp_agrees_with_point_transform():
    rng = np.random.default_rng(3)
    for _ in range(10):
        M, t = random_transform(rng)
        uv = np.array([20.0, 40.0])
        moved = warp(heatmap(uv, 64), M, t, 1, 0.0)
        peak = np.array(np.unravel_index(moved.argmax(), moved.shape))[::-1]
        assert np.abs(peak - transform_points(uv, M, t, 64)).max() <= 1.0
        # a pure 90-degree turn about the centre is exact: (u, v) -> (63 - v, u)
    M90 = np.array([[0.0, -1.0], [1.0, 0.0]])
    img = np.zeros((64, 64))
    img[10, 3] = 1.0  # (u, v) = (3, 10)
    out = warp(img, M90, np.zeros(2), 0, 0.0)
    assert out[3, 53] == 1.0 and transform_points(
        np.array([3.0, 10.0]), M90, np.zeros(2), 64
    ) == pytest.approx([53.0, 3.0])


def test_fill_values_by_image_kind():
    M, t = np.eye(2), np.array([4.0, 0.0])
    hand = np.full((64, 64), 700.0)
    assert np.all(warp(hand, M, t, 0, HAND_BACKGROUND_MM)[:, :4] == HAND_BACKGROUND_MM)
    depth = np.tile(np.arange(64.0), (64, 1)) + 1000
    assert np.all(warp(depth, M, t, 0, None)[:, :4] == 1000.0)  # border repeated


def test_dataset_items_augmented_deterministically(tiny_dataset):
    ds = GraspDataset(tiny_dataset, "training", augment=True, seed=5)
    a, b = ds[0], ds[0]
    assert all(np.array_equal(a[k], b[k], equal_nan=True) for k in a)
    ds.set_epoch(1)
    c = ds[0]
    assert not np.array_equal(a["depth_mm"], c["depth_mm"])
    # an item depends on (seed, epoch, index) alone: back at epoch 0, or in a fresh
    # dataset, item 0 is made again as it was, whatever was asked between
    ds.set_epoch(0)
    fresh = GraspDataset(
        tiny_dataset, "training", augment=True, seed=5, arrays=(ds.arrays, ds.info)
    )
    for again in (ds[0], fresh[0]):
        assert all(np.array_equal(a[k], again[k], equal_nan=True) for k in a)
    ds.set_epoch(1)
    plain = GraspDataset(tiny_dataset, "training", arrays=(ds.arrays, ds.info))[0]
    # the heatmap still peaks at the (moved) grasp position
    h = c["heatmap"]
    peak = np.array(np.unravel_index(h.argmax(), h.shape))[::-1]
    if np.all((c["grasp_uv"] > 3) & (c["grasp_uv"] < 60)):
        assert np.abs(peak - c["grasp_uv"]).max() <= 1.0
    assert plain["depth_mm"].shape == (64, 64)
    batch = torch.utils.data.default_collate([ds[i] for i in range(4)])
    assert batch["depth_mm"].shape == (4, 64, 64) and batch["depth_mm"].dtype == torch.float32


def test_validation_is_never_augmented(tiny_dataset):
    with pytest.raises(ValueError, match="never augmented"):
        GraspDataset(tiny_dataset, "validation", augment=True)
    val = GraspDataset(tiny_dataset, "validation")
    assert len(val) > 0
    assert AugmentConfig().shift_grid ** 2 == 25


def test_nearest_warp_is_the_inverse_map_gathered_by_hand():
    # independent of OpenCV: each output pixel takes the input pixel nearest to
    # M^-1 (p - c - t) + c, or the fill outside the image
    rng = np.random.default_rng(3)
    img = rng.uniform(500, 900, (64, 64)).astype(np.float32)
    for _ in range(5):
        M, t = random_transform(rng)
        c = 31.5
        v, u = np.mgrid[0:64, 0:64]
        p = np.stack([u, v], -1) - c - t
        src = np.rint(p @ np.linalg.inv(M).T + c).astype(int)
        inside = ((src >= 0) & (src < 64)).all(-1)
        want = np.where(inside, img[src[..., 1].clip(0, 63), src[..., 0].clip(0, 63)], -1.0)
        got = warp(img, M, t, 0, -1.0)
        assert np.mean(got == want) > 0.995  # ties at half a pixel may round either way


def test_training_fills_the_crop_before_turning_it(tiny_dataset):
    plain = GraspDataset(tiny_dataset, "training", augment=True, seed=5)
    filled = GraspDataset(
        tiny_dataset,
        "training",
        augment=True,
        seed=5,
        arrays=(plain.arrays, plain.info),
        fill_holes=True,
    )
    still = GraspDataset(
        tiny_dataset, "training", arrays=(plain.arrays, plain.info), fill_holes=True
    )
    v = int(plain.arrays["view"][plain.indices[0]])
    stored = plain.arrays["object_depth_mm"][v].astype(np.float32)
    holes = stored <= 0
    assert holes.any()  # the rendered crop has holes (sensor dropout, missing returns)
    # unaugmented: valid pixels unchanged; each hole takes a valid pixel at the least
    # distance (brute force over all valid pixels)
    got = still[0]["depth_mm"]
    assert np.array_equal(got[~holes], stored[~holes])
    vv, uu = np.nonzero(~holes)
    for r, c in zip(*np.nonzero(holes)):
        d2 = (vv - r) ** 2 + (uu - c) ** 2
        assert got[r, c] in stored[vv[d2 == d2.min()], uu[d2 == d2.min()]]
    # augmented: no hole left, every value one of the crop's valid depths, and the same
    # turn as without the fill (the heatmap and places are untouched by it)
    a, b = plain[0], filled[0]
    assert (b["depth_mm"] > 0).all() and np.isin(b["depth_mm"], stored[~holes]).all()
    assert np.array_equal(a["heatmap"], b["heatmap"]) and np.array_equal(
        a["grasp_uv"], b["grasp_uv"]
    )
