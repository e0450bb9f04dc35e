"""Training pipeline: model directory, exact resume, distributed ranks, clear errors."""

import json
import os
import re
import socket
import subprocess
import sys

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from multigrasp.errors import MultigraspError
from multigrasp.heatmaps import near_labels, shifted
from multigrasp.models.io import ModelError, load_model_dir, save_model_dir
from multigrasp.training.config import TrainConfig
from multigrasp.training.log import summary_text
from multigrasp.training.loop import train


def _cfg(data, out, **kw):
    base = dict(
        data=str(data),
        out=str(out),
        position_steps=4,
        hand_steps=2,
        certainty_steps=2,
        pose_steps=2,
        batch_size=8,
        workers=0,
        checkpoint_every=2,
        log_every=1,
        warmup_steps=1,
        wta_warmup_steps=2,
    )
    base.update(kw)
    return TrainConfig(**base)


def test_train_writes_a_loadable_model_dir(tiny_dataset, tmp_path):
    s = train(_cfg(tiny_dataset, tmp_path / "run", certainty_shift_px=4), progress=False)
    assert s["model"] and set(s["stages"]) == {"position", "hand", "certainty", "pose"}
    nets, meta = load_model_dir(tmp_path / "run" / "model")
    assert set(nets) == {"position", "hand", "certainty", "pose"}
    assert meta["channels"] == 3 and meta["certainty_threshold"] == 0.5
    assert len(meta["data"]["sha256"]) == 64 and meta["seed"] == 0
    assert meta["norm"].scale_mm == 100.0
    log = (tmp_path / "run" / "log.csv").read_text().splitlines()
    assert "win_rate_0" in log[0] and "term2" in log[0] and len(log) > 8
    assert "shifted_positive_rate" in log[0]
    assert (tmp_path / "run" / "loss.png").exists()
    assert any((tmp_path / "run" / "tensorboard").iterdir())
    x = torch.zeros(1, 1, 64, 64)
    assert nets["position"](x).shape == (1, 3, 64, 64)


def test_resume_after_a_stop_equals_an_uninterrupted_run(tiny_dataset, tmp_path):
    a = train(_cfg(tiny_dataset, tmp_path / "a"), only="position", progress=False)
    b1 = train(_cfg(tiny_dataset, tmp_path / "b"), only="position", progress=False, stop_after=3)
    assert b1["stages"]["position"]["stopped_early"]
    assert not (tmp_path / "b" / "checkpoints" / "position-final.safetensors").exists()
    b2 = train(_cfg(tiny_dataset, tmp_path / "b"), only="position", progress=False, resume=True)
    assert b2["stages"]["position"]["resumed_from"] == 3
    assert b2["stages"]["position"]["weights_sha256"] == a["stages"]["position"]["weights_sha256"]
    wa = load_file(str(tmp_path / "a" / "checkpoints" / "position-final.safetensors"))
    wb = load_file(str(tmp_path / "b" / "checkpoints" / "position-final.safetensors"))
    assert all(torch.equal(wa[k], wb[k]) for k in wa)  # optimiser state included


def test_run_directory_guards(tiny_dataset, tmp_path):
    train(_cfg(tiny_dataset, tmp_path / "r"), only="position", progress=False)
    with pytest.raises(ValueError, match="--resume"):
        train(_cfg(tiny_dataset, tmp_path / "r"), only="position", progress=False)
    with pytest.raises(ValueError, match=r"other settings \(lr: lr"):
        train(
            _cfg(tiny_dataset, tmp_path / "r", lr=1.0), only="position", resume=True, progress=False
        )
    with pytest.raises(ValueError, match="position network"):
        train(_cfg(tiny_dataset, tmp_path / "fresh"), only="hand", progress=False)


def test_a_run_started_before_a_setting_existed_resumes_with_its_old_value(tiny_dataset, tmp_path):
    import json

    run = tmp_path / "r"
    train(_cfg(tiny_dataset, run), only="position", progress=False, stop_after=2)
    old = json.loads((run / "config.json").read_text())
    del old["hand_depth_loss"]  # as a run started before psi's L1 term was written
    (run / "config.json").write_text(json.dumps(old))
    with pytest.raises(ValueError, match="hand_depth_loss 'eq3' then, 'l1' now"):
        train(_cfg(tiny_dataset, run), only="position", resume=True, progress=False)
    cfg = _cfg(tiny_dataset, run, hand_depth_loss="eq3")
    assert (
        train(cfg, only="position", resume=True, progress=False)["stages"]["position"][
            "resumed_from"
        ]
        == 2
    )


def test_checkpoints_are_one_file_and_a_damaged_one_is_named(tiny_dataset, tmp_path):
    from multigrasp.training.checkpoint import CheckpointError

    train(_cfg(tiny_dataset, tmp_path / "r"), only="position", progress=False, stop_after=3)
    ckpts = sorted(p.name for p in (tmp_path / "r" / "checkpoints").iterdir())
    assert ckpts == ["position-last.safetensors"]  # weights, optimiser and step together
    last = tmp_path / "r" / "checkpoints" / "position-last.safetensors"
    last.write_bytes(last.read_bytes()[:1000])  # killed mid-copy by something else
    with pytest.raises(CheckpointError, match=r"position-last\.safetensors is not a readable"):
        train(_cfg(tiny_dataset, tmp_path / "r"), only="position", resume=True, progress=False)


def test_a_diverging_run_stops_with_a_message_not_a_traceback(tiny_dataset, tmp_path):
    from multigrasp.training.loop import TrainingError

    with pytest.raises(TrainingError, match=r"position loss became nan at step \d+; the run"):
        train(_cfg(tiny_dataset, tmp_path / "r", lr=1e30), only="position", progress=False)


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"position_steps": -1}, "position_steps"),
        ({"batch_size": 0}, "batch_size"),
        ({"lr": float("nan")}, "lr must be"),
        ({"binary_threshold": 1.5}, "binary_threshold"),
        ({"precision": "fp16"}, "precision must be one of auto, fp32, bf16"),
        ({"hand_depth_loss": "l2"}, "hand_depth_loss must be one of eq3, l1"),
    ],
)
def test_impossible_settings_are_refused(tiny_dataset, tmp_path, kw, match):
    with pytest.raises(ValueError, match=match):
        _cfg(tiny_dataset, tmp_path / "r", **kw)


def test_a_moved_run_directory_resumes(tiny_dataset, tmp_path):
    a = train(_cfg(tiny_dataset, tmp_path / "a"), only="position", progress=False)
    train(_cfg(tiny_dataset, tmp_path / "b"), only="position", progress=False, stop_after=3)
    (tmp_path / "b").rename(tmp_path / "moved")
    # resumed elsewhere with a data-loading process: the same batches, the same weights
    moved = _cfg(tiny_dataset, tmp_path / "moved", workers=1)
    b = train(moved, only="position", progress=False, resume=True)
    assert b["stages"]["position"]["resumed_from"] == 3
    assert b["stages"]["position"]["weights_sha256"] == a["stages"]["position"]["weights_sha256"]


def test_model_dir_errors(tmp_path, tiny_dataset):
    with pytest.raises(ModelError, match="not a model directory"):
        load_model_dir(tmp_path)
    train(_cfg(tiny_dataset, tmp_path / "run"), progress=False)
    model = tmp_path / "run" / "model"
    meta = json.loads((model / "model.json").read_text())
    meta["version"] = 99
    (model / "model.json").write_text(json.dumps(meta))
    with pytest.raises(ModelError, match="version 99"):
        load_model_dir(model)
    meta["version"] = 1
    (model / "model.json").write_text(json.dumps(meta))
    (model / "model.safetensors").write_bytes(b"garbage")
    with pytest.raises(ModelError, match="safetensors"):
        load_model_dir(model)


def test_certainty_labels_by_peak_distance():
    peaks = torch.tensor([[[10.0, 10.0], [30.0, 30.0], [50.0, 5.0]]])
    afforded = torch.tensor([[[11.0, 11.0], [0.0, 0.0]]])
    ok = torch.tensor([[True, False]])  # the second afforded slot is padding
    assert near_labels(peaks, afforded, ok, 2.0).tolist() == [[1.0, 0.0, 0.0]]


def test_per_type_certainty_labels_are_chosen_per_family(tiny_dataset, tmp_path):
    # the paper's Sec. 2.3 rule: channels chosen in advance for each object family
    cfg = _cfg(tiny_dataset, tmp_path / "run", certainty_labels="per_type", certainty_extra=False)
    train(cfg, progress=False)
    _, meta = load_model_dir(tmp_path / "run" / "model")
    info = json.loads((tiny_dataset / "dataset.json").read_text())
    families = {t["family"] for t in info["object_types"]}
    chosen = meta["certainty_channels"]
    assert set(chosen) == families and any(f["images"] for f in chosen.values())
    for f in chosen.values():
        rate = f["hit_rate"]
        assert len(rate) == 3 and all(0 <= r <= 1 for r in rate)
        want = {c for c, r in enumerate(rate) if r >= 0.5} | {max(range(3), key=rate.__getitem__)}
        assert set(f["channels"]) == (want if f["images"] else set())
    with pytest.raises(ValueError, match="certainty_labels"):
        train(_cfg(tiny_dataset, tmp_path / "bad", certainty_labels="manual"), progress=False)


@pytest.mark.slow
def test_init_starts_every_network_from_a_model(tiny_dataset, tmp_path):
    a = train(_cfg(tiny_dataset, tmp_path / "a"), progress=False)
    # learning rate 0: the fine-tuned networks keep exactly the weights they started from
    b = train(_cfg(tiny_dataset, tmp_path / "b", init=a["model"], lr=0.0), progress=False)
    for stage in ("position", "hand", "certainty"):
        assert b["stages"][stage]["weights_sha256"] == a["stages"][stage]["weights_sha256"]
    for stage in ("position", "hand", "certainty"):
        assert b["stages"][stage]["began"] == "from the --init model's weights"

    def changed(name, **change):  # network ``name`` alone from a, its config changed
        net = TrainConfig(data="", out="").network(name) | change
        run = _cfg(tiny_dataset, tmp_path / name, init=a["model"], lr=0.0, **{name: net})
        return train(run, only=name, progress=False)

    # a network whose config differs from the --init model's starts from scratch, and says so
    c = changed("position", channels=2)
    assert c["stages"]["position"]["began"].startswith("from scratch: its config differs")
    assert c["stages"]["position"]["weights_sha256"] != a["stages"]["position"]["weights_sha256"]
    assert "trained from scratch" in summary_text(c)
    # a config that changes no weight (psi at the crop's full size) fine-tunes from them
    d = changed("hand", stride=1)["stages"]["hand"]
    assert d["began"].endswith("(its config differs: stride 2 -> 1)")
    assert d["weights_sha256"] == a["stages"]["hand"]["weights_sha256"]


def test_only_one_network_on_an_init_model_adds_it(tiny_dataset, tmp_path):
    # a model made before the pose network: train that alone on top of it
    a = train(_cfg(tiny_dataset, tmp_path / "a"), progress=False)
    old, meta_a = load_model_dir(a["model"])
    del old["pose"]
    info = {k: v for k, v in meta_a.items() if k not in ("networks", "format", "version")}
    save_model_dir(
        tmp_path / "old",
        old,
        {**info, "norm": meta_a["norm"].to_dict(), "certainty_threshold": 0.37},
    )
    b = train(
        _cfg(tiny_dataset, tmp_path / "b", init=str(tmp_path / "old")), only="pose", progress=False
    )
    assert list(b["stages"]) == ["pose"]
    nets, meta = load_model_dir(b["model"])
    assert set(nets) == {"position", "hand", "certainty", "pose"}
    assert meta["copied_from_init"] == ["position", "hand", "certainty"]
    assert meta["certainty_threshold"] == 0.37  # chosen for the copied certainty network
    assert meta["init_model"]["data"] == meta_a["data"]
    for n in ("position", "hand", "certainty"):
        a_sd, b_sd = old[n].state_dict(), nets[n].state_dict()
        assert all(torch.equal(a_sd[k], b_sd[k]) for k in a_sd)


def test_shift_heatmaps_moves_peaks_and_fills_zeros():
    h = torch.zeros(2, 6, 6)
    h[0, 2, 3] = 1.0  # (u, v) = (3, 2)
    h[1, 0, 0] = 1.0
    out = shifted(h, torch.tensor([[1, -2], [-1, 0]]))
    assert torch.nonzero(out[0]).tolist() == [[0, 4]]  # (u, v) = (4, 0)
    assert out[1].sum() == 0  # moved out of the image


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_two_cpu_ranks_end_with_identical_weights(tiny_dataset, tmp_path):
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    cmd = [
        sys.executable,
        "-m",
        "torch.distributed.run",
        "--nproc_per_node",
        "2",
        "--master_port",
        str(_free_port()),
        "-m",
        "multigrasp",
        "train",
        "--data",
        str(tiny_dataset),
        "--out",
        str(tmp_path / "ddp"),
        "--steps",
        "3",
        "--batch-size",
        "8",
        "--workers",
        "0",
        "--only",
        "position",
        "--quiet",
        "--device",
        "cpu",
    ]
    out = subprocess.run(cmd, check=False, capture_output=True, text=True, env=env, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    # torchrun prefixes each rank's lines, but two ranks' output can meet on one line
    # (one rank's last message without its newline yet): find every rank's hash
    pattern = r"\[rank (\d+)\](?:(?!\[rank)[^\n])*?weights ([0-9a-f]{16})"
    hashes = dict(re.findall(pattern, out.stdout))
    assert len(hashes) == 2 and len(set(hashes.values())) == 1, out.stdout


def test_bf16_autocast_trains_to_the_same_place_as_fp32(tiny_dataset, tmp_path):
    """The same few steps under bf16 autocast: a finite loss that falls as fp32's does,
    and different weights (the option is not a no-op)."""
    import csv

    runs = {}
    for p in ("fp32", "bf16"):
        cfg = _cfg(tiny_dataset, tmp_path / p, precision=p, position_steps=30, log_every=10)
        runs[p] = train(cfg, only="position", progress=False)
        rows = list(csv.DictReader((tmp_path / p / "log.csv").open()))
        runs[p] = [float(r["loss"]) for r in rows if r["stage"] == "position"]
    assert all(np.isfinite(runs["bf16"])) and runs["bf16"][-1] < runs["bf16"][0]
    assert runs["bf16"] != runs["fp32"]
    assert abs(runs["bf16"][-1] - runs["fp32"][-1]) < 0.5 * runs["fp32"][0]
    # every network's stage runs under it (the pose loss's hand geometry stays float32)
    from multigrasp.models.io import load_model_dir

    train(_cfg(tiny_dataset, tmp_path / "all", precision="bf16"), progress=False)
    nets, _ = load_model_dir(tmp_path / "all" / "model")
    assert set(nets) >= {"position", "hand", "certainty", "pose"}
    assert json.loads((tmp_path / "all" / "config.json").read_text())["precision"] == "bf16"


def test_the_declared_samples_are_what_the_datasets_give(tiny_dataset):
    # GraspDataset gives an Observation and TrainItems a TrainSample: exactly the keys
    # the declarations name, so the two stay the one description of a sample
    from multigrasp.data.dataset import GraspDataset, Observation
    from multigrasp.models.normalise import InputNorm
    from multigrasp.training.data import TrainItems, TrainSample

    ds = GraspDataset(tiny_dataset, "training", augment=True)
    assert set(ds[0]) == set(Observation.__annotations__)
    items = TrainItems(ds, InputNorm())
    assert set(items[(0, 0)]) == set(TrainSample.__annotations__)
    # each network gets the keys its stage reads, with the values of the full sample
    from multigrasp.training.data import POSE_FIELDS
    from multigrasp.training.stages import STAGES

    assert set(TrainSample.__optional_keys__) == POSE_FIELDS
    full = items[(1, 3)]
    for stage in STAGES.values():
        lean = items.for_stage(stage)[(1, 3)]
        assert set(lean) == stage.reads and stage.reads < set(full)
        assert all(np.array_equal(lean[k], full[k]) for k in lean), stage.name
    assert POSE_FIELDS <= STAGES["pose"].reads and not POSE_FIELDS & STAGES["hand"].reads
    # a batch asked at once (as the DataLoader asks) is its items made one by one
    keys = [(i, 2) for i in range(len(items))]
    for one, many in zip([items[k] for k in keys], items.__getitems__(keys)):
        assert set(one) == set(many) and all(np.array_equal(one[k], many[k]) for k in one)
    # and the loop's collate gives what torch's default_collate gives
    from torch.utils.data import default_collate

    from multigrasp.training.data import collate

    for view in (items, items.for_stage(STAGES["pose"])):
        batch = view.__getitems__(keys[:5])
        ours, torchs = collate(batch), default_collate(batch)
        assert set(ours) == set(torchs)
        for k, v in torchs.items():
            assert ours[k].dtype == v.dtype and torch.equal(ours[k], v), k
    with pytest.raises(MultigraspError, match="no training field"):
        items.select({"x", "depth"})


def test_auto_precision_is_bf16_only_where_the_device_computes_it(monkeypatch):
    from multigrasp.training import loop

    cpu = torch.device("cpu")
    assert loop.precision("fp32", cpu) == "fp32" and loop.precision("bf16", cpu) == "bf16"
    monkeypatch.setattr(loop, "_cpu_flags", lambda: frozenset({"avx2", "avx512f", "avx512_bf16"}))
    assert loop.precision("auto", cpu) == "bf16"
    monkeypatch.setattr(loop, "_cpu_flags", lambda: frozenset({"amx_bf16"}))
    assert loop.precision("auto", cpu) == "bf16"
    monkeypatch.setattr(loop, "_cpu_flags", lambda: frozenset({"avx2", "avx512f"}))
    assert loop.precision("auto", cpu) == "fp32"
