"""``multigrasp synth``: make a synthetic dataset."""

from __future__ import annotations

from pathlib import Path

from multigrasp.cli.options import (
    COUNT,
    SHARE,
    WHOLE,
    Interval,
)


def add(sub, fmt) -> None:
    """The ``synth`` subcommand's flags (its defaults from the config dataclasses)."""
    from multigrasp.synth.config import SENSOR_EFFECTS, SynthConfig
    from multigrasp.synth.placements import PLACEMENTS

    syn = SynthConfig()
    s = sub.add_parser(
        "synth", help="generate a synthetic dataset of grasp observations", formatter_class=fmt
    )
    s.add_argument("--out", required=True, type=Path, help="dataset directory")
    s.add_argument(
        "--objects",
        type=COUNT,
        default=syn.objects,
        help=f"object instances ({syn.views} views each)",
    )
    s.add_argument("--seed", type=WHOLE, default=syn.seed, help="same seed, same bytes")
    s.add_argument("--workers", type=COUNT, default=1, help="worker processes")
    s.add_argument("--shard", type=WHOLE, default=0, help="this job's index in an array job")
    s.add_argument("--num-shards", type=COUNT, default=1, help="jobs in the array job")
    s.add_argument("--no-noise", action="store_true", help="noise-free depth (no sensor model)")
    s.add_argument(
        "--sensor-off",
        help="comma-separated sensor effects to switch off: " + ", ".join(SENSOR_EFFECTS),
    )
    s.add_argument("--camera", default=syn.camera, help="kinect_v2, kinect_v1 or realsense")
    for flag, bounds, default, what in [
        ("--distance", (0.3, 4.0), syn.distance_m, "camera-to-object distance (m)"),
        ("--elevation", (0.0, 90.0), syn.elevation_deg, "camera elevation above the table (deg)"),
    ]:
        s.add_argument(
            flag,
            type=Interval(*bounds),
            default=default,
            metavar="LO,HI",
            help=f"{what}, drawn per view (default: {','.join(f'{x:g}' for x in default)})",
        )
    s.add_argument(
        "--grasps-per-view", type=COUNT, default=syn.grasps_per_view, help="observations per image"
    )
    s.add_argument(
        "--split",
        default=syn.split,
        choices=["type", "instance"],
        help="held-out types or instances",
    )
    s.add_argument("--types", help="comma-separated object types to make (default: all)")
    s.add_argument(
        "--type-order",
        default=syn.type_order,
        choices=["families", "catalogue"],
        help="families: objects take the families in turn; catalogue: the types as listed",
    )
    s.add_argument("--val-types", help="comma-separated validation types (split=type)")
    s.add_argument("--backgrounds", type=Path, help="folder of real 16-bit depth PNGs (mm)")
    s.add_argument(
        "--physics",
        default=syn.physics,
        choices=["off", "label", "keep"],
        help="check every grasp in MuJoCo (~0.1 s each): keep (the default) stores only "
        "the grasps that hold, label stores every grasp with its outcome, off checks none",
    )
    s.add_argument(
        "--force-closure",
        action="store_true",
        help="also refuse grasps whose contacts are not in force closure (contact "
        "placements: rim grasps placed off-centre); docs/synthesis.md gives what it changes",
    )
    s.add_argument(
        "--placements",
        default=syn.placements,
        choices=PLACEMENTS,
        help="per_type: every kind drawn from distributions searched on the physics "
        "protocol, on each object type where one was searched (synth/type_placements.json), "
        "else as searched_knobs; searched_knobs: side grasps placed and rim, handle, "
        "top-handle and knob grasps drawn from distributions searched on the physics "
        "protocol per kind, so that they hold; "
        "searched: the same but knobs as contact places them; holding: also rims placed "
        "by hand and top handles as contact places them; contact: the first generator's",
    )
    s.add_argument(
        "--neighbours",
        type=SHARE,
        default=syn.neighbours,
        help="probability that an object gets 1-2 other objects beside it, touching or a "
        "few cm away (their grasp places labelled look-alikes); 0 for none",
    )
    s.add_argument(
        "--items",
        type=SHARE,
        default=syn.items,
        help="probability that an object gets 1-3 loose items beside it, touching or a few "
        "cm away: a vessel lying on its side, a pen, knife or spoon, a ball, a box or bottle "
        "(negatives for the certainty network); 0 for none",
    )
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.set_defaults(func=run)


def run(args) -> int:
    from multigrasp.synth.config import SynthConfig
    from multigrasp.synth.generate import generate
    from multigrasp.synth.summary import summary_text

    cfg = SynthConfig(
        objects=args.objects,
        seed=args.seed,
        noise=not args.no_noise,
        sensor_off=tuple(args.sensor_off.split(",")) if args.sensor_off else (),
        camera=args.camera,
        distance_m=tuple(args.distance),
        elevation_deg=tuple(args.elevation),
        grasps_per_view=args.grasps_per_view,
        split=args.split,
        type_order=args.type_order,
        physics=args.physics,
        force_closure=args.force_closure,
        placements=args.placements,
        neighbours=args.neighbours,
        items=args.items,
        backgrounds=str(args.backgrounds) if args.backgrounds else None,
        **({"types": tuple(args.types.split(","))} if args.types else {}),
        **({"val_types": tuple(args.val_types.split(","))} if args.val_types else {}),
    )
    summary = generate(cfg, args.out, args.workers, args.shard, args.num_shards, not args.quiet)
    print(summary_text(summary))
    if not summary["complete"]:
        done = summary["shards"]
        print(f"{done['done']}/{done['total']} shards exist; summary.json is written when all do")
    return 0
