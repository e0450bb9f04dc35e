"""models.segmenter: the splitter network and its file."""

import pytest
import torch
from safetensors.torch import save_file

from multigrasp.frames import segmenter as seg
from multigrasp.models import segmenter as segnet


def test_a_saved_segmenter_loads_and_bad_files_are_refused(tmp_path):
    net = segnet.SegmenterNet(segnet.SegmenterConfig(widths=(4, 8)))
    path = segnet.save_segmenter(tmp_path / "s.safetensors", net, {"steps": 1})
    x = torch.randn(1, segnet.INPUTS, 20, 24)
    loaded = seg.load_segmenter(path)
    with torch.inference_mode():  # loaded in inference form: batch norm folded
        assert torch.allclose(loaded.net(x), net.eval()(x), atol=1e-4)
    with pytest.raises(segnet.SegmenterError, match="no segmenter"):
        seg.load_segmenter(tmp_path / "none.safetensors")
    bad = tmp_path / "bad.safetensors"
    bad.write_bytes(b"not a safetensors file")
    with pytest.raises(segnet.SegmenterError, match="not a readable segmenter"):
        seg.load_segmenter(bad)
    other = tmp_path / "other.safetensors"
    save_file({"w": torch.zeros(2)}, str(other), metadata={"format": "something-else"})
    with pytest.raises(segnet.SegmenterError, match="not a version-1"):
        seg.load_segmenter(other)
