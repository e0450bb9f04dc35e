"""The eval measures on a hand-made case whose every number is worked out below."""

import json
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from multigrasp.cli import main
from multigrasp.errors import MultigraspError
from multigrasp.evaluation.config import EvalConfig
from multigrasp.evaluation.evaluate import evaluate
from multigrasp.evaluation.metrics import best_threshold
from multigrasp.evaluation.report import markdown_table
from multigrasp.heatmaps import gaussian_torch
from multigrasp.models.normalise import InputNorm
from multigrasp.recall.recaller import Recaller

S = 64
PEAKS = torch.tensor([[10.0, 10.0], [40.0, 40.0], [5.0, 60.0]])  # (u, v) of channels 0, 1, 2


class FixedPosition(torch.nn.Module):
    """Three fixed heatmaps whatever the input."""

    def forward(self, x):
        return gaussian_torch(PEAKS[None], S).expand(len(x), -1, -1, -1)


class PeakCertainty(torch.nn.Module):
    """Certain (logit +5) when the heatmap peaks at channel 0's or 1's place."""

    def forward(self, x, heat):
        flat = heat.flatten(1).argmax(1)
        u, v = flat % S, flat // S
        sure = ((u == 10) & (v == 10)) | ((u == 40) & (v == 40))
        return torch.where(sure, 5.0, -5.0)


class FixedHand(torch.nn.Module):
    """A 10 x 10 hand at rows 0-9, columns 0-9, 50 mm in front of the reference depth."""

    cfg = SimpleNamespace(region_threshold=0.5)

    def forward(self, x, heat):
        logit = torch.full((len(x), S, S), -10.0)
        logit[:, :10, :10] = 10.0
        return {"region_logit": logit, "depth": torch.full((len(x), S, S), -0.5)}


def _case():
    """Two object images of the training split, three observations."""
    pad = np.full((5, 2), np.nan, np.float32)
    aff_uv = np.stack([pad.copy(), pad.copy()])
    aff_kind = np.full((2, 5), -1, np.int8)
    aff_kind[0, :2], aff_uv[0, :2] = [0, 2], [[10, 11], [41, 40]]  # rim, handle: both recalled
    aff_kind[1, :1], aff_uv[1, :1] = [1], [[30, 30]]  # side: no channel near it
    look_kind = np.full((2, 8), -1, np.int8)
    look_uv = np.full((2, 8, 2), np.nan, np.float32)
    hand_mask = np.zeros((3, S, S), np.uint8)
    hand_mask[:, :10, :5] = 1  # half the predicted region: IoU 50 / 100
    obs_uv = np.array([[12, 10], [40, 44], [30, 30]], np.float32)
    heat = (gaussian_torch(torch.from_numpy(obs_uv)[:, None], S)[:, 0] * 255).round()
    arrays = {
        "split": np.zeros(2, np.uint8),
        "object_type": np.array([0, 1], np.int16),
        "object_depth_mm": np.full((2, S, S), 1000, np.uint16),
        "afforded_kind": aff_kind,
        "afforded_uv": aff_uv,
        "lookalike_kind": look_kind,
        "lookalike_uv": look_uv,
        "view": np.array([0, 0, 1], np.int32),
        "grasp_uv": obs_uv,
        "heatmap": heat.numpy().astype(np.uint8),
        "hand_mask": hand_mask,
        "hand_depth_mm": np.where(hand_mask > 0, 940, 5000).astype(np.uint16),
    }
    info = {
        "grasp_kinds": ["rim", "side", "handle", "knob", "top_handle"],
        "object_types": [{"name": "mug"}, {"name": "cup"}],
        "config": {"crop_px": S, "crop_size_m": 0.32},
    }
    nets = {"position": FixedPosition(), "certainty": PeakCertainty(), "hand": FixedHand()}
    meta = {"norm": InputNorm(), "certainty_threshold": 0.5, "training": {}}
    return Recaller(nets, meta), arrays, info


def test_measures_worked_by_hand():
    recaller, arrays, info = _case()
    res, figs = evaluate(
        recaller,
        "case",
        EvalConfig(tol_px=3.0, grasp_pose=False),
        ("training",),
        False,
        (arrays, info),
    )
    m = res["splits"]["training"]
    # Eq. 2 picks ch0 for (12, 10): 2 px; ch1 for (40, 44): 4 px; for (30, 30) the channel
    # with most overlap is ch1 at (40, 40): 14.142 px
    errs = [2.0, 4.0, np.hypot(10, 10)]
    assert m["position_px"]["mean"] == pytest.approx(np.mean(errs), abs=1e-6)
    assert m["position_px"]["std"] == pytest.approx(np.std(errs), abs=1e-6)
    assert m["position_mm"]["mean"] == pytest.approx(5.0 * np.mean(errs), abs=1e-5)
    assert m["oracle_px"]["mean"] == pytest.approx(np.mean(errs), abs=1e-6)
    # hand: 1000 mm reference - 50 mm = 950 against 940 true -> 10 mm; IoU 50 / 100
    assert m["hand_depth_mm"]["mean"] == pytest.approx(10.0, abs=1e-3)
    assert m["hand_iou"]["mean"] == pytest.approx(0.5)
    # certainty labels (2 px): view 0 -> ch0 (1 px from rim), ch1 (1 px from handle) yes,
    # ch2 no; view 1 -> none. Predictions: ch0, ch1 certain in both views.
    # 6 channels: 3 right in view 0, 1 right in view 1 (ch2) -> 4 / 6 accurate;
    # precision 2 / 4, recall 2 / 2.
    assert m["certainty_accuracy"] == pytest.approx(100 * 4 / 6)
    assert m["certainty_precision"] == pytest.approx(50.0)
    assert m["certainty_recall"] == pytest.approx(100.0)
    # AUC: each of the 2 graspable channels (certain) beats the 2 uncertain ungraspable
    # ones and ties the 2 certain ones: (2 + 2 / 2) / 4
    assert m["certainty_auc"] == pytest.approx(0.75)
    assert m["certainty_positive_rate"] == pytest.approx(100 * 2 / 6)
    # coverage: view 0 both kinds, view 1 none -> 50 %
    assert m["coverage"] == pytest.approx(50.0)
    every = {"coverage": 100.0, "any_channel": 100.0, "n": 1}
    none = {"coverage": 0.0, "any_channel": 0.0, "n": 1}
    assert m["coverage_per_type_kind"] == {
        "cup": {"side": none},
        "mug": {"handle": every, "rim": every},
    }
    # false recalls: no look-alike in this case; 2 of 4 graspable channels on no afforded place
    assert m["false_recalls"] == 0.0
    assert m["off_target_recalls"] == pytest.approx(50.0)
    assert m["channel_purity"]["channel_0"] == {"rim": 1, "none": 1}
    assert m["channel_purity"]["channel_1"] == {"handle": 1, "none": 1}
    assert len(figs["training"]) == 2 and "| position error (px) | training |" in (
        markdown_table(res)
    )
    assert "- training mug: handle 100 (100; n 1), rim 100 (100; n 1)" in markdown_table(res)


def test_the_certainty_label_tolerance_can_be_set_for_the_eval():
    # at 0.5 px no channel is graspable (ch0 and ch1 lie 1 px from their places): only
    # the two uncertain ch2 are right -> 2 / 6; the model's own setting (none: 2 px)
    # gives the 4 / 6 worked out above
    recaller, arrays, info = _case()
    for tol, accuracy, positive in ((0.5, 2 / 6, 0.0), (None, 4 / 6, 2 / 6)):
        cfg = EvalConfig(grasp_pose=False, certainty_tol_px=tol)
        res, _ = evaluate(recaller, "case", cfg, ("training",), False, (arrays, info))
        m = res["splits"]["training"]
        assert m["certainty_accuracy"] == pytest.approx(100 * accuracy)
        assert m["certainty_positive_rate"] == pytest.approx(100 * positive)
        assert m["certainty_tol_px"] == (tol or 2.0)
        assert f"peak within {tol or 2.0} px" in markdown_table(res)
    with pytest.raises(MultigraspError, match="certainty_tol_px"):
        EvalConfig(certainty_tol_px=-1.0)


def test_per_type_labels_scored_when_the_model_has_them():
    # the paper's rule: mug's chosen channels 0 and 2, cup's channel 1. Predictions are
    # ch0, ch1 certain in both views: mug (view 0) right on ch0, wrong on ch1 and ch2;
    # cup (view 1) wrong on ch0, right on ch1 and ch2 -> 3 / 6 accurate, precision 2 / 4,
    # recall 2 / 3
    recaller, arrays, info = _case()
    info["object_types"] = [{"name": "mug", "family": "mugs"}, {"name": "cup", "family": "cups"}]
    recaller.meta["certainty_channels"] = {"mugs": {"channels": [0, 2]}, "cups": {"channels": [1]}}
    res, _ = evaluate(
        recaller, "case", EvalConfig(grasp_pose=False), ("training",), False, (arrays, info)
    )
    pt = res["splits"]["training"]["certainty_vs_per_type_labels"]
    assert pt["accuracy"] == pytest.approx(50.0)
    assert pt["precision"] == pytest.approx(50.0)
    assert pt["recall"] == pytest.approx(100 * 2 / 3)
    assert res["splits"]["training"]["certainty_accuracy"] == pytest.approx(100 * 4 / 6)


def test_best_threshold():
    cert = np.array([0.1, 0.3, 0.6, 0.8, 0.9])
    label = np.array([False, True, True, True, True])
    t, f = best_threshold(cert, label)
    assert 0.1 <= t < 0.3 and f == pytest.approx(100.0)


def test_eval_cli_writes_threshold(tiny_dataset, tmp_path):
    import shutil

    from multigrasp.assets import SHIPPED_MODEL

    model = tmp_path / "model"
    shutil.copytree(SHIPPED_MODEL, model)
    out = tmp_path / "eval"
    args = ["eval", "--data", str(tiny_dataset), "--model", str(model), "--out", str(out)]
    assert main([*args, "--write-threshold", "--quiet"]) == 0
    res = json.loads((out / "eval.json").read_text())
    assert set(res["splits"]) == {"training", "validation"}
    t = json.loads((model / "model.json").read_text())["certainty_threshold"]
    assert t == res["splits"]["training"]["certainty_best_threshold"]
    assert (out / "eval.md").exists() and (out / "eval_validation.png").exists()
    assert Recaller.load(model).threshold == pytest.approx(t)
    # the shipped model is never rewritten: --write-threshold needs --model
    shipped = SHIPPED_MODEL / "model.json"
    before = shipped.read_bytes()
    assert main(["eval", "--data", str(tiny_dataset), "--out", str(out), "--write-threshold"]) == 2
    assert shipped.read_bytes() == before


def test_a_measure_with_nothing_to_count_is_undefined_not_a_score():
    from multigrasp.evaluation.metrics import binary_scores
    from multigrasp.evaluation.report import _pct

    label = np.array([True, False, False, True])
    none = binary_scores(np.zeros(4, bool), label)  # nothing called graspable
    assert none["accuracy"] == 50.0 and none["precision"] is None
    assert none["recall"] == 0.0 and none["f"] is None
    no_pos = binary_scores(np.array([True, False, False, False]), np.zeros(4, bool))
    assert no_pos["precision"] == 0.0 and no_pos["recall"] is None
    assert _pct(None, "no channel called graspable") == "undefined (no channel called graspable)"
