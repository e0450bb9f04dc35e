"""benchmarks/hand_floor.py on hands made by hand."""

import importlib.util
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

spec = importlib.util.spec_from_file_location("hand_floor", ROOT / "benchmarks/hand_floor.py")
hand_floor = importlib.util.module_from_spec(spec)
spec.loader.exec_module(hand_floor)


def _arrays(depths, masks, views, kinds, uvs):
    return {
        "hand_depth_mm": np.array(depths, np.float32),
        "hand_mask": np.array(masks, np.uint8),
        "view": np.array(views),
        "grasp_kind": np.array(kinds),
        "grasp_uv": np.array(uvs, np.float32),
    }


def test_places_and_their_spread_worked_out_by_hand():
    mask = np.zeros((8, 8), bool)
    mask[2:5, 2:5] = True
    wide = np.zeros((8, 8), bool)
    wide[2:5, 2:7] = True  # two more columns than the others' hand
    d = [np.full((8, 8), z) for z in (600.0, 610.0, 630.0, 600.0, 600.0)]
    a = _arrays(
        d,
        [mask, mask, wide, mask, mask],
        views=[0, 0, 0, 0, 1],  # the last one: another image
        kinds=[1, 1, 1, 2, 1],  # the fourth: another kind
        uvs=[[10, 10], [11, 10], [10, 12], [10, 10], [10, 10]],
    )
    (g,) = hand_floor.places(a, tol_px=3.0)
    assert sorted(g) == [0, 1, 2]
    e = hand_floor.scores(a, [g])
    (kind,) = e
    # each hand against each other one: |600-610|, |600-630|, |610-630|, both ways
    assert sorted(e[kind][1]) == [10, 10, 20, 20, 30, 30]
    # each against the mean of the other two: |600-620|, |610-615|, |630-605|
    assert sorted(e[kind][2]) == [5, 20, 25]
    # flat hands differ by their depth alone: no shape error, the offsets signed
    assert e[kind]["shape"] == [0.0] * 6
    assert sorted(e[kind]["offset"]) == [-30, -20, -10, 10, 20, 30]
    # too far apart to be one place
    a["grasp_uv"][2] = [10, 14]
    (g,) = hand_floor.places(a, tol_px=3.0)
    assert sorted(g) == [0, 1]
