"""multigrasp bench: the numbers it reports hang together (no timing is asserted)."""

import json

import pytest

from multigrasp.cli import main
from multigrasp.evaluation import bench


def test_bench_recall_only(tmp_path):
    out = tmp_path / "bench.json"
    args = ["bench", "--frames", "3", "--no-onnx", "--recall-only", "--threads", "2"]
    assert main([*args, "--out", str(out)]) == 0
    res = json.loads(out.read_text())
    t = res["recall"]["torch, 2 thread(s)"]
    assert t["whole_frame"]["n"] == 3 and t["stream_fps"] > 0
    assert set(t["stage_ms"]) >= {"crop", "position", "certainty", "hand", "to_frame", "total"}
    # the floor is the networks' FLOPs over the measured matmul rate
    g = res["network_gflop"]
    flop = g["position"] + 3 * g["certainty"] + t["graspable_per_frame"] * g["hand"]
    rate = res["matmul_gflops"]["2"]
    assert t["compute_floor_ms"] == pytest.approx(flop / rate * 1000, rel=1e-6)
    assert res["machine"]["threads"] == 2 and res["peak_rss_mb"] > 0
    assert "GG-CNN" in bench.report(res)


def test_training_step_speed_is_measured():
    t = bench.time_training(threads=1, batch=2, steps=1)
    assert set(t) == {"position", "hand", "certainty"}
    assert all(v["samples_per_s"] > 0 for v in t.values())
