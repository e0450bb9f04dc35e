"""Shared fixtures: a tiny synthetic dataset made once per test session."""

from pathlib import Path

import pytest

from multigrasp.synth.config import SynthConfig
from multigrasp.synth.generate import generate

REALDATA = Path(__file__).resolve().parents[2] / "shared" / "realdata"


@pytest.fixture(scope="session")
def tiny_cfg() -> SynthConfig:
    # one cup with a handle, one without, one teapot: every grasp kind but top_handle
    return SynthConfig(
        objects=3,
        seed=7,
        types=("cylinder_mug", "straight_cup", "kettle"),
        val_types=("kettle",),
        objects_per_shard=2,
    )


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory, tiny_cfg) -> Path:
    root = tmp_path_factory.mktemp("tiny")
    generate(tiny_cfg, root, workers=1, progress=False)
    return root
