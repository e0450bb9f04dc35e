"""Reading depth files: what is not a plain depth file is refused unread, with its name."""

import os
import struct

import numpy as np
import pytest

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
