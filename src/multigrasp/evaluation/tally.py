"""What the evaluation of one split accumulates (``Tally``), and the summary of each
measure it turns into; the closure and physics rates per kind and type."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from multigrasp.evaluation.metrics import (
    auc,
    best_threshold,
    binary_scores,
    mean_std,
    median_mean,
)


@dataclass
class Tally:
    """What one split accumulates: per observation (position, hand, grasp pose) and per
    object image and channel (certainty, coverage, purity, false recalls)."""

    C: int
    kinds: list[str]
    pos_err: list = field(default_factory=list)
    oracle_err: list = field(default_factory=list)
    hand_err: list = field(default_factory=list)
    iou: list = field(default_factory=list)
    pose_err: dict = field(default_factory=lambda: {"recalled": {}, "true": {}})
    config_err: dict = field(default_factory=dict)  # kind -> measure -> values
    closure: dict = field(default_factory=dict)  # eval.json key -> (kind, type, outcome, on place)
    cert: list = field(default_factory=list)
    label: list = field(default_factory=list)
    label_per_type: list = field(default_factory=list)
    coverage: list = field(default_factory=list)
    coverage_any: list = field(default_factory=list)
    per_type: dict = field(default_factory=dict)
    per_kind: dict = field(default_factory=dict)  # (type, kind) -> [(covered, any channel)]
    graspable: int = 0
    on_lookalike: int = 0
    off_target: int = 0
    purity: np.ndarray = None  # (C, kinds + 1) images whose channel peak is on each kind

    def __post_init__(self):
        self.purity = np.zeros((self.C, len(self.kinds) + 1), np.int64)  # last: no kind

    def add_pose_errors(self, key: str, errors: dict | None) -> None:
        for name, val in (errors or {}).items():
            self.pose_err[key].setdefault(name, []).append(val)

    def add_config(self, kind: str, errors: dict) -> None:
        for name, val in errors.items():
            self.config_err.setdefault(kind, {}).setdefault(name, []).append(val)

    def add_closure(self, key: str, kind: str, type_name: str, outcome: str, on_place: bool):
        """One outcome under ``key``, the name its rates get in eval.json."""
        self.closure.setdefault(key, []).append((kind, type_name, outcome, on_place))

    def config_metrics(self) -> dict | None:
        if not self.config_err:
            return None
        every = {}
        for d in self.config_err.values():
            for name, vals in d.items():
                every.setdefault(name, []).extend(vals)
        out = {name: median_mean(v) for name, v in every.items()}
        out["per_kind"] = {
            kind: {name: median_mean(v) for name, v in d.items()}
            for kind, d in sorted(self.config_err.items())
        }
        for key, rows in self.closure.items():
            out[key] = closure_rates(rows)
        return out

    def per_kind_metrics(self) -> dict:
        """type -> kind -> coverage and coverage by any channel (%), and how many images."""
        out = {}
        for (t, k), rows in sorted(self.per_kind.items()):
            hit = np.asarray(rows, bool)
            out.setdefault(t, {})[k] = {
                "coverage": 100 * float(hit[:, 0].mean()),
                "any_channel": 100 * float(hit[:, 1].mean()),
                "n": len(rows),
            }
        return out

    def add_view(self, vm: dict, cert: np.ndarray, type_name: str, per_type_label=None):
        self.cert.append(cert)
        self.label.append(vm["label"])
        if per_type_label is not None:
            self.label_per_type.append(per_type_label)
        if vm["covered"]:
            self.coverage.append(np.mean(vm["covered"]))
            self.coverage_any.append(np.mean(vm["covered_any"]))
            self.per_type.setdefault(type_name, []).append(np.mean(vm["covered"]))
        for (k, _, _), hit, hit_any in zip(vm["nearest"], vm["covered"], vm["covered_any"]):
            self.per_kind.setdefault((type_name, self.kinds[k]), []).append((hit, hit_any))
        for c in range(self.C):
            self.purity[c, vm["channel_kind"][c]] += 1
        self.graspable += int(vm["graspable"].sum())
        self.off_target += vm["off_target"]
        self.on_lookalike += vm["on_lookalike"]

    def metrics(self, views: int, threshold: float, tol_px: float, mm_per_px: float) -> dict:
        cert = np.concatenate(self.cert)
        label = np.concatenate(self.label)
        channel = np.tile(np.arange(self.C), len(self.cert))
        pos_err = np.asarray(self.pos_err)
        t_best, f_best = best_threshold(cert, label)
        names = [*self.kinds, "none"]
        n = self.graspable
        out = {
            "object_images": views,
            "observations": len(self.pos_err),
            "position_px": mean_std(self.pos_err),
            "position_mm": mean_std(pos_err * mm_per_px),
            "position_within_tol": 100 * float(np.mean(pos_err <= tol_px)),
            "oracle_px": mean_std(self.oracle_err),
            "hand_depth_mm": mean_std(self.hand_err),
            "hand_iou": mean_std(self.iou),
            "grasp_pose": {
                f"from_{k}_hand": {name: median_mean(v) for name, v in d.items()}
                for k, d in self.pose_err.items()
            },
            "configuration": self.config_metrics(),
            "certainty_abs_error": mean_std(np.abs(cert - label)),
            "certainty_positive_rate": 100 * float(label.mean()),
            "certainty_auc": auc(cert, label),
            **{f"certainty_{k}": v for k, v in binary_scores(cert > threshold, label).items()},
            "certainty_best_threshold": t_best,
            "certainty_best_f": f_best,
            "coverage": 100 * float(np.mean(self.coverage)) if self.coverage else None,
            "coverage_any_channel": (
                100 * float(np.mean(self.coverage_any)) if self.coverage_any else None
            ),
            "coverage_per_type": {
                k: 100 * float(np.mean(v)) for k, v in sorted(self.per_type.items())
            },
            "coverage_per_type_kind": self.per_kind_metrics(),
            "graspable_channels": n,
            "false_recalls": 100 * self.on_lookalike / n if n else 0.0,
            "off_target_recalls": 100 * self.off_target / n if n else 0.0,
            "channel_purity": {
                f"channel_{c}": {
                    k: int(self.purity[c, i]) for i, k in enumerate(names) if self.purity[c, i]
                }
                for c in range(self.C)
            },
            "certainty_per_channel": {
                f"channel_{c}": binary_scores(cert[channel == c] > threshold, label[channel == c])
                for c in range(self.C)
            },
        }
        if self.label_per_type:
            out["certainty_vs_per_type_labels"] = binary_scores(
                cert > threshold, np.concatenate(self.label_per_type)
            )
        return out


OK = ("accepted", "holds")  # the outcomes that count as success (closure, physics)


def closure_rates(rows) -> dict:
    """Accepted share (%) of (kind, type, outcome, on_place) rows: over all, over the
    methods on their place (the afforded one), per kind and type; failures by count."""

    def rate(sel):
        sel = list(sel)
        return {
            "accepted": 100 * sum(o in OK for o in sel) / len(sel) if sel else None,
            "n": len(sel),
        }

    out = {
        "all": rate(o for *_, o, _ in rows),
        "on_place": rate(o for *_, o, p in rows if p),
        "per_kind": {
            k: rate(o for kk, _, o, p in rows if kk == k and p)
            for k in sorted({r[0] for r in rows})
        },
        "per_type": {
            t: rate(o for _, tt, o, p in rows if tt == t and p)
            for t in sorted({r[1] for r in rows})
        },
    }
    fails: dict[str, int] = {}
    for *_, o, _ in rows:
        if o not in OK:
            fails[o] = fails.get(o, 0) + 1
    out["failures"] = fails
    return out
