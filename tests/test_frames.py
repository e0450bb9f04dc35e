"""Reading depth files (frames.depth): formats, units, limits, and what is refused."""

import os
import struct

import numpy as np
import pytest
from PIL import Image

from multigrasp.camera import Intrinsics, IntrinsicsError
from multigrasp.frames.depth import FrameError, load_depth


def test_a_device_or_folder_is_not_read_as_a_frame(tmp_path):
    link = tmp_path / "zero.png"
    os.symlink("/dev/zero", link)
    for path in (link, tmp_path):
        with pytest.raises(FrameError, match="not a regular file"):
            load_depth(path)
        with pytest.raises(IntrinsicsError, match="not a regular file"):
            Intrinsics.load(path)
    with pytest.raises(FrameError, match="no such file"):
        load_depth(tmp_path / "none.png")


def test_a_huge_intrinsics_file_is_refused_unread(tmp_path):
    big = tmp_path / "K.json"
    with big.open("wb") as f:  # sparse: 64 MiB claimed, nothing written
        f.truncate(64 * 2**20)
    with pytest.raises(IntrinsicsError, match="more than the"):
        Intrinsics.load(big)


def test_an_npy_whose_header_claims_a_huge_shape_is_refused_before_it_is_mapped(tmp_path):
    path = tmp_path / "huge.npy"
    header = "{'descr': '<f4', 'fortran_order': False, 'shape': (1000000000000, 1000000000), }"
    header += " " * (63 - (10 + len(header)) % 64) + "\n"
    path.write_bytes(b"\x93NUMPY\x01\x00" + struct.pack("<H", len(header)) + header.encode())
    with pytest.raises(FrameError, match="larger than the limit"):
        load_depth(path)
    np.save(tmp_path / "ok.npy", np.full((8, 8), 0.9, np.float32))
    assert load_depth(tmp_path / "ok.npy")[0, 0] == pytest.approx(900.0)


def test_load_depth_formats(tmp_path):
    mm = np.full((40, 50), 800, np.uint16)
    mm[0, 0] = 0
    Image.fromarray(mm).save(tmp_path / "a.png")
    assert load_depth(tmp_path / "a.png")[5, 5] == 800.0
    assert load_depth(tmp_path / "a.png", scale=5000)[5, 5] == pytest.approx(160.0)
    np.save(tmp_path / "m.npy", mm.astype(np.float32) / 1000.0)
    assert load_depth(tmp_path / "m.npy")[5, 5] == pytest.approx(800.0)
    arr = mm.astype(np.float32)
    arr[1, 1] = np.nan
    np.save(tmp_path / "mm.npy", arr)
    d = load_depth(tmp_path / "mm.npy")
    assert d[5, 5] == 800.0 and d[1, 1] == 0.0
    Image.fromarray(mm.astype(np.float32) / 1000.0, mode="F").save(tmp_path / "t.tif")
    assert load_depth(tmp_path / "t.tif")[5, 5] == pytest.approx(800.0)


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda p: Image.new("RGB", (8, 8)).save(p / "x.png"), "RGB image, not depth"),
        (lambda p: (p / "x.png").write_bytes(b"not an image"), "not a readable image"),
        (lambda p: Image.fromarray(np.zeros((8, 8), np.uint16)).save(p / "x.png"), "every pixel"),
        (lambda p: np.save(p / "x.npy", np.array([{"a": 1}], dtype=object)), "plain numeric"),
    ],
)
def test_bad_frames_get_clear_errors(tmp_path, make, match):
    make(tmp_path)
    f = next(tmp_path.iterdir())
    with pytest.raises(FrameError, match=match):
        load_depth(f)


def test_depth_scale_and_unit_mistakes_are_refused(tmp_path):
    mm = np.full((40, 50), 800, np.uint16)
    Image.fromarray(mm).save(tmp_path / "a.png")
    # a millimetre PNG read as metres would put the object 800 m away
    with pytest.raises(FrameError, match="median depth would be 800 m"):
        load_depth(tmp_path / "a.png", scale=1)
    for bad in (0, -5, float("nan")):
        with pytest.raises(FrameError, match="depth scale"):
            load_depth(tmp_path / "a.png", scale=bad)
    np.save(tmp_path / "empty.npy", np.zeros((0,), np.float32))
    with pytest.raises(FrameError, match="2-D image"):
        load_depth(tmp_path / "empty.npy")
    (tmp_path / "truncated.npy").write_bytes(b"")
    with pytest.raises(FrameError, match="not a plain numeric"):
        load_depth(tmp_path / "truncated.npy")


def test_frames_over_the_size_limit_are_refused_before_decoding(tmp_path):
    Image.fromarray(np.full((300, 400), 800, np.uint16)).save(tmp_path / "big.png")
    with pytest.raises(FrameError, match="400x300 pixels is larger than the limit"):
        load_depth(tmp_path / "big.png", max_pixels=100_000)
    np.save(tmp_path / "big.npy", np.full((300, 400), 0.8, np.float32))
    with pytest.raises(FrameError, match="--max-pixels"):
        load_depth(tmp_path / "big.npy", max_pixels=100_000)
    assert load_depth(tmp_path / "big.png").shape == (300, 400)
