"""What a dataset summary says about what its config planned and it lacks."""

from collections import Counter

from multigrasp.synth.config import SynthConfig, object_type
from multigrasp.synth.summary import _planned, summary_text


def test_types_without_observations_and_a_missing_validation_split_are_reported():
    cfg = SynthConfig(objects=5, seed=1)
    types = [object_type(cfg, j) for j in range(5)]
    assert not set(types) & set(cfg.val_types)  # five objects: no held-out type among them
    per_type = Counter({t: 10 for t in types[:-1]})  # the last type gave nothing
    out = _planned({"config": cfg.to_dict()}, per_type, Counter({"training": 40}))
    assert out["types_without_observations"] == [types[-1]]
    first = next(j for j in range(100) if object_type(cfg, j) in cfg.val_types)
    assert f"--objects {first + 1} or more makes one" in out["no_validation_split"]
    # with a validation split and every type observed, nothing to say
    full = Counter({t: 10 for t in types})
    quiet = _planned({"config": cfg.to_dict()}, full, Counter({"training": 40, "validation": 8}))
    assert quiet["types_without_observations"] == [] and "no_validation_split" not in quiet
    text = summary_text(
        {
            "observations": 40,
            "views": 10,
            "observations_per_split": {"training": 40},
            "observations_per_grasp_kind": {},
            "observations_per_type": dict(per_type),
            "grasp_attempts": 50,
            "grasp_acceptance": 0.8,
            "rejections": {},
            "object_depth_mm": {"min": 500.0, "max": 900.0},
            **out,
        }
    )
    assert "gave no observation" in text and "no validation split" in text
