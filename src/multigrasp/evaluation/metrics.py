"""Pure scorers: each takes arrays and returns numbers, so a test can call it on a
hand-made case. ``evaluate`` and ``scanned`` apply them to a model's outputs."""

from __future__ import annotations

import numpy as np
from scipy.stats import rankdata

from multigrasp.camera import Crop, Intrinsics, crop_points
from multigrasp.conventions import MM_PER_M
from multigrasp.hand.grasp_pose import angle_deg, estimate_grasp_pose, rotation_angle_deg
from multigrasp.hand.kinematics import HandPose
from multigrasp.hand.surface import grasp_point
from multigrasp.synth.objects import GRASP_KINDS


def mean_std(x) -> dict:
    x = np.asarray(x, float)
    if x.size == 0:
        return {"mean": None, "std": None, "n": 0}
    return {"mean": float(x.mean()), "std": float(x.std()), "n": int(x.size)}


def median_mean(x) -> dict:
    x = np.asarray(x, float)
    return {**mean_std(x), "median": float(np.median(x)) if x.size else None}


def grasp_pose_errors(arrays, v: int, s: int, hand_mm, peak_uv, grasp_xyz=None) -> dict | None:
    """The grasp pose rule on one observation's hand image (mm, 0 = none) against the true
    hand: approach (deg), wrist position (mm), hand orientation (deg), width (mm)."""
    c = arrays["crop"][v]
    crop = Crop(float(c[0]), float(c[1]), float(c[2]), float(c[3]), hand_mm.shape[0])
    K = Intrinsics.from_row(arrays["intrinsics"][v])
    obj_mm = arrays["object_depth_mm"][v].astype(np.float64)
    obj = crop_points(np.where(arrays["object_mask"][v] > 0, obj_mm, 0.0), crop, K)
    hand = crop_points(hand_mm, crop, K)
    if grasp_xyz is None:  # the recalled grasp point: depth at the peak (nearest valid)
        grasp_xyz = grasp_point(obj_mm, np.floor(peak_uv), crop, K)
        if not np.isfinite(grasp_xyz).all():
            return None
    est = estimate_grasp_pose(hand, obj, grasp_xyz)
    if est is None:
        return None
    T = arrays["wrist_pose"][s].astype(np.float64)
    width = HandPose.from_joint_vector(arrays["joints"][s], arrays["hand_scale"][s]).aperture()
    return {
        "approach_deg": angle_deg(est.approach, arrays["approach"][s]),
        "wrist_position_mm": MM_PER_M * float(np.linalg.norm(est.position_m - T[:3, 3])),
        "orientation_deg": rotation_angle_deg(est.rotation, T[:3, :3]),
        "width_mm": MM_PER_M * abs(est.width_m - width),
    }


def hand_scores(region, depth_mm, true_mask, true_depth_mm, errors: list, ious: list) -> None:
    """Per observation (N, S, S): mean absolute depth error over the true hand pixels
    (none without a visible hand) appended to ``errors``, region IoU to ``ious``."""
    for r, d, t, td in zip(region, depth_mm, true_mask, true_depth_mm):
        if t.any():
            errors.append(float(np.abs(d[t] - td[t]).mean()))
        union = (t | r).sum()
        ious.append(float((t & r).sum() / union) if union else 1.0)


def binary_scores(pred: np.ndarray, label: np.ndarray) -> dict:
    """Accuracy, precision, recall and F in per cent; a measure with nothing to count
    (precision where nothing is predicted graspable, recall where nothing is) is None,
    not a number that reads like a score."""
    tp = float(np.sum(pred & label))
    fp = float(np.sum(pred & ~label))
    fn = float(np.sum(~pred & label))
    acc = 100 * float(np.mean(pred == label)) if pred.size else None
    p = 100 * tp / (tp + fp) if tp + fp else None
    r = 100 * tp / (tp + fn) if tp + fn else None
    f = None if p is None or r is None else (2 * p * r / (p + r) if p + r else 0.0)
    return {"accuracy": acc, "precision": p, "recall": r, "f": f}


def auc(score: np.ndarray, label: np.ndarray) -> float | None:
    """Area under the ROC curve: the chance that a graspable channel scores above an
    ungraspable one (ties count half); None without both kinds."""
    pos, neg = int(label.sum()), int((~label).sum())
    if pos == 0 or neg == 0:
        return None
    r = rankdata(score)
    return float((r[label].sum() - pos * (pos + 1) / 2) / (pos * neg))


def best_threshold(cert: np.ndarray, label: np.ndarray) -> tuple[float, float]:
    """The threshold in (0, 1) that maximises F on these channels, and that F (%)."""
    best = (0.5, -1.0)
    for t in np.linspace(0.05, 0.95, 91):
        f = binary_scores(cert > t, label)["f"] or 0.0
        if f > best[1] + 1e-9:
            best = (round(float(t), 4), f)
    return best


def view_measures(
    peaks,
    cert,
    arrays,
    v: int,
    threshold: float,
    tol: float,
    cert_tol: float,
    kinds: int = len(GRASP_KINDS),
):
    """One object image's channels (peaks (C, 2), certainties (C,)) against its afforded
    and look-alike places: certainty labels, which afforded kinds are recalled, the kind
    each channel's peak is on (``kinds``, the number of the dataset's kinds, = none),
    off-target and look-alike hits, and per afforded kind the nearest channel's distance
    and certainty."""
    C = len(peaks)
    ak = arrays["afforded_kind"][v]
    ok = ak >= 0
    kinds_here = ak[ok].astype(int)
    auv = arrays["afforded_uv"][v][ok].astype(np.float64)
    luv = arrays["lookalike_uv"][v][arrays["lookalike_kind"][v] >= 0].astype(np.float64)
    d_aff = np.linalg.norm(peaks[:, None] - auv[None], axis=-1)  # (C, A)
    grasp = cert > threshold
    hit = d_aff <= tol
    out = {
        "label": (d_aff.min(1) <= cert_tol) if len(auv) else np.zeros(C, bool),
        "graspable": grasp,
        "covered": [],
        "covered_any": [],
        "nearest": [],
        "channel_kind": np.full(C, kinds, int),
        "off_target": 0,
        "on_lookalike": 0,
    }
    for a in sorted(set(kinds_here.tolist())):
        cols = kinds_here == a
        out["covered"].append(bool((hit[:, cols] & grasp[:, None]).any()))
        out["covered_any"].append(bool(hit[:, cols].any()))
        d = d_aff[:, cols].min(1)
        c = int(np.argmin(d))
        out["nearest"].append((a, float(d[c]), float(cert[c])))
    for c in range(C):
        near = np.nonzero(hit[c])[0]
        if len(near):
            out["channel_kind"][c] = kinds_here[near[np.argmin(d_aff[c, near])]]
        elif grasp[c]:
            out["off_target"] += 1
            if len(luv) and np.linalg.norm(luv - peaks[c], axis=1).min() <= tol:
                out["on_lookalike"] += 1
    return out
