"""multigrasp bench: the numbers it reports hang together (no timing is asserted)."""

import json

import pytest
import torch

from multigrasp.bench import machine, training
from multigrasp.bench import timing as bench
from multigrasp.cli import main


def test_bench_recall_only(tmp_path):
    out = tmp_path / "bench.json"
    args = ["bench", "--frames", "3", "--no-onnx", "--recall-only", "--threads", "2", "--no-peers"]
    assert main([*args, "--out", str(out)]) == 0
    res = json.loads(out.read_text())
    t = res["recall"]["torch, 2 thread(s)"]
    assert t["whole_frame"]["n"] == 3 and t["stream_fps"] > 0 and t["stream_fps_static_camera"] > 0
    assert 0.0 <= res["other_programs_cpu_share"] <= 1.0
    assert {"crop", "position", "certainty", "hand", "to_frame", "total"}.issubset(t["stage_ms"])
    # the floor is the networks' FLOPs over the measured matmul rate
    g = res["network_gflop"]
    flop = g["position"] + 3 * g["certainty"] + t["graspable_per_frame"] * (g["hand"] + g["pose"])
    rate = res["matmul_gflops"]["2"]
    assert t["compute_floor_ms"] == pytest.approx(flop / rate * 1000, rel=1e-6)
    assert res["machine"]["threads"] == 2 and res["peak_rss_mb"] > 0
    assert "GG-CNN" in bench.report(res)


def test_other_programs_share_of_the_cpu_is_what_they_used():
    # a busy child process is this process's own work: it must not count as others'
    import subprocess
    import sys

    start = machine.cpu_seconds()
    subprocess.run([sys.executable, "-c", "sum(i * i for i in range(3_000_000))"], check=True)
    _, own, _ = machine.cpu_seconds()
    assert own - start[1] > 0.05  # the child's CPU time is counted as ours
    assert machine.others_share(start) <= 1.0


def test_training_step_speed_is_measured():
    t = training.time_training(threads=1, batch=2, steps=1)
    assert set(t) == {"position", "hand", "certainty", "pose"}
    assert all(v["samples_per_s"] > 0 for v in t.values())


def test_the_training_loop_is_timed_with_its_wait_for_data(tiny_dataset):
    t = training.time_training_loop(tiny_dataset, threads=1, batch=4, steps=2)
    assert set(t) == {"position", "hand", "certainty", "pose"}
    for v in t.values():
        assert v["loop_samples_per_s"] > 0 and 0 <= v["waiting_for_data"] < 1
        assert (v["steps"], v["batch"]) == (2, 4)


def test_the_bare_step_is_timed_on_the_loops_own_first_batch(tiny_dataset):
    b = training.first_batch(tiny_dataset, batch=4)
    # every field a stage reads, as the loop's batches have them
    assert len(b["x"]) == 4 and set(training.random_batch(4)) <= set(b)
    assert (b["x"].abs() <= 3).all() and b["has_pose"].dtype == torch.bool
    t = training.time_training(threads=1, steps=1, data=b)
    assert all(v["samples_per_s"] > 0 and v["batch"] == 4 for v in t.values())


def test_the_peers_are_the_published_architectures():
    from multigrasp.bench.peers import peer_networks

    nets = peer_networks()
    ggcnn, x = nets["GG-CNN (Morrison et al. 2018)"]
    with torch.no_grad():
        out = ggcnn(x)
    # four maps at the input's 300 x 300; the paper's 62,420 parameters (conv + heads)
    assert [tuple(o.shape) for o in out] == [(1, 1, 300, 300)] * 4
    assert sum(p.numel() for p in ggcnn.parameters()) == 62_420
    grc, x = nets["GR-ConvNet (Kumra et al. 2020)"]
    with torch.no_grad():
        out = grc(x)
    assert [tuple(o.shape) for o in out] == [(1, 1, 224, 224)] * 4
    assert round(sum(p.numel() for p in grc.parameters()) / 1e6, 1) == 1.9  # "1.9 M"
