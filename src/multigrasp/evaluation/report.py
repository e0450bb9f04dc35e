"""Reports: the measures as Markdown, beside the paper's Fig. 9 and the project's goals."""

from __future__ import annotations

from pathlib import Path

from multigrasp.evaluation.real import SURFACE_MM
from multigrasp.files import atomic_write_json
from multigrasp.viz import eval_figure, real_frame_figure

# Fig. 9 of the paper (Sec. 4.2), mean (std); accuracy and precision in per cent.
PAPER_FIG9 = {
    "training": {
        "position_px": (0.53, 0.55),
        "hand_depth_mm": (21.7, 10.4),
        "certainty_abs_error": (0.03, 0.13),
        "certainty_accuracy": 97.8,
        "certainty_precision": 99.1,
    },
    "validation": {
        "position_px": (2.04, 1.80),
        "hand_depth_mm": (33.3, 21.1),
        "certainty_abs_error": (0.07, 0.20),
        "certainty_accuracy": 93.8,
        "certainty_precision": 96.5,
    },
}
# The project's goals for a model on held-out types (the paper reaches 2.04 px, 33.3 mm
# of hand depth, certainty 93.8 / 96.5 %).
GOALS = {
    "position_px": 1.0,
    "position_mm": 10.0,
    "hand_depth_mm": 20.0,
    "certainty_accuracy": 95.0,
    "certainty_precision": 97.0,
    "coverage": 95.0,
    "false_recalls": 1.0,
}


def goal_check(m: dict | None) -> dict:
    """Each goal on one split's metrics: value, goal, met."""
    if m is None:
        return {}
    val = {
        "position_px": m["position_px"]["mean"],
        "position_mm": m["position_mm"]["mean"],
        "hand_depth_mm": m["hand_depth_mm"]["mean"],
        "certainty_accuracy": m["certainty_accuracy"],
        "certainty_precision": m["certainty_precision"],
        "coverage": m["coverage"],
        "false_recalls": m["false_recalls"],
    }
    higher = {"certainty_accuracy", "certainty_precision", "coverage"}
    res = {}
    for k, goal in GOALS.items():
        v = val[k]
        met = v is not None and (v >= goal if k in higher else v <= goal)
        res[k] = {"value": v, "goal": goal, "met": bool(met)}
    return res


def _ms(d: dict, digits: int = 2) -> str:
    if d["mean"] is None:
        return "-"
    return f"{d['mean']:.{digits}f} ± {d['std']:.{digits}f}"


def _pct(x, why: str) -> str:
    """A percentage, or why it is undefined."""
    return f"undefined ({why})" if x is None else f"{x:.1f}"


def _fig9_rows(m: dict, p: dict) -> list[tuple[str, str, str]]:
    """(measure, the paper's value, this model's) of one split, Fig. 9's first."""
    return [
        (
            "position error (px)",
            f"{p['position_px'][0]} ± {p['position_px'][1]}",
            _ms(m["position_px"]),
        ),
        ("position error (mm)", "-", _ms(m["position_mm"], 1)),
        (
            "hand depth error (mm)",
            f"{p['hand_depth_mm'][0]} ± {p['hand_depth_mm'][1]}",
            _ms(m["hand_depth_mm"], 1),
        ),
        ("hand region IoU", "-", _ms(m["hand_iou"])),
        (
            f"certainty abs. error (labels: peak within {m.get('certainty_tol_px', '?')} px)",
            f"{p['certainty_abs_error'][0]} ± {p['certainty_abs_error'][1]}",
            _ms(m["certainty_abs_error"]),
        ),
        (
            "certainty accuracy (%)",
            f"{p['certainty_accuracy']}",
            _pct(m["certainty_accuracy"], "no channel"),
        ),
        (
            "certainty precision (%)",
            f"{p['certainty_precision']}",
            _pct(m["certainty_precision"], "no channel called graspable"),
        ),
        (
            "certainty recall / F (%)",
            "-",
            f"{_pct(m['certainty_recall'], 'no graspable label')} / "
            f"{_pct(m['certainty_f'], 'precision or recall undefined')}",
        ),
        (
            "best-F threshold",
            "-",
            f"{m['certainty_best_threshold']:.2f} (F {m['certainty_best_f']:.1f})",
        ),
        (
            "certainty AUC / accuracy of always graspable (%)",
            "-",
            ("-" if m["certainty_auc"] is None else f"{m['certainty_auc']:.3f}")
            + f" / {m['certainty_positive_rate']:.1f}",
        ),
        ("oracle position error (px)", "-", _ms(m["oracle_px"])),
        (
            "mode coverage (%)",
            "-",
            f"{m['coverage']:.1f} (any channel, ignoring "
            f"certainty: {m['coverage_any_channel']:.1f})",
        ),
        ("false recalls on look-alikes (%)", "-", f"{m['false_recalls']:.1f}"),
        ("graspable but on no afforded place (%)", "-", f"{m['off_target_recalls']:.1f}"),
    ]


def markdown_table(results: dict, title: str = "multigrasp eval") -> str:
    """Fig. 9 side by side with the paper, then the measures beyond it."""
    lines = [f"# {title}", "", f"data: `{results['data']}`, threshold {results['threshold']:.2f}"]
    if "validation" not in results["splits"]:
        lines += [
            "",
            "No validation split in this dataset: every number below is on training types "
            "(synthesise more objects, or give --val-types, for held-out types).",
        ]
    lines += ["", "| measure | split | paper | this model |", "|---|---|---|---|"]
    for split, m in results["splits"].items():
        rows = _fig9_rows(m, PAPER_FIG9[split])
        lines += [f"| {a} | {split} | {b} | {c} |" for a, b, c in rows]
    lines += [
        "",
        "## Coverage by type and kind (% by graspable channels; in brackets by any channel)",
        "",
    ]
    for split, m in results["splits"].items():
        for t, kinds in m.get("coverage_per_type_kind", {}).items():
            share = ", ".join(
                f"{k} {e['coverage']:.0f} ({e['any_channel']:.0f}; n {e['n']})"
                for k, e in kinds.items()
            )
            lines.append(f"- {split} {t}: {share}")
    lines += ["", "## Channel purity (object images whose channel peak is on each kind)", ""]
    for split, m in results["splits"].items():
        for ch, counts in m["channel_purity"].items():
            total = sum(counts.values())
            share = ", ".join(
                f"{k} {100 * v / total:.0f} %"
                for k, v in sorted(counts.items(), key=lambda kv: -kv[1])
            )
            lines.append(f"- {split} {ch}: {share}")
    lines += _configuration_lines(results)
    if results.get("goals"):
        lines += [
            "",
            "## Goals (validation split)",
            "",
            "| goal | value | target | met |",
            "|---|---|---|---|",
        ]
        for k, g in results["goals"].items():
            v = "-" if g["value"] is None else f"{g['value']:.2f}"
            lines.append(f"| {k} | {v} | {g['goal']} | {'yes' if g['met'] else 'no'} |")
    return "\n".join(lines) + "\n"


CONFIG_GOALS = {  # medians, except the joints' mean; closure on afforded places
    "wrist_position_mm": 15.0,
    "orientation_deg": 20.0,
    "joint_abs_deg": 10.0,
    "closure_on_place": 85.0,
}


def _configuration_lines(results: dict) -> list[str]:
    """The pose network's table: errors per grasp kind and closure from recall."""
    lines = []
    for split, m in results["splits"].items():
        c = m.get("configuration")
        if not c:
            continue
        lines += [
            "",
            f"## Hand configuration ({split}; medians, joints: mean)",
            "",
            "| kind | n | wrist mm | orientation deg | up to the free azimuth | joints deg "
            "| closure from recall % | from the true grasp % | holds in physics: recalled % "
            "| true % |",
            "|---|---|---|---|---|---|---|---|---|---|",
        ]
        rec, true = c.get("closure_from_recall", {}), c.get("closure_from_true", {})
        prec, ptrue = c.get("physics_recall_holds", {}), c.get("physics_true_holds", {})

        def closure(d, kind=None):
            r = d.get("per_kind", {}).get(kind) if kind else d.get("on_place")
            return "-" if not r or r["accepted"] is None else f"{r['accepted']:.0f} (n {r['n']})"

        for kind, e in [*c["per_kind"].items(), ("all", c)]:
            k = None if kind == "all" else kind
            lines.append(
                f"| {kind} | {e['wrist_position_mm']['n']} "
                f"| {e['wrist_position_mm']['median']:.0f} "
                f"| {e['orientation_deg']['median']:.0f} "
                f"| {e['orientation_sym_deg']['median']:.0f} "
                f"| {e['joint_abs_deg']['mean']:.1f} | {closure(rec, k)} | {closure(true, k)} "
                f"| {closure(prec, k)} | {closure(ptrue, k)} |"
            )
        for what, d in (
            ("Closure from recall", rec),
            ("Physics, recalled", prec),
            ("Physics, true", ptrue),
        ):
            if d.get("failures"):
                fails = ", ".join(f"{k} {v}" for k, v in sorted(d["failures"].items()))
                lines += ["", f"{what} failed: {fails}."]
        lines += [
            "",
            "Goals (medians; joints mean; closure on afforded places): "
            + ", ".join(f"{k} {v}" for k, v in CONFIG_GOALS.items()),
        ]
    return lines


def scanned_table(res: dict) -> str:
    """The scanned-mesh results as Markdown."""
    o = res["overall"]
    lines = [
        "# Scanned meshes (Google Scanned Objects), rendered like the training data",
        "",
        f"{res['views']} views each; a place is recalled when a channel peak is within "
        f"{res['tol_px']} px of it.",
        "",
        "| object | afforded (rule) | coverage % (any channel) | nearest channel px / mm "
        "| certainty of nearest | off-target / on look-alike % |",
        "|---|---|---|---|---|---|",
    ]
    for name, m in res["objects"].items():
        near = "; ".join(
            f"{k} {v['nearest_channel_px']['mean']:.1f} / {v['nearest_channel_mm']['mean']:.0f}"
            for k, v in m["kinds"].items()
        )
        certs = "; ".join(
            f"{k} {v['certainty_of_nearest']['mean']:.2f}" for k, v in m["kinds"].items()
        )
        lines.append(
            f"| {name} | {', '.join(m['afforded'])} | {m['coverage']:.0f} "
            f"({m['coverage_any_channel']:.0f}) "
            f"| {near} | {certs} | {m['off_target_recalls']:.0f} / {m['false_recalls']:.0f} |"
        )
    lines.append(
        f"| **all** | | {o['coverage']:.1f} ({o['coverage_any_channel']:.1f}) | "
        f"{o['nearest_channel_px']['mean']:.2f} ± {o['nearest_channel_px']['std']:.2f} px / "
        f"{o['nearest_channel_mm']['mean']:.1f} mm | | {o['off_target_recalls']:.1f} / "
        f"{o['false_recalls']:.1f} |"
    )
    for name, why in res.get("skipped", {}).items():
        lines.append(f"\nSkipped {name}: {why}")
    return "\n".join(lines) + "\n"


def write_eval(results: dict, figs: dict, out: Path) -> list[Path]:
    """``eval.json``, ``eval.md`` and one figure per split into ``out``."""

    out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out / "eval.json", results)
    (out / "eval.md").write_text(markdown_table(results, f"multigrasp eval of {results['model']}"))
    written = [out / "eval.json", out / "eval.md"]
    for split, recs in figs.items():
        if recs:
            written.append(eval_figure(recs, out / f"eval_{split}.png", f"{split} split"))
    return written


def write_scanned(res: dict, records: list, out: Path) -> list[Path]:
    """``eval_scanned.json``, ``eval_scanned.md`` and a figure into ``out``."""

    out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out / "eval_scanned.json", res)
    (out / "eval_scanned.md").write_text(scanned_table(res))
    fig = eval_figure(records, out / "eval_scanned.png", "scanned meshes")
    return [out / "eval_scanned.json", out / "eval_scanned.md", fig]


def real_table(res: dict) -> str:
    """Markdown: the totals, then one line per labelled object and per failed check."""
    t = res["totals"]
    lines = [
        f"# multigrasp eval --real of {res.get('model', 'a model')}",
        "",
        "| measure | count |",
        "|---|---|",
        f"| frames (failed) | {t['frames']} ({t['frames_failed']}) |",
        f"| labelled objects found whole | {t['found_whole']} of {t['objects_scored']} |",
        f"| merged with another labelled object | {t['merged']} |",
        f"| visible handles recalled | {t['handles_recalled']} of {t['handles_visible']} |",
        f"| bodies with a graspable method | {t['bodies_recalled']} of {t['objects_scored']} |",
        f"| graspable methods of the labelled objects | {t['labelled_graspable_methods']} |",
        f"| ... off their object | {t['off_object']} |",
        f"| ... inventing a handle | {t['invented_handles']} |",
    ]
    for say, key in (
        (f"point > {SURFACE_MM:.0f} mm behind the seen surface", "point_behind_surface"),
        ("wrist or pre-grasp inside or behind the seen surface", "wrist_inside_surface"),
        ("hand through the support plane", "through_table"),
        ("marked not clear by recall (`clear: false`)", "marked_not_clear"),
    ):
        lines.append(f"| ... {say} | {t['labelled_' + key]} |")
    lines += [
        f"| graspable methods of every object found | {t['graspable_methods']} |",
        f"| ... with a point, wrist or hand failing a 3-D check | {t['failing_3d']} |",
        "",
        "| frame | object | found | box cover / IoU | merged with | handle | off |",
        "|---|---|---|---|---|---|---|",
    ]
    for f in res["frames"]:
        for o in f["objects"]:
            state = "whole" if o["whole"] else ("found" if o["found"] else "missed")
            if not o["whole_expected"]:
                state += " (pile or barely seen)"
            handle = "yes" if o["handle_recalled"] else ("no" if o["handle_visible"] else "-")
            lines.append(
                f"| {f['file']} | {o['name']} | {state} | {o['box_cover']:.2f} / "
                f"{o['box_iou']:.2f} | {', '.join(o['merged_with']) or '-'} | {handle} | "
                f"{o['off_object'] or '-'} |"
            )
    bad = [
        (f["file"], m)
        for f in res["frames"]
        for m in f["methods"]
        if m["labelled"] and (m["point_off"] or m["wrist_inside"] or m["through_table"])
    ]
    if bad:
        lines += ["", "Graspable methods of labelled objects that fail a 3-D check:", ""]
        for name, m in bad:
            what = []
            if m["point_off"]:
                behind = m["point_behind_mm"]
                far = "nothing seen near its pixel" if behind is None else f"{behind:.0f} mm"
                what.append(f"point behind the seen surface ({far})")
            if m["wrist_inside"]:
                what.append("wrist or pre-grasp inside or behind the seen surface")
            if m["through_table"]:
                what.append(f"hand {m['below_table_mm']:.0f} mm below the support plane")
            where = f"{name}, object {m['object_id']}, channel {m['channel']}"
            lines.append(f"- {where}: " + "; ".join(what))
    return "\n".join(lines) + "\n"


def write_real(res: dict, records: list, out: Path) -> list[Path]:
    """``eval_real.json``, ``eval_real.md`` and one figure per frame into ``out``."""

    out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out / "eval_real.json", res)
    (out / "eval_real.md").write_text(real_table(res))
    written = [out / "eval_real.json", out / "eval_real.md"]
    figs = out / "real"
    for rec in records:
        stem = rec["file"].replace("/", "__").removesuffix(".png")
        written.append(real_frame_figure(rec, figs / f"{stem}.png"))
    return written
