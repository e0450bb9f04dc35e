"""The numbers of the README's results table and of docs/evaluation.md's current ones are
those of the JSON files in docs/results."""

import json
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# (words that start the table row, results file, key paths, digits): each value formatted
# to its digits must stand in that row
ROWS = [
    (
        "held-out types: grasp position error",
        "eval_h160t.json",
        ["splits.validation.position_px.mean"],
        2,
    ),
    (
        "held-out types: hand depth error",
        "eval_h160t.json",
        ["splits.validation.hand_depth_mm.mean"],
        1,
    ),
    (
        "held-out types: certainty accuracy / precision",
        "eval_h160t.json",
        ["splits.validation.certainty_accuracy", "splits.validation.certainty_precision"],
        1,
    ),
    ("held-out types: grasp kinds recalled", "eval_h160t.json", ["splits.validation.coverage"], 1),
    (
        "held-out types: graspable channels on a look-alike",
        "eval_h160t.json",
        ["splits.validation.false_recalls"],
        1,
    ),
    ("tables of 2-6 objects: objects found whole", "clutter_seed0.json", ["segmented_iou_0.8"], 1),
    (
        "tables of 2-6 objects: kinds recalled",
        "clutter_seed0.json",
        ["coverage", "coverage_alone"],
        1,
    ),
    (
        "real frames: labelled objects found whole",
        "eval_real.json",
        ["totals.found_whole", "totals.objects_scored"],
        0,
    ),
    (
        "real frames: visible handles recalled",
        "eval_real.json",
        ["totals.handles_recalled", "totals.handles_visible"],
        0,
    ),
    (
        "real frames: hands through the support",
        "eval_real.json",
        ["totals.labelled_through_table", "totals.labelled_graspable_methods"],
        0,
    ),
    (
        "scanned meshes: kinds recalled, position error",
        "eval_scanned.json",
        ["overall.coverage", "overall.nearest_channel_mm.mean"],
        1,
    ),
]


def _get(d, path):
    for k in re.split(r"\.(?![0-9])", path):  # "segmented_iou_0.8" is one key
        d = d[k]
    return d


def test_every_number_of_the_readme_table_is_its_results_file():
    readme = (ROOT / "README.md").read_text().splitlines()
    for words, name, paths, digits in ROWS:
        rows = [line for line in readme if line.startswith(f"| {words}")]
        assert len(rows) == 1, f"README has no single row '{words}'"
        data = json.loads((ROOT / "docs" / "results" / name).read_text())
        for path in paths:
            value = f"{_get(data, path):.{digits}f}"
            assert value in rows[0], (words, path, value, rows[0])
        assert f"docs/results/{name}" in rows[0], (words, name)


def test_the_imports_of_the_docs_python_examples_work():
    """Every import line of a ```python example in the README and docs/ imports."""
    docs = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
    lines = []
    for doc in docs:
        for block in re.findall(r"```python\n(.*?)```", doc.read_text(), re.S):
            lines += [ln for ln in block.splitlines() if re.match(r"(from \S+ )?import ", ln)]
    assert lines
    for line in lines:
        exec(line, {})  # our own docs' import lines, nothing else


# docs/evaluation.md's real-frame table: its "now" column, row by row, from the totals
EVAL_REAL_ROWS = {
    "labelled objects found whole": ("found_whole", "objects_scored"),
    "merged with another labelled object": ("merged",),
    "visible handles recalled": ("handles_recalled", "handles_visible"),
    "bodies with a graspable method": ("bodies_recalled", "objects_scored"),
    "graspable methods of labelled objects off their object": (
        "off_object",
        "labelled_graspable_methods",
    ),
    "... point more than 20 mm behind the seen surface": ("labelled_point_behind_surface",),
    "... wrist or pre-grasp inside the seen surface": ("labelled_wrist_inside_surface",),
    "... hand through the support plane": ("labelled_through_table",),
    "graspable methods of every object found failing a 3-D check": (
        "failing_3d",
        "graspable_methods",
    ),
}


def test_the_real_frame_table_of_the_evaluation_doc_is_its_results_file():
    totals = json.loads((ROOT / "docs/results/eval_real.json").read_text())["totals"]
    doc = (ROOT / "docs/evaluation.md").read_text().splitlines()
    for words, keys in EVAL_REAL_ROWS.items():
        rows = [line for line in doc if line.startswith(f"| {words} |")]
        assert len(rows) == 1, words
        now = rows[0].rstrip(" |").rsplit("|", 1)[1].strip()
        assert now == " of ".join(str(totals[k]) for k in keys), (words, now)


def test_the_clutter_numbers_of_the_evaluation_doc_are_its_results_file():
    c = json.loads((ROOT / "docs/results/clutter_seed0.json").read_text())
    doc = " ".join((ROOT / "docs/evaluation.md").read_text().split())
    said = (
        f"{c['segmented_iou_0.8']:.1f} % whole, coverage {c['coverage']:.1f} / "
        f"{c['coverage_alone']:.1f} %"
    )
    assert said in doc, said
