"""The floor under the pose network's error: how far apart the generator's grasps of
one kind at one place lie, and whether their mean holds.

    python benchmarks/pose_floor.py [--kind side] [--objects 2] [--grasps 24] [--seed 0]

A network that maps an image and a heatmap to one configuration can at best give the
mean of the grasps the generator makes at that place: the approach tilt, the wrist roll
and the searched placement's parameters are drawn at random, and the image does not show
the draw. For ``--objects`` objects (seeds [3, k]) of every type that affords ``--kind``,
this synthesises ``--grasps`` grasps, turns each about the object's axis to one azimuth
(for the kinds whose azimuth is drawn freely: rim, side, knob), groups them by the grasp
centre's height (``BIN_M``), and reports the wrists' median distance from their group's
mean (the floor of a deterministic regressor's wrist error), the share of the grasps that
hold in the MuJoCo protocol and the share of the groups whose mean configuration (mean
wrist, chordal-mean rotation, mean joints and scale) holds.
"""

from __future__ import annotations

import argparse
from collections import defaultdict

import numpy as np
from scipy.spatial.transform import Rotation

from multigrasp.hand.kinematics import HandPose
from multigrasp.physics import check_grasp
from multigrasp.synth.catalogue import TYPES, make_object
from multigrasp.synth.grasp import synthesise

BIN_M = 0.015  # grasps whose centres lie this close in height are "at one place"
FREE_AZIMUTH = ("rim", "side", "knob")
Z = np.array([0.0, 0.0, 1.0])


def _turned(g, kind: str) -> dict:
    """One grasp turned about the object's axis to azimuth 0 (kinds drawn at any azimuth)."""
    pose = g.closure.pose
    az = 0.0
    if kind == "side":
        az = float(np.arctan2(-g.approach[1], -g.approach[0]))
    elif kind in FREE_AZIMUTH:
        az = float(np.arctan2(pose.R[1, 1], pose.R[0, 1]))  # the fingers' direction
    turn = Rotation.from_rotvec(-az * Z).as_matrix()
    return {
        "az": az,
        "R": turn @ pose.R,
        "t": turn @ pose.t,
        "joints": pose.joint_vector(),
        "scale": pose.scale,
        "height": float(g.centre[2]),
        "pose": pose,
    }


def _mean_pose(group: list[dict]) -> HandPose:
    """The group's mean configuration, turned back to its first grasp's azimuth."""
    U, _, Vt = np.linalg.svd(np.sum([m["R"] for m in group], axis=0))
    R = U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt
    t = np.mean([m["t"] for m in group], axis=0)
    back = Rotation.from_rotvec(group[0]["az"] * Z).as_matrix()
    joints = np.mean([m["joints"] for m in group], axis=0)
    scale = float(np.mean([m["scale"] for m in group]))
    return HandPose.from_joint_vector(joints, scale, back @ R, back @ t)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--kind", default="side")
    p.add_argument("--objects", type=int, default=2, help="objects per type")
    p.add_argument("--grasps", type=int, default=24, help="attempts per object")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    rng = np.random.default_rng(args.seed)
    spread, members, means = [], [], []
    for name in TYPES:
        for k in range(args.objects):
            obj = make_object(name, np.random.default_rng([3, k]))
            if args.kind not in obj.affords:
                break
            groups = defaultdict(list)
            for _ in range(args.grasps):
                g = synthesise(obj, args.kind, rng)
                if g.ok:
                    m = _turned(g, args.kind)
                    groups[int(np.floor(m["height"] / BIN_M))].append(m)
            for group in groups.values():
                if len(group) < 3:
                    continue
                t = np.mean([m["t"] for m in group], axis=0)
                spread += [1000 * float(np.linalg.norm(m["t"] - t)) for m in group]
                members += [check_grasp(obj, m["pose"]).holds for m in group]
                means.append(check_grasp(obj, _mean_pose(group)).holds)
    print(
        f"{args.kind}: {len(members)} grasps in {len(means)} groups; wrist from its group's "
        f"mean: median {np.median(spread):.1f} mm; the grasps hold {100 * np.mean(members):.0f} %, "
        f"the groups' means {100 * np.mean(means):.0f} %"
    )


if __name__ == "__main__":
    main()
