"""What a dataset holds: counts per type, split and grasp kind, rejections, ranges."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np

from multigrasp.data import format as fmt
from multigrasp.synth.config import SynthConfig, object_type


def summarise(root: str | Path) -> dict:
    """Counts per type, split and grasp kind, rejections and depth ranges of a dataset."""
    root = Path(root)
    info = fmt.read_dataset_json(root)
    names = [t["name"] for t in info["object_types"]]
    done = fmt.complete_shards(root, info["num_shards"])
    per_type, per_split, per_kind, rejections = Counter(), Counter(), Counter(), Counter()
    physics, physics_first = Counter(), Counter()
    views = samples = visible = 0
    depth_lo, depth_hi, hand_px = [], [], []
    for i in done:
        a, meta = fmt.read_shard(fmt.shard_path(root, i))
        rejections.update(meta["rejections"])
        physics.update(meta.get("physics", {}))
        physics_first.update(meta.get("physics_first", {}))  # absent in older datasets
        views += len(a["split"])
        samples += len(a["view"])
        visible += int(a["visible"].sum())
        sv = a["split"][a["view"]]
        for t, s in zip(a["object_type"][a["view"]], sv):
            per_type[names[t]] += 1
            per_split["validation" if s else "training"] += 1
        for k in a["grasp_kind"]:
            per_kind[info["grasp_kinds"][k]] += 1
        d = a["object_depth_mm"].astype(np.float32)
        d[d == 0] = np.nan
        if len(d):
            depth_lo.append(np.nanmin(d))
            depth_hi.append(np.nanmax(d))
        hand_px.append(a["hand_mask"].reshape(len(a["view"]), -1).sum(1))
    hp = np.concatenate(hand_px) if hand_px else np.zeros(0)
    attempts = sum(v for k, v in rejections.items())
    accepted = sum(v for k, v in rejections.items() if k.endswith(":ok"))
    return {
        "complete": len(done) == info["num_shards"],
        "shards": {"done": len(done), "total": info["num_shards"]},
        "views": views,
        "observations": samples,
        "observations_per_type": dict(sorted(per_type.items())),
        "observations_per_split": dict(sorted(per_split.items())),
        "observations_per_grasp_kind": dict(sorted(per_kind.items())),
        "grasp_attempts": attempts,
        "grasp_acceptance": accepted / attempts if attempts else 0.0,
        "rejections": {k: v for k, v in sorted(rejections.items()) if not k.endswith(":ok")},
        "object_depth_mm": {
            "min": float(min(depth_lo)) if depth_lo else None,
            "max": float(max(depth_hi)) if depth_hi else None,
        },
        "hand_pixels": {
            "mean": float(hp.mean()) if len(hp) else 0.0,
            "min": int(hp.min()) if len(hp) else 0,
        },
        "contacts_visible_fraction": visible / samples if samples else 0.0,
        **_planned(info, per_type, per_split),
        **({"physics": physics_shares(physics)} if physics else {}),
        **({"physics_first": physics_shares(physics_first)} if physics_first else {}),
    }


def physics_shares(counts: Counter) -> dict:
    """Share (%) of the checked grasps that hold, per kind and per type, and the
    failures by count, from "kind|type|outcome" counts."""
    by_kind, by_type, fails = Counter(), Counter(), Counter()
    held_kind, held_type = Counter(), Counter()
    for key, n in counts.items():
        kind, tname, outcome = key.split("|")
        by_kind[kind] += n
        by_type[tname] += n
        if outcome == "holds":
            held_kind[kind] += n
            held_type[tname] += n
        else:
            fails[outcome] += n
    total = sum(by_kind.values())
    return {
        "checked": total,
        "holds": 100 * sum(held_kind.values()) / total if total else None,
        "holds_per_kind": {k: 100 * held_kind[k] / n for k, n in sorted(by_kind.items())},
        "holds_per_type": {t: 100 * held_type[t] / n for t, n in sorted(by_type.items())},
        "checked_per_kind": dict(sorted(by_kind.items())),
        "failures": dict(sorted(fails.items())),
    }


def _planned(info: dict, per_type: Counter, per_split: Counter) -> dict:
    """What the config planned and the dataset lacks: types whose objects gave no
    observation, and a missing validation split (with how many objects would make one)."""
    try:
        cfg = SynthConfig(**info["config"])
    except (TypeError, ValueError, KeyError):
        return {}  # a config of another version: nothing to compare with
    planned = Counter(object_type(cfg, j) for j in range(cfg.objects))
    out = {"objects_per_type": dict(sorted(planned.items()))}
    out["types_without_observations"] = sorted(t for t in planned if per_type[t] == 0)
    if cfg.split == "type" and not per_split.get("validation"):
        first = next(
            (j for j in range(10 * len(cfg.types)) if object_type(cfg, j) in cfg.val_types), None
        )
        out["no_validation_split"] = (
            f"none of the {cfg.objects} objects is of a validation type "
            f"({', '.join(cfg.val_types)})"
            + ("" if first is None else f"; --objects {first + 1} or more makes one")
        )
    return out


def summary_text(s: dict) -> str:
    """A summary (``summarise``, or ``generate``'s with ``this_run``) as lines to print."""
    lines = [f"observations: {s['observations']} from {s['views']} object images"]
    for key in ("observations_per_split", "observations_per_grasp_kind", "observations_per_type"):
        lines.append(
            f"{key.replace('_', ' ')}: " + ", ".join(f"{k} {v}" for k, v in s[key].items())
        )
    lines.append(
        f"grasp attempts: {s['grasp_attempts']}, accepted {100 * s['grasp_acceptance']:.1f} %"
    )
    if s["rejections"]:
        lines.append("rejections: " + ", ".join(f"{k} {v}" for k, v in s["rejections"].items()))
    if s.get("physics"):
        p = s["physics"]
        lines.append(
            f"physics: {p['holds']:.1f} % of {p['checked']} checked grasps hold; per kind: "
            + ", ".join(f"{k} {v:.0f} %" for k, v in p["holds_per_kind"].items())
            + "; failures: "
            + ", ".join(f"{k} {v}" for k, v in p["failures"].items())
        )
        per_type = p["holds_per_type"].items()
        lines.append("physics per type: " + ", ".join(f"{k} {v:.0f} %" for k, v in per_type))
        f = s.get("physics_first")
        if f and f["checked"] != p["checked"]:  # keep: failed grasps were drawn again
            lines.append(
                f"physics, each observation's first checked grasp: {f['holds']:.1f} % of "
                f"{f['checked']} hold; per kind: "
                + ", ".join(f"{k} {v:.0f} %" for k, v in f["holds_per_kind"].items())
            )
    d = s["object_depth_mm"]
    lines.append(f"object depth range: {d['min']} - {d['max']} mm")
    for t in s.get("types_without_observations", []):
        n = s["objects_per_type"][t]
        lines.append(
            f"warning: {n} {t} object(s) gave no observation: no grasp of theirs was "
            "accepted (the rejections above say why)"
        )
    if s.get("no_validation_split"):
        lines.append(
            f"warning: no validation split: {s['no_validation_split']}; eval will measure "
            "training types only"
        )
    run = s.get("this_run")
    if run and run["seconds"] > 0:
        lines.append(
            f"this run: {run['observations']} observations in {run['seconds']:.1f} s "
            f"({run['observations'] / run['seconds']:.1f} / s, {run['workers']} workers)"
        )
    return "\n".join(lines)
