"""Real objects no one here designed: scanned meshes rendered like the training data.

A scan (metres, +z up, base at z = 0; open surfaces are fine for ray casting) gets its
grasp regions from a geometric rule, then is rendered from several views with the same
camera, view sampling and sensor model as ``multigrasp synth``. The rule, on 20,000
points sampled evenly on the surface:

- body axis: vertical, through the centre of a circle fitted (least squares) to the
  points of the lowest 15 % of the height (the foot, below any handle);
- handle: the body's outer radius at each height is the median over azimuth sectors of
  each sector's largest distance to the axis; a point more than ``HANDLE_MARGIN_M``
  beyond it, on the side where most such points lie, is handle; a handle exists when
  those points span at least 2 cm of height and are at least 1 % of the surface;
  its grasp centre is the centroid of the outer half of the handle points (the
  bar the fingers wrap); half way between the body and the bar lies the loop's interior,
  the ``handle_inside`` look-alike;
- rim: when the opening is free (a ray down the axis from above first meets the surface
  below half the height), the centre of the opening at the top of the body; on a rim
  wider than ``objects.WIDE_RIM_M`` the edge facing the camera, as in synthesis;
- side: for objects without a handle, the axis point at the height ``multigrasp synth``
  uses (45 % of the height, at least 5.5 cm, at most 75 %); a handle blocks it, as in
  the synthetic cups; a body wider than ``objects.SIDE_MAX_RADIUS_M`` has none.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
import trimesh
from tqdm import tqdm

from multigrasp.conventions import CERTAINTY_TOL_PX, HIT_TOL_PX, MM_PER_M, SCAN_VIEWS
from multigrasp.errors import MultigraspError
from multigrasp.evaluation.evaluate import training_setting
from multigrasp.evaluation.metrics import mean_std, view_measures
from multigrasp.heatmaps import peaks as heatmap_peaks
from multigrasp.heatmaps import places
from multigrasp.synth.config import SynthConfig
from multigrasp.synth.objects import (
    GRASP_KINDS,
    SIDE_MAX_RADIUS_M,
    GraspRegion,
    SynthObject,
    X,
    Z,
    side_region,
)
from multigrasp.synth.render import SURFACE_OBJECT, Scene
from multigrasp.synth.scene import render_view

HANDLE_MARGIN_M = 0.008
SURFACE_POINTS = 20000


def find_meshes(folder: str | Path) -> dict[str, Path]:
    """name -> mesh file for every scan folder under ``folder`` (an .obj / .ply / .stl)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise MultigraspError(f"{folder} is not a folder of scanned meshes")
    out = {}
    for d in sorted(p for p in folder.iterdir() if p.is_dir()):
        files = sorted(f for ext in ("obj", "ply", "stl") for f in d.rglob(f"*.{ext}"))
        if files:
            out[d.name] = files[0]
    if not out:
        raise MultigraspError(f"no mesh files (.obj, .ply, .stl) in the folders of {folder}")
    return out


def _fit_circle(xy: np.ndarray) -> tuple[np.ndarray, float]:
    """Algebraic least-squares circle through 2-D points: centre, radius."""
    A = np.column_stack([2 * xy, np.ones(len(xy))])
    b = (xy**2).sum(1)
    (cx, cy, c), *_ = np.linalg.lstsq(A, b, rcond=None)
    return np.array([cx, cy]), float(np.sqrt(max(c + cx * cx + cy * cy, 0.0)))


def _handle_points(pts: np.ndarray, centre: np.ndarray, bins: np.ndarray) -> np.ndarray:
    """Points beyond the body's outer radius, on the side where most of them lie.

    The outer radius at a height is the median over 36 azimuth sectors of each sector's
    largest radius, so a handle (a few sectors) or the inner wall does not move it; of the
    points beyond it, those within 45 degrees of their dominant azimuth are the handle
    (a spout elsewhere is not).
    """
    d = pts[:, :2] - centre
    r = np.linalg.norm(d, axis=1)
    az = np.arctan2(d[:, 1], d[:, 0])
    sector = ((az + np.pi) / (2 * np.pi) * 36).astype(int) % 36
    top = np.full((20, 36), np.nan)
    np.fmax.at(top, (bins, sector), r)
    r_out = np.nanmedian(top, axis=1)
    out = (r > r_out[bins] + HANDLE_MARGIN_M) & (bins >= 2)
    if out.sum() < 10:
        return out
    mean_dir = np.arctan2(np.sin(az[out]).sum(), np.cos(az[out]).sum())
    return out & (np.cos(az - mean_dir) > np.cos(np.pi / 4))


MIN_SCAN_FACES = 200  # a scan of a household object has thousands; fewer is no scan
SCAN_EXTENT_M = (0.02, 1.0)  # each side of a scanned object's box, in metres (+z up)


def check_scan(mesh: trimesh.Trimesh, path) -> None:
    """A mesh that can stand for a scanned object: finite vertices, ``MIN_SCAN_FACES``
    triangles, every side of its box within ``SCAN_EXTENT_M`` (metres, the scans' unit),
    and a surface; else a MultigraspError that says which and what to do."""
    lo, hi = SCAN_EXTENT_M
    if not np.isfinite(mesh.vertices).all():
        raise MultigraspError(f"{path}: vertices that are not finite numbers")
    size = mesh.bounds[1] - mesh.bounds[0]
    if not all(lo <= x <= hi for x in size):
        raise MultigraspError(
            f"{path}: its box is {size[0]:.3g} x {size[1]:.3g} x {size[2]:.3g} m; a scanned "
            f"object measures {lo}-{hi} m a side, +z up (a scan in millimetres needs scaling "
            "to metres)"
        )
    if len(mesh.faces) < MIN_SCAN_FACES:
        raise MultigraspError(
            f"{path}: {len(mesh.faces)} triangles, not a scan (a scanned object has at "
            f"least {MIN_SCAN_FACES})"
        )
    if not mesh.area > 0:
        raise MultigraspError(f"{path}: its triangles have no area")


def scanned_object(path: str | Path, name: str | None = None) -> SynthObject:
    """A scan as a ``SynthObject`` (mesh, grasp regions, look-alikes) by the rule above."""
    try:
        mesh = trimesh.load(str(path), force="mesh")
    except Exception as e:  # trimesh raises many types for a bad file
        raise MultigraspError(f"{path}: not a readable mesh ({e})") from e
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise MultigraspError(f"{path}: no triangles")
    check_scan(mesh, path)
    mesh.apply_translation([0.0, 0.0, -mesh.bounds[0, 2]])  # base at z = 0
    H = float(mesh.bounds[1, 2])
    pts, _ = trimesh.sample.sample_surface_even(mesh, SURFACE_POINTS, seed=0)
    pts = np.asarray(pts)
    bins = np.clip((pts[:, 2] / H * 20).astype(int), 0, 19)
    centre, _ = _fit_circle(pts[pts[:, 2] < 0.15 * H, :2])  # the foot: below any handle
    handle = _handle_points(pts, centre, bins)
    mesh.apply_translation([-centre[0], -centre[1], 0.0])  # the axis through the origin
    pts[:, :2] -= centre
    r = np.linalg.norm(pts[:, :2], axis=1)
    has_handle = handle.sum() >= 0.01 * len(pts) and np.ptp(pts[handle, 2]) >= 0.02
    r_mid = float(np.median(r[~handle & (np.abs(pts[:, 2] - 0.5 * H) < 0.05 * H)]))
    body_top = float(pts[~handle, 2].max())
    regions: dict[str, GraspRegion] = {}
    looks: dict[str, list[np.ndarray]] = {"air": [np.array([0.0, 0.0, H + 0.05])]}
    hit = mesh.ray.intersects_location([[0.0, 0.0, H + 0.1]], [[0.0, 0.0, -1.0]])[0]
    if len(hit) == 0 or hit[:, 2].max() < 0.5 * H:
        r_top = float(np.median(r[~handle & (pts[:, 2] > body_top - 0.05 * H)]))
        regions["rim"] = GraspRegion("rim", np.array([0.0, 0.0, body_top]), X, (0, 0), r_top, Z)
    if has_handle:
        hp, hr = pts[handle], r[handle]
        bar = hp[hr >= np.median(hr)].mean(0)
        out = np.append(bar[:2] / max(np.linalg.norm(bar[:2]), 1e-9), 0.0)
        regions["handle"] = GraspRegion("handle", bar, Z, (0, 0), 0.01, out)
        reach = max(np.linalg.norm(bar[:2]), 1e-9)  # the loop's interior: between body and bar
        looks["handle_inside"] = [np.append(bar[:2] * (0.5 * (r_mid + reach) / reach), bar[2])]
        looks["side_blocked"] = [np.array([0.0, 0.0, 0.45 * H])]
    elif r_mid <= SIDE_MAX_RADIUS_M:
        regions["side"] = side_region(H, r_mid)
    obj = SynthObject(
        type_name=name or Path(path).parent.name,
        family="scanned",
        parts=[],
        regions=regions,
        lookalikes=looks,
        params={"handle_points": float(handle.mean())},
        height=H,
        radius=r_mid,
        handle_side=has_handle,
    )
    obj._mesh = mesh
    return obj


def render_views(obj: SynthObject, views: int = SCAN_VIEWS, seed: int = 0, cfg=None) -> dict:
    """``views`` object images with their afforded and look-alike places, stacked like a
    dataset's view arrays (``object_type`` 0, ``split`` 1)."""

    cfg = cfg or SynthConfig(views=views)
    rng = np.random.default_rng([seed, 104729])
    scene = Scene([obj.mesh], [SURFACE_OBJECT])
    az0 = rng.uniform(0, 2 * np.pi)
    rows = []
    for k in range(cfg.views):
        seen = render_view(cfg, obj, scene, k, az0, rng)
        if seen is not None:
            rows.append(seen.arrays)
    if not rows:
        raise MultigraspError(f"{obj.type_name}: not seen in any view")
    out = {k: np.stack([r[k] for r in rows]) for k in rows[0]}
    out["object_type"] = np.zeros(len(rows), np.int16)
    out["split"] = np.ones(len(rows), np.uint8)
    return out


def _figure_record(recaller, name: str, a: dict, x, phi, cert, ref) -> dict:
    """The first view of a scan with its most certain channel's hand, for the figure."""
    k = int(np.argmax(cert[0]))
    region, depth = recaller.hand_shapes(x[:1], phi[:1, k : k + 1], ref[:1])
    return {
        "view": 0,
        "type": name[:24],
        "depth_mm": a["object_depth_mm"][0],
        "heatmaps": phi[0].cpu().numpy(),
        "certainty": cert[0],
        "selected": k,
        "true_heatmap": places(a["afforded_uv"][0], recaller.crop_px),
        "hand_pred_mm": np.where(region[0].cpu().numpy(), depth[0].cpu().numpy(), np.nan),
        "hand_true_mm": None,
    }


def _kind_measures(rows: list, mm_per_px: float, tol_px: float, threshold: float) -> dict:
    """One kind's (nearest channel's distance px, its certainty) rows, summarised."""
    d = np.array([r[0] for r in rows])
    c = np.array([r[1] for r in rows])
    return {
        "nearest_channel_px": mean_std(d),
        "nearest_channel_mm": mean_std(d * mm_per_px),
        "within_tol": 100 * float(np.mean(d <= tol_px)),
        "certainty_of_nearest": mean_std(c),
        "graspable_and_within_tol": 100 * float(np.mean((d <= tol_px) & (c > threshold))),
    }


def evaluate_scanned(
    recaller,
    folder: str | Path,
    views: int = SCAN_VIEWS,
    tol_px: float = HIT_TOL_PX,
    progress: bool = True,
) -> tuple[dict, list[dict]]:
    """Recall on every view of every scan: coverage, the nearest channel's distance to each
    afforded place (px, mm), its certainty, and what the graspable channels hit."""
    cert_tol = training_setting(recaller.meta, "certainty_tol_px", CERTAINTY_TOL_PX)
    mm_per_px = MM_PER_M * recaller.crop_size_m / recaller.crop_px
    per_object, records, skipped = {}, [], {}
    all_cov, all_any, all_grasp, all_off, all_look = [], [], 0, 0, 0
    all_near: dict[str, list] = {}
    for name, path in tqdm(find_meshes(folder).items(), desc="scanned", disable=not progress):
        try:
            obj = scanned_object(path, name)
        except MultigraspError as e:  # one bad mesh is reported, the others measured
            skipped[name] = str(e)
            continue
        a = render_views(obj, views)
        x, ref = recaller.inputs(a["object_depth_mm"])
        with torch.no_grad():
            phi = recaller.nets["position"](x)
        peaks = heatmap_peaks(phi).cpu().numpy().astype(np.float64)
        cert = recaller.certainties(x, phi).cpu().numpy()
        cov, cov_any, near, grasp_n, off, look = [], [], {}, 0, 0, 0
        for v in range(len(x)):
            m = view_measures(peaks[v], cert[v], a, v, recaller.threshold, tol_px, cert_tol)
            cov += m["covered"]
            cov_any += m["covered_any"]
            for kind, d, c in m["nearest"]:
                near.setdefault(GRASP_KINDS[kind], []).append((d, c))
            grasp_n += int(m["graspable"].sum())
            off += m["off_target"]
            look += m["on_lookalike"]
        records.append(_figure_record(recaller, name, a, x, phi, cert, ref))
        kinds = {
            kind: _kind_measures(rows, mm_per_px, tol_px, recaller.threshold)
            for kind, rows in near.items()
        }
        for kind, rows in near.items():
            all_near.setdefault(kind, []).extend(rows)
        per_object[name] = {
            "views": len(x),
            "afforded": sorted(obj.regions),
            "coverage": 100 * float(np.mean(cov)) if cov else None,
            "coverage_any_channel": 100 * float(np.mean(cov_any)) if cov_any else None,
            "graspable_channels": grasp_n,
            "off_target_recalls": 100 * off / grasp_n if grasp_n else 0.0,
            "false_recalls": 100 * look / grasp_n if grasp_n else 0.0,
            "kinds": kinds,
        }
        all_cov += cov
        all_any += cov_any
        all_grasp, all_off, all_look = all_grasp + grasp_n, all_off + off, all_look + look
    if not per_object:
        raise MultigraspError(
            f"no usable scanned mesh in {folder}: "
            + "; ".join(f"{n}: {why}" for n, why in skipped.items())
        )
    d_all = np.array([r[0] for rows in all_near.values() for r in rows])
    overall = {
        "coverage": 100 * float(np.mean(all_cov)),
        "coverage_any_channel": 100 * float(np.mean(all_any)),
        "nearest_channel_px": mean_std(d_all),
        "nearest_channel_mm": mean_std(d_all * mm_per_px),
        "off_target_recalls": 100 * all_off / all_grasp if all_grasp else 0.0,
        "false_recalls": 100 * all_look / all_grasp if all_grasp else 0.0,
    }
    return {
        "folder": str(folder),
        "views": views,
        "tol_px": tol_px,
        "overall": overall,
        "objects": per_object,
        "skipped": skipped,
    }, records
