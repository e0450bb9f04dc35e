"""frames.segmenter, the learned object splitter in recall: its grid, targets and vote
clustering, and the shipped one on rendered tables."""

import cv2
import numpy as np
import pytest
from scipy import ndimage

from multigrasp.frames import segmenter as seg
from multigrasp.frames.masks import MIN_OBJECT_PX
from multigrasp.frames.objects import find_objects
from multigrasp.frames.support import fit_table
from multigrasp.models import segmenter as segnet


def _grid(labels: np.ndarray) -> seg.Grid:
    """A grid whose object mask is ``labels > 0``, every cell valid, one cell per pixel."""
    x = np.zeros((segnet.INPUTS, *labels.shape), np.float32)
    x[1] = labels > 0
    x[3] = 1.0
    return seg.Grid(x, (slice(0, labels.shape[0]), slice(0, labels.shape[1])), 1.0)


def _blobs() -> np.ndarray:
    lab = np.zeros((40, 60), np.int32)
    lab[5:15, 5:20] = 1  # a 10 x 15 box: centre (u, v) = (12, 9.5)
    lab[20:35, 10:20] = 2
    lab[10:30, 35:55] = 3
    return lab


def test_targets_point_every_object_cell_at_its_objects_centre():
    lab = _blobs()
    labels, offsets = seg.targets(_grid(lab), lab)
    assert (labels == lab).all()
    # the cell (u, v) = (5, 5) of the first box: its centre is 7 right and 4.5 down
    assert offsets[:, 5, 5] * segnet.OFFSET_UNIT == pytest.approx([7.0, 4.5])
    assert (offsets[:, lab == 0] == 0).all()
    vv, uu = np.mgrid[0:40, 0:60]
    for i in (1, 2, 3):
        m = lab == i
        cu = uu[m] + offsets[0][m] * segnet.OFFSET_UNIT
        cv = vv[m] + offsets[1][m] * segnet.OFFSET_UNIT
        assert np.allclose(cu, uu[m].mean(), atol=1e-4) and np.allclose(cv, vv[m].mean(), atol=1e-4)


def _oracle(lab: np.ndarray) -> np.ndarray:
    """The output a perfect network would give: logits and the true offsets."""
    _, offsets = seg.targets(_grid(lab), lab)
    return np.concatenate([np.where(lab > 0, 5.0, -5.0)[None], offsets]).astype(np.float32)


def test_clustering_a_perfect_networks_votes_gives_the_objects_back():
    lab = _blobs()
    labels = seg.cluster(_oracle(lab), lab > 0)
    assert len(np.unique(labels[labels > 0])) == 3
    for i in (1, 2, 3):  # each object one label, a label for no other object
        got = np.unique(labels[lab == i])
        assert len(got) == 1 and got[0] > 0
        assert (lab[labels == got[0]] == i).all()


def test_clustering_needs_enough_votes_and_an_object_cell():
    lab = np.zeros((30, 30), np.int32)
    lab[10:13, 10:13] = 1  # 9 cells: fewer votes than a peak needs
    assert (seg.cluster(_oracle(lab), lab > 0) == 0).all()
    out = _oracle(_blobs())
    out[0] = -5.0  # the network sees no object: no labels
    assert (seg.cluster(out, _blobs() > 0) == 0).all()


def test_nearest_fill_gives_every_pixel_a_nearest_label():
    rng = np.random.default_rng(0)
    for _ in range(10):
        lab = np.zeros((40, 50), np.int32)
        for k, (v, u) in enumerate(rng.integers(0, [40, 50], (6, 2))):
            lab[max(0, v - 2) : v + 2, max(0, u - 2) : u + 2] = k + 1
        filled = seg._nearest_fill(lab, np.ones(lab.shape, bool))
        dist = ndimage.distance_transform_edt(lab == 0)
        # the chosen label's own nearest pixel is as near as the nearest of any (to 1 px:
        # OpenCV's 5x5 distance is approximate)
        for i in np.unique(filled):
            own = ndimage.distance_transform_edt(lab != i)
            assert (own[filled == i] <= dist[filled == i] + 1.0).all()


def _pair(rng):
    """Two objects of random types whose bodies touch, or one alone (every other
    scene), seen from a random side at 0.7-1.2 m; -> depth, intrinsics, instances."""
    from multigrasp.synth.catalogue import FIXED_TYPES, make_object
    from multigrasp.synth.scene import render_group

    a, b = (str(t) for t in rng.choice(list(FIXED_TYPES), 2))
    place = [(a, (0.0, 0.0), float(rng.uniform(0, 2 * np.pi)))]
    if rng.random() < 0.5:
        from multigrasp.synth.catalogue import make_object

        r = 1.02 * sum(
            make_object(t, np.random.default_rng(i)).radius for i, t in enumerate((a, b))
        )
        bearing = rng.uniform(0, 2 * np.pi)
        place.append((b, (r * np.cos(bearing), r * np.sin(bearing)), float(rng.uniform(0, 6))))
    view = dict(distance_m=rng.uniform(0.7, 1.2), elevation_deg=rng.uniform(30, 60))
    depth, K, _, _, inst = render_group(
        place, int(rng.integers(1 << 30)), azimuth_deg=rng.uniform(0, 360), **view
    )
    return depth.astype(np.float32), K, inst, len(place)


def test_the_shipped_segmenter_finds_touching_objects_and_keeps_single_ones_whole():
    """On rendered objects alone or touching a neighbour (types the segmenter was not
    trained on among them), most objects are found whole, and no object alone is cut."""
    from multigrasp.recall.recaller import SHIPPED_MODEL

    s = seg.load_segmenter(SHIPPED_MODEL / segnet.FILE)
    rng = np.random.default_rng(5)
    found, objects = 0, 0
    for _ in range(12):
        depth, K, inst, n = _pair(rng)
        masks = find_objects(depth, K, plane=fit_table(depth, K), segmenter=s)
        if n == 1:
            assert len(masks) == 1
        for i in range(1, n + 1):
            truth = inst == i
            objects += 1
            found += max((m & truth).sum() / (m | truth).sum() for m in masks) >= 0.8
        assert all(m.sum() >= MIN_OBJECT_PX for m in masks)
    assert found >= 0.8 * objects, (found, objects)


def test_recall_uses_the_model_directorys_segmenter_else_the_shipped_one(tmp_path):
    from multigrasp.recall.recaller import SHIPPED_MODEL

    assert seg.choose_segmenter(tmp_path, "off") is None
    shipped = seg.choose_segmenter(tmp_path, "auto")  # no segmenter here: the shipped one
    assert shipped is not None and shipped.name.startswith(segnet.FILE)
    own = segnet.save_segmenter(
        tmp_path / segnet.FILE, segnet.SegmenterNet(segnet.SegmenterConfig((4, 8)))
    )
    mine = seg.choose_segmenter(tmp_path, "auto")
    assert mine.net.cfg.widths == (4, 8) and mine.name != shipped.name
    assert seg.choose_segmenter(SHIPPED_MODEL, own).net.cfg.widths == (4, 8)
    with pytest.raises(segnet.SegmenterError):
        seg.choose_segmenter(SHIPPED_MODEL, tmp_path / "missing.safetensors")


def _whole_frame_grid(depth, K, plane) -> seg.Grid:
    """The grid as first written: every mask of the whole frame, then its window."""
    from multigrasp.frames.objects import objects_mask
    from multigrasp.frames.support import height_map

    valid, c = depth > 0, float(plane[1])
    along = height_map(depth, K, plane)
    above = objects_mask(valid, along, c)
    grid = seg.frame_grid(depth, K, plane)
    x = above[grid.window]
    cells = cv2.resize(x.astype(np.float32), grid.x.shape[:0:-1], interpolation=cv2.INTER_NEAREST)
    return grid, cells, (along - c)[grid.window]


def test_the_grid_of_the_objects_window_is_the_whole_frames():
    """The object mask is computed on the grid's window only (the frame's floors that
    objects enclose lie inside it): the features are those of the whole frame's masks."""
    from multigrasp.frames.masks import opened
    from multigrasp.frames.support import height_map, standing_mask
    from multigrasp.synth.catalogue import DEFAULT_VAL_TYPES, FIXED_TYPES
    from multigrasp.synth.scene import clutter_table, render_placed

    rng = np.random.default_rng(11)
    types = [t for t in FIXED_TYPES if t not in DEFAULT_VAL_TYPES]
    for _ in range(6):
        objects, poses, view = clutter_table(rng, types)
        d, K, _, _, _ = render_placed(objects, poses, rng, "kinect_v2", True, *view)
        d = d.astype(np.float32)
        plane = fit_table(d, K)
        grid, above, height = _whole_frame_grid(d, K, plane)
        assert np.array_equal(grid.x[1], above) and np.array_equal(grid.height_m, height)
        # the finder's own heights and cleaned mask, passed in, give the same grid
        along = height_map(d, K, plane)
        core = opened(standing_mask(d > 0, along, float(plane[1])))
        again = seg.frame_grid(d, K, plane, along, core)
        assert again.window == grid.window and np.array_equal(again.x, grid.x)


def test_the_segmenters_onnx_file_gives_its_labels_and_a_stale_one_is_ignored(tmp_path):
    import shutil

    from multigrasp.recall.recaller import SHIPPED_MODEL

    shipped = SHIPPED_MODEL / segnet.FILE
    a, b = seg.load_segmenter(shipped), seg.load_segmenter(shipped, onnx=True)
    assert b.session is not None and b.name == a.name + " (onnx)"
    rng = np.random.default_rng(3)
    for _ in range(3):
        depth, K, _, _ = _pair(rng)
        grid = seg.frame_grid(depth, K, fit_table(depth, K))
        assert np.abs(a.outputs(grid.x) - b.outputs(grid.x)).max() < 1e-3
        assert np.array_equal(a.labels(grid), b.labels(grid))
    # an ONNX file beside other weights (a retrained segmenter) is not run
    for f in (segnet.FILE, segnet.ONNX_FILE, "onnx.json"):
        shutil.copy(SHIPPED_MODEL / f, tmp_path / f)
    segnet.save_segmenter(
        tmp_path / segnet.FILE, segnet.SegmenterNet(segnet.SegmenterConfig((4, 8)))
    )
    assert seg.load_segmenter(tmp_path / segnet.FILE, onnx=True).session is None


def test_cells_map_back_to_the_pixels_nearest_their_samples():
    """``to_frame`` inverts ``from_frame``: every pixel takes the cell whose sampled pixel
    is nearest it, in each axis, so a sampled pixel gets its own cell back."""
    for h, w, scale in [(37, 53, 0.68), (120, 90, 0.41), (64, 64, 0.95)]:
        v, u = np.mgrid[0:h, 0:w]
        image = (v * w + u).astype(np.int32)  # each pixel's own index
        x = np.zeros(
            (segnet.INPUTS, max(1, round(h * scale)), max(1, round(w * scale))), np.float32
        )
        grid = seg.Grid(x, (slice(0, h), slice(0, w)), scale)
        cells = grid.from_frame(image)  # the pixel each cell sampled
        rows, cols = np.divmod(grid.to_frame(cells), w)  # the pixel each pixel's cell sampled
        sampled_rows, sampled_cols = np.unique(cells // w), np.unique(cells % w)
        assert (np.abs(rows - v) == np.abs(sampled_rows - v[..., None]).min(-1)).all()
        assert (np.abs(cols - u) == np.abs(sampled_cols - u[..., None]).min(-1)).all()
        assert (grid.to_frame(cells).ravel()[cells.ravel()] == cells.ravel()).all()


def test_the_shipped_segmenters_votes_do_not_lean_on_grids_of_any_size():
    """Its offsets point at the objects' centres on average (within half a cell) on
    grids whose sizes are not multiples of its stride: the grid is padded as its
    training crops are (unpadded, they leaned 1.5-2 cells up and left)."""
    from multigrasp.recall.recaller import SHIPPED_MODEL

    s = seg.load_segmenter(SHIPPED_MODEL / segnet.FILE)
    rng = np.random.default_rng(8)
    bias, sizes = [], set()
    for _ in range(4):
        depth, K, inst, _ = _pair(rng)
        grid = seg.frame_grid(depth, K, fit_table(depth, K))
        sizes.add(tuple(np.array(grid.x.shape[1:]) % s.net.multiple))
        labels, offsets = seg.targets(grid, inst)
        out = s.outputs(grid.x)
        assert out.shape[1:] == grid.x.shape[1:]
        on = labels > 0
        bias.append((out[1:, on] - offsets[:, on]).mean(axis=1) * segnet.OFFSET_UNIT)
    assert any(a and b for a, b in sizes)  # the sizes tried are not multiples
    assert np.abs(np.mean(bias, axis=0)).max() < 0.5, bias
