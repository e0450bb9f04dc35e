"""How much a wrist or joint error of the size recall makes costs a grasp in physics.

    python benchmarks/pose_sensitivity.py [--kind side] [--objects 3] [--grasps 3]
        [--wrist-mm 10,25] [--joints-deg 10] [--seed 0]

Synthesises grasps of ``--kind`` on ``--objects`` objects (seeds [3, k]) of every type
that affords it, runs each through the MuJoCo protocol (``physics.check_grasp``) as
synthesised, then with the wrist moved by each of ``--wrist-mm`` in a random direction,
with every joint moved by a normal error of ``--joints-deg``, and with both the first
wrist error and the joint error; prints the share that holds of each.
"""

from __future__ import annotations

import argparse
import copy

import numpy as np

from multigrasp.hand.kinematics import HandPose
from multigrasp.physics import check_grasp
from multigrasp.synth.catalogue import TYPES, make_object
from multigrasp.synth.grasp import synthesise


def _moved(pose: HandPose, rng, wrist_m: float, joints_rad: float) -> HandPose:
    q = copy.deepcopy(pose)
    d = rng.normal(size=3)
    q.t = q.t + wrist_m * d / np.linalg.norm(d)
    joints = q.joint_vector() + joints_rad * rng.normal(size=q.joint_vector().shape)
    return HandPose.from_joint_vector(joints, q.scale, q.R, q.t)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--kind", default="side")
    p.add_argument("--objects", type=int, default=3, help="objects per type")
    p.add_argument("--grasps", type=int, default=3, help="attempts per object")
    p.add_argument("--wrist-mm", default="10,25", help="wrist errors, comma-separated")
    p.add_argument("--joints-deg", type=float, default=10.0, help="joint error (sd)")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    rng = np.random.default_rng(args.seed)
    wrist = [float(w) / 1000.0 for w in args.wrist_mm.split(",")]
    joints = np.deg2rad(args.joints_deg)
    errors = [(f"wrist moved {w * 1000:.0f} mm", w, 0.0) for w in wrist]
    errors += [(f"joints +- {args.joints_deg:.0f} deg", 0.0, joints)]
    errors += [(f"both {wrist[0] * 1000:.0f} mm and {args.joints_deg:.0f} deg", wrist[0], joints)]
    held: dict[str, list[bool]] = {"as synthesised": []}
    for name in TYPES:
        for k in range(args.objects):
            obj = make_object(name, np.random.default_rng([3, k]))
            if args.kind not in obj.affords:
                break
            for _ in range(args.grasps):
                g = synthesise(obj, args.kind, rng)
                if not g.ok:
                    continue
                held["as synthesised"].append(check_grasp(obj, g.closure.pose).holds)
                for label, w, j in errors:
                    moved = _moved(g.closure.pose, rng, w, j)
                    held.setdefault(label, []).append(check_grasp(obj, moved).holds)
    for label, v in held.items():
        print(f"{label}: {100 * np.mean(v):.0f} % of {len(v)} hold")


if __name__ == "__main__":
    main()
