"""training.segmenter: the tables it renders and the runs it makes."""

import numpy as np
import pytest
import torch

from multigrasp.models import segmenter as segnet
from multigrasp.training import segmenter as training
from multigrasp.training.segmenter import train_segmenter


def test_fine_tuning_starts_from_the_init_segmenters_weights(tmp_path):
    """With a learning rate of zero nothing moves the weights, so a run started from a
    file ends with that file's convolutions and one started afresh does not."""
    labels = np.zeros((40, 60), np.int16)
    labels[5:15, 5:20], labels[20:35, 30:50] = 1, 2
    x = np.zeros((segnet.INPUTS, *labels.shape), np.float16)
    x[1], x[3] = labels > 0, 1.0  # the object mask; every cell valid
    items = [(x, labels, np.zeros((2, *labels.shape), np.float16))]
    torch.manual_seed(7)
    start = segnet.SegmenterNet(segnet.SegmenterConfig(widths=(4, 8)))
    init = segnet.save_segmenter(tmp_path / "init.safetensors", start)
    cfg = segnet.SegmenterConfig(widths=(4, 8))
    for name, kwargs in (("tuned", {"init": init}), ("fresh", {})):
        train_segmenter(items, tmp_path / name, 2, 1, 0.0, 0, progress=False, cfg=cfg, **kwargs)
    tuned, fresh = (
        segnet.read_segmenter(tmp_path / n / "segmenter.safetensors") for n in ("tuned", "fresh")
    )
    convs = [k for k, v in start.state_dict().items() if k.endswith("weight") and v.dim() == 4]
    assert convs
    for k in convs:
        assert torch.equal(tuned.state_dict()[k], start.state_dict()[k])
    assert not all(torch.equal(fresh.state_dict()[k], start.state_dict()[k]) for k in convs)
    with pytest.raises(segnet.SegmenterError, match="no segmenter"):
        train_segmenter(items, tmp_path / "x", 1, 1, 0.0, 0, progress=False, init=tmp_path / "no")


def test_tables_rendered_by_two_workers_are_those_of_one(tmp_path, monkeypatch):
    monkeypatch.setattr(training, "CHUNK", 1)
    one = training.render_tables(tmp_path / "one", 2, progress=False, mixed=1)
    two = training.render_tables(tmp_path / "two", 2, progress=False, workers=2, mixed=1)
    assert [p.name for p in one] == [p.name for p in two] and len(one) == 3
    assert [p.name.split("_")[0] for p in one] == ["tables", "tables", "mixed"]
    for a, b in zip(one, two):
        za, zb = np.load(a), np.load(b)
        for k in ("depth", "inst", "plane"):
            assert np.array_equal(za[k], zb[k], equal_nan=True)
    again = training.render_tables(tmp_path / "two", 2, progress=False, workers=2, mixed=1)
    assert again == two
