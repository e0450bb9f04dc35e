"""The certainty ablation: which labels Phi learns from, on one trained position and
hand network (a finished run), measured by ``multigrasp eval``.

    python benchmarks/certainty_labels.py --base RUN --out runs/certainty [--max-views 1200]

Variants (each Phi trained with the base run's steps, batch and seed; only the labels
and extra examples differ):

- ``per_type``: the paper's Sec. 2.3 rule, the channels chosen in advance per object
  family are graspable, the others not; Phi sees phi's channels only.
- ``auto``: a channel is graspable where its peak lies near an afforded place, plus the
  true afforded (1) and look-alike (0) heatmaps (the shipped recipe).
- ``auto_shift``: ``auto`` plus phi's channels moved by up to 10 px, labelled by where
  their peak lands.

Every variant is scored on the geometric truth (is the peak on an afforded place?);
``per_type`` also on its own labels, the paper's measure. Results: OUT/certainty.json,
OUT/certainty.md. Interrupted runs resume.
"""

from __future__ import annotations

import argparse
import json
import shutil
from dataclasses import replace
from pathlib import Path

from multigrasp.evaluation.config import EvalConfig
from multigrasp.evaluation.evaluate import evaluate
from multigrasp.files import atomic_write_json
from multigrasp.recall.recaller import Recaller
from multigrasp.training import TrainConfig, train

VARIANTS = {
    "per_type": {"certainty_labels": "per_type", "certainty_extra": False},
    "auto": {"certainty_labels": "auto", "certainty_extra": True},
    "auto_shift": {"certainty_labels": "auto", "certainty_extra": True, "certainty_shift_px": 10},
}


def run_variant(base: Path, out: Path, name: str) -> Path:
    """Phi of one variant on the base run's position and hand networks -> model dir."""
    run = out / name
    if (run / "model" / "model.json").exists():
        return run / "model"
    (run / "checkpoints").mkdir(parents=True, exist_ok=True)
    for stage in ("position", "hand"):
        for ext in (".safetensors", ".json"):
            src = base / "checkpoints" / f"{stage}-final{ext}"
            shutil.copy(src, run / "checkpoints" / src.name)
    cfg = TrainConfig(**json.loads((base / "config.json").read_text()))
    cfg = replace(cfg, out=str(run), **VARIANTS[name])
    train(cfg, resume=True, progress=True)  # position and hand: "already trained"
    return run / "model"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", type=Path, required=True, help="a finished training run")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    ap.add_argument("--max-views", type=int, default=1200)
    args = ap.parse_args()
    base_cfg = json.loads((args.base / "config.json").read_text())
    res = {"base": str(args.base), "max_views": args.max_views, "variants": {}}
    for name in args.variants:
        model = run_variant(args.base, args.out, name)
        r = Recaller.load(model)
        ev, _ = evaluate(
            r, base_cfg["data"], EvalConfig(max_views=args.max_views, grasp_pose=False)
        )
        res["variants"][name] = {
            split: {
                k: m[k]
                for k in (
                    "certainty_accuracy",
                    "certainty_precision",
                    "certainty_recall",
                    "certainty_f",
                    "certainty_positive_rate",
                    "certainty_auc",
                    "certainty_abs_error",
                    "certainty_vs_per_type_labels",
                    "coverage",
                    "off_target_recalls",
                )
                if k in m
            }
            for split, m in ev["splits"].items()
        }
        if "certainty_channels" in r.meta:
            res["variants"][name]["channels_chosen"] = {
                f: c["channels"] for f, c in r.meta["certainty_channels"].items()
            }
    args.out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(args.out / "certainty.json", res)
    (args.out / "certainty.md").write_text(table(res))
    print(table(res))


def table(res: dict) -> str:
    rows = [
        "| labels | split | accuracy (%) | precision (%) | recall (%) | AUC | "
        "always-graspable accuracy (%) | coverage (%) | on the per-type labels: acc. / prec. |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name, v in res["variants"].items():
        for split in ("training", "validation"):
            m = v.get(split)
            if m is None:
                continue
            pt = m.get("certainty_vs_per_type_labels")
            rows.append(
                f"| {name} | {split} | {m['certainty_accuracy']:.1f} | "
                f"{m['certainty_precision']:.1f} | {m['certainty_recall']:.1f} | "
                f"{m['certainty_auc']:.3f} | "
                f"{m['certainty_positive_rate']:.1f} | {m['coverage']:.1f} | "
                + (f"{pt['accuracy']:.1f} / {pt['precision']:.1f} |" if pt else "- |")
            )
    return "\n".join(rows) + "\n"


if __name__ == "__main__":
    main()
