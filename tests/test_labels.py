"""Heatmaps and the afforded / look-alike positions of each view."""

import numpy as np
import pytest

from multigrasp.camera import Crop, project
from multigrasp.conventions import heatmap_from_disk
from multigrasp.data import format as fmt
from multigrasp.heatmaps import gaussian as heatmap
from multigrasp.heatmaps import peaks
from multigrasp.synth.objects import GRASP_KINDS, LOOKALIKE_KINDS


def test_heatmap_peak_and_width():
    h = heatmap(np.array([10.0, 20.0]), 64, sigma=2.0)
    assert h.shape == (64, 64) and h.max() == pytest.approx(1.0)
    assert np.unravel_index(h.argmax(), h.shape) == (20, 10)  # (v, u)
    # one sigma away the Gaussian is exp(-1/2)
    assert h[20, 12] == pytest.approx(np.exp(-0.5), rel=1e-5)


def test_peaks_find_a_gaussians_centre_between_pixels():
    import torch

    places = np.array([[20.3, 41.7], [7.0, 9.0], [0.0, 30.4], [45.5, 63.0]])
    maps = torch.from_numpy(np.stack([heatmap(p, 64) for p in places]))[None]
    # the log of a Gaussian is a parabola: its vertex is the centre, to rounding; a
    # centre on the border keeps that coordinate's pixel (0 and 63 here)
    np.testing.assert_allclose(peaks(maps)[0].numpy(), places, atol=1e-4)
    # a saturated plateau: the first maximum in row-major order, moved at most half a pixel
    flat = torch.zeros(1, 1, 8, 8)
    flat[0, 0, 3, 2:5] = 1.0
    flat[0, 0, 3, 1] = flat[0, 0, 2:5:2, 2] = 0.5
    assert peaks(flat)[0, 0].tolist() == [2.5, 3.0]


def _load(root):
    arrays, _ = fmt.read_shard(fmt.shard_path(root, 0))
    return arrays


def test_heatmap_peak_at_projected_grasp_point(tiny_dataset):
    a = _load(tiny_dataset)
    for s in range(len(a["view"])):
        v = a["view"][s]
        K = a["intrinsics"][v]
        uv_frame = np.array(
            [
                K[0] * a["grasp_xyz"][s, 0] / a["grasp_xyz"][s, 2] + K[2],
                K[1] * a["grasp_xyz"][s, 1] / a["grasp_xyz"][s, 2] + K[3],
            ]
        )
        uv = Crop(*a["crop"][v], size=64).from_frame(uv_frame)
        assert uv == pytest.approx(a["grasp_uv"][s], abs=1e-3)
        h = heatmap_from_disk(a["heatmap"][s])
        if np.all((uv >= 8) & (uv <= 55)):
            vv, uu = np.unravel_index(h.argmax(), h.shape)
            assert abs(uu - uv[0]) <= 1 and abs(vv - uv[1]) <= 1  # uint8 ties allow 1 px
            g = np.mgrid[0:64, 0:64]
            centroid = np.array([(h * g[1]).sum(), (h * g[0]).sum()]) / h.sum()
            assert centroid == pytest.approx(uv, abs=0.05)


def test_observed_grasp_is_one_of_the_afforded(tiny_dataset):
    a = _load(tiny_dataset)
    for s in range(len(a["view"])):
        v = a["view"][s]
        kinds = a["afforded_kind"][v]
        assert a["grasp_kind"][s] in kinds[kinds >= 0]
        k = list(kinds).index(a["grasp_kind"][s])
        # the observed grasp centre is its type's nominal position up to the jitter
        assert np.linalg.norm(a["grasp_xyz"][s] - a["afforded_xyz"][v, k]) < 0.03


def test_lookalikes_lie_off_the_afforded_positions(tiny_dataset):
    a = _load(tiny_dataset)
    names = [GRASP_KINDS[k] for k in a["afforded_kind"].ravel() if k >= 0]
    assert {"rim", "handle"} <= set(names)
    seen = set()
    for v in range(len(a["split"])):
        la = a["lookalike_kind"][v] >= 0
        af = a["afforded_kind"][v] >= 0
        assert la.sum() >= 2
        d = np.linalg.norm(
            a["lookalike_xyz"][v, la][:, None] - a["afforded_xyz"][v, af][None], axis=-1
        )
        assert d.min() >= 0.01
        seen |= {LOOKALIKE_KINDS[k] for k in a["lookalike_kind"][v, la]}
        # an imaginary handle stands beside the body in the air: not on the object mask
        for k, uv in zip(a["lookalike_kind"][v, la], a["lookalike_uv"][v, la]):
            if LOOKALIKE_KINDS[k] in ("imaginary_handle", "air"):
                u, vv = np.rint(uv).astype(int)
                assert a["object_mask"][v][vv, u] == 0
    assert {"handle_inside", "imaginary_handle", "table", "air"} <= seen


def test_afforded_uv_is_the_projection_of_afforded_xyz(tiny_dataset):
    a = _load(tiny_dataset)
    for v in range(len(a["split"])):
        ok = a["afforded_kind"][v] >= 0
        K = a["intrinsics"][v]
        from multigrasp.camera import Intrinsics

        Ki = Intrinsics(*K[:4], int(K[4]), int(K[5]))
        uv = Crop(*a["crop"][v], size=64).from_frame(project(a["afforded_xyz"][v, ok], Ki))
        assert uv == pytest.approx(a["afforded_uv"][v, ok], abs=1e-2)
