"""compat: older model directories and datasets read as they were made."""

import json

import pytest

from multigrasp import compat
from multigrasp.models.io import load_model_dir, save_model_dir
from multigrasp.models.normalise import InputNorm
from multigrasp.models.registry import NETWORKS, build, required
from multigrasp.synth.config import SynthConfig


def test_a_model_json_without_the_newer_keys_loads_with_the_old_configs(tmp_path):
    old = {n: build(n, compat.NETWORK_CONFIG.get(n)) for n in NETWORKS}
    save_model_dir(tmp_path, old, {"norm": InputNorm().to_dict(), "certainty_threshold": 0.5})
    mj = tmp_path / "model.json"
    meta = json.loads(mj.read_text())
    for name, keys in compat.NETWORK_CONFIG.items():
        for k in keys:
            del meta["networks"][name][k]
    mj.write_text(json.dumps(meta))

    nets, meta = load_model_dir(tmp_path)  # the pose weights only fit one conv a stage
    assert nets["hand"].cfg.stride == nets["certainty"].cfg.stride == 1
    assert (nets["pose"].cfg.convs, nets["pose"].cfg.frame, nets["pose"].cfg.sees) == (
        1,
        "crop",
        "heatmap",
    )
    assert meta["networks"]["pose"]["convs"] == 1
    # today's defaults differ from every value filled in, or the entry would not be needed
    for name, keys in compat.NETWORK_CONFIG.items():
        now = NETWORKS[name].config().to_dict()
        assert all(now[k] != v for k, v in keys.items()), name


def test_the_networks_added_later_are_the_optional_ones():
    assert set(required()) == set(NETWORKS) - set(compat.NETWORKS_ADDED)


@pytest.mark.parametrize("field", sorted(compat.DATASET_CONFIG))
def test_a_dataset_config_without_a_field_reads_as_it_was_made(field):
    made = SynthConfig.from_dict({"objects": 3})
    assert getattr(made, field) == compat.DATASET_CONFIG[field]
