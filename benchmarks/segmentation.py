"""Finding objects that touch: instance IoU of ``frames.find_objects`` on rendered scenes.

    python benchmarks/segmentation.py [--scenes 40] [--seed 0] [--segmenter auto|off|FILE]
        [--out FILE]

Each scene: one object alone, or two objects of random types touching at a random
bearing (one partly in front of the other, or side by side), seen from a random
azimuth, elevation 30-60 degrees and 0.7-1.2 m, with the sensor model. Reports the share
of objects found with IoU >= 0.8 (the best-matching mask), over-splits of single objects,
and the mean IoU, for single objects and for pairs. ``--segmenter``: how touching
objects are told apart, as ``multigrasp recall --segmenter`` (auto: the shipped model's
segmenter; off: the geometric split).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from multigrasp.assets import SHIPPED_MODEL
from multigrasp.files import atomic_write_json
from multigrasp.frames.objects import find_objects
from multigrasp.frames.segmenter import choose_segmenter
from multigrasp.synth.catalogue import TYPES, make_object
from multigrasp.synth.scene import render_group


def _iou(a, b) -> float:
    return float((a & b).sum() / max((a | b).sum(), 1))


def scene(rng, pair: bool, segmenter=None):
    names = list(TYPES)
    a, b = rng.choice(names, 2)
    az, el, dist = rng.uniform(0, 360), rng.uniform(30, 60), rng.uniform(0.7, 1.2)
    place = [(str(a), (0.0, 0.0), float(rng.uniform(0, 2 * np.pi)))]
    if pair:  # radii from a draw of each type: their bodies touch (handles may overlap)
        ra = make_object(str(a), np.random.default_rng(1)).radius
        rb = make_object(str(b), np.random.default_rng(2)).radius
        bearing = rng.uniform(0, 2 * np.pi)
        r = 1.02 * (ra + rb)
        place.append(
            (str(b), (r * np.cos(bearing), r * np.sin(bearing)), float(rng.uniform(0, 2 * np.pi)))
        )
    depth, K, _, _, inst = render_group(
        place, int(rng.integers(1 << 30)), distance_m=dist, elevation_deg=el, azimuth_deg=az
    )
    masks = find_objects(depth.astype(np.float32), K, segmenter=segmenter)
    ious = [max([_iou(m, inst == i + 1) for m in masks] or [0.0]) for i in range(len(place))]
    return len(masks), ious


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenes", type=int, default=40, help="of each kind (single, pair)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--segmenter", default="auto", help="auto, off or a segmenter file")
    p.add_argument("--out")
    args = p.parse_args()
    segmenter = choose_segmenter(SHIPPED_MODEL, args.segmenter)
    rng = np.random.default_rng(args.seed)
    out = {}
    for kind in ("single", "pair"):
        found, ious, counts = [], [], []
        for _ in range(args.scenes):
            n, iou = scene(rng, kind == "pair", segmenter)
            counts.append(n)
            ious += iou
            found += [x >= 0.8 for x in iou]
        out[kind] = {
            "objects": len(found),
            "found_iou_0.8": 100 * float(np.mean(found)),
            "mean_iou": float(np.mean(ious)),
            "masks_per_scene": float(np.mean(counts)),
            "scenes_with_more_masks_than_objects": int(
                sum(c > (2 if kind == "pair" else 1) for c in counts)
            ),
        }
    out["segmenter"] = "off" if segmenter is None else segmenter.name
    print(json.dumps(out, indent=1))
    if args.out:
        atomic_write_json(Path(args.out), out)


if __name__ == "__main__":
    main()
