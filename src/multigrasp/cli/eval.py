"""``multigrasp eval``: measure a model."""

from __future__ import annotations

from pathlib import Path

from multigrasp.cli.options import (
    COUNT,
    NON_NEGATIVE,
    POSITIVE,
    WHOLE,
    model_options,
    threads_option,
)
from multigrasp.errors import MultigraspError


def add(sub, fmt) -> None:
    """The ``eval`` subcommand's flags (its defaults from the config dataclasses)."""
    from multigrasp.conventions import HIT_TOL_PX, RECALL_THREADS, SCAN_VIEWS
    from multigrasp.evaluation.config import EvalConfig

    s = sub.add_parser(
        "eval", help="measure a model like the paper's Fig. 9, and more", formatter_class=fmt
    )
    s.add_argument("--data", type=Path, help="dataset directory (multigrasp synth)")
    s.add_argument("--scanned", type=Path, help="folder of scanned-mesh folders to render")
    s.add_argument("--views", type=COUNT, default=SCAN_VIEWS, help="views per scanned mesh")
    s.add_argument(
        "--clutter",
        type=COUNT,
        metavar="SCENES",
        help="also recall on this many synthetic tables of 2-6 objects (clutter.json)",
    )
    s.add_argument("--seed", type=WHOLE, default=0, help="the clutter scenes' seed")
    s.add_argument(
        "--real",
        type=Path,
        metavar="LABELS",
        help="real depth frames labelled by eye: a labels.json, or the folder holding it "
        "(eval_real.json, eval_real.md, one figure per frame)",
    )
    model_options(s)
    s.add_argument("--out", type=Path, default=Path("out/eval"), help="results folder")
    s.add_argument(
        "--tol-px", type=POSITIVE, default=HIT_TOL_PX, help="hit tolerance for coverage (crop px)"
    )
    s.add_argument(
        "--certainty-tol-px",
        type=NON_NEGATIVE,
        metavar="PX",
        help="score the certainty against labels of this tolerance (crop px; default: the "
        "one the model was trained with)",
    )
    s.add_argument("--max-views", type=COUNT, help="object images per split (default all)")
    s.add_argument(
        "--closure-every",
        type=WHOLE,
        default=EvalConfig.closure_every,
        help="closure from recall on every n-th observation (0: off)",
    )
    s.add_argument(
        "--physics",
        action="store_true",
        help="also run the MuJoCo protocol on those (recalled and true configurations)",
    )
    s.add_argument(
        "--write-threshold", action="store_true", help="store the best-F threshold in the model"
    )
    threads_option(s, RECALL_THREADS, "the networks")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.set_defaults(func=run)


def run(args) -> int:
    from multigrasp.evaluation.config import EvalConfig
    from multigrasp.evaluation.evaluate import chosen_threshold, evaluate
    from multigrasp.evaluation.report import (
        markdown_table,
        scanned_table,
        write_eval,
        write_scanned,
    )
    from multigrasp.models.io import set_threshold
    from multigrasp.recall.recaller import Recaller, set_threads

    if args.data is None and args.scanned is None and not args.clutter and args.real is None:
        raise MultigraspError(
            "give --data DATASET, --scanned FOLDER_OF_MESHES, --clutter SCENES and/or --real LABELS"
        )
    if args.write_threshold and args.model is None:
        raise MultigraspError(
            "--write-threshold changes the model it measures: give that model's directory "
            "with --model (the shipped model is never modified)"
        )
    threads = set_threads(args.threads)
    recaller = Recaller.load(
        args.model, backend=args.backend, threads=threads, segmenter=args.segmenter
    )
    out = Path(args.out)
    model = str(args.model) if args.model else "the shipped model"
    if args.scanned is not None:
        from multigrasp.evaluation.scanned import evaluate_scanned

        res, recs = evaluate_scanned(
            recaller, args.scanned, args.views, args.tol_px, not args.quiet
        )
        res["model"] = model
        write_scanned(res, recs, out)
        print(scanned_table(res))
        print(f"wrote {out / 'eval_scanned.json'}, {out / 'eval_scanned.md'} and a figure")
    if args.real is not None:
        from multigrasp.evaluation.real import evaluate_real
        from multigrasp.evaluation.report import real_table, write_real

        res, recs = evaluate_real(recaller, args.real, progress=not args.quiet)
        res["model"] = model
        write_real(res, recs, out)
        print(real_table(res))
        print(f"wrote {out / 'eval_real.json'}, {out / 'eval_real.md'} and {len(recs)} figures")
    if args.clutter:
        from multigrasp.evaluation.clutter import clutter_text, evaluate_clutter
        from multigrasp.files import atomic_write_json

        res = evaluate_clutter(recaller, args.clutter, args.seed, progress=not args.quiet)
        res["model"] = model
        out.mkdir(parents=True, exist_ok=True)
        atomic_write_json(out / "clutter.json", res)
        print(clutter_text(res))
        print(f"wrote {out / 'clutter.json'}")
    if args.data is None:
        return 0
    cfg = EvalConfig(
        tol_px=args.tol_px,
        max_views=args.max_views,
        closure_every=args.closure_every,
        physics=args.physics,
        certainty_tol_px=args.certainty_tol_px,
    )
    results, figs = evaluate(recaller, args.data, cfg, progress=not args.quiet)
    results["model"] = model
    write_eval(results, figs, out)
    print(markdown_table(results, f"multigrasp eval of {results['model']}"))
    if args.write_threshold:
        t, split = chosen_threshold(results)
        path = set_threshold(args.model, t)
        print(f"certainty threshold {t:.2f} (best F on the {split} split) -> {path}")
    print(f"wrote {out / 'eval.json'}, {out / 'eval.md'} and figures")
    return 0
