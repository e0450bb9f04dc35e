"""Shared fixtures: a tiny synthetic dataset made once per test session."""

from pathlib import Path

import pytest

from multigrasp.models.io import build, save_model_dir
from multigrasp.models.normalise import InputNorm
from multigrasp.models.registry import NETWORKS
from multigrasp.synth.config import SynthConfig
from multigrasp.synth.generate import generate
from multigrasp.synth.scene import render_frame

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


@pytest.fixture(scope="session")
def untrained_model(tmp_path_factory):
    # the recall mechanics do not depend on training: an untrained model exercises them
    path = tmp_path_factory.mktemp("model")
    nets = {n: build(n) for n in NETWORKS}
    save_model_dir(
        path, nets, {"norm": InputNorm().to_dict(), "channels": 3, "certainty_threshold": 0.5}
    )
    return path


@pytest.fixture(scope="session")
def mug_frame():
    return render_frame("cylinder_mug", seed=4, distance_m=0.9)
