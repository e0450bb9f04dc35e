"""The networks on a batch of object images: phi's heatmaps, Phi's certainty of each
channel, psi's hand for the graspable ones and the pose network's configuration beside
it, as ``GraspMethod``s (the half of ``Recaller`` that sees only crops)."""

from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import torch

from multigrasp.conventions import HAND_BACKGROUND_MM
from multigrasp.errors import MultigraspError
from multigrasp.hand.grasp_pose import MIN_HAND_POINTS
from multigrasp.heatmaps import peaks
from multigrasp.models.normalise import normalise_many
from multigrasp.models.pose import OFFSET_UNIT_M, method_heatmaps
from multigrasp.models.registry import NETWORKS
from multigrasp.recall.results import GraspMethod

HAND_PEAK_SHARE = 0.6  # a hand none of whose pixels passes the region threshold is the
HAND_MIN_PEAK = 0.25  # pixels at this share of its likelihood's peak, where the peak
# reaches HAND_MIN_PEAK: the network sure of the place, unsure of the outline (a tab
# bowl's side: peak 0.41-0.46, 178-316 pixels above 0.3; docs/evaluation.md)


class Networks:
    """Recall's networks on crops; ``Recaller`` holds ``nets``, ``norm``, ``threshold``,
    ``device``, ``identity`` and ``overlap`` that these methods use."""

    def inputs(self, crops_mm) -> tuple[torch.Tensor, torch.Tensor]:
        """Object images (S, S) in mm -> the networks' inputs (B, 1, S, S) and each image's
        reference depth (B,) mm, float32 on the model's device."""
        xs, refs = normalise_many(
            np.stack([np.asarray(c, np.float32) for c in crops_mm]), self.norm
        )
        x = torch.from_numpy(xs[:, None]).to(self.device)
        return x, torch.from_numpy(refs).to(self.device)

    @torch.no_grad()
    def certainties(self, x: torch.Tensor, phi: torch.Tensor) -> torch.Tensor:
        """Phi on every channel: normalised images (B, 1, S, S), heatmaps (B, C, S, S) ->
        certainties (B, C) in (0, 1)."""
        B, C, S, _ = phi.shape
        logit = self.nets["certainty"](x.repeat_interleave(C, 0), phi.reshape(B * C, 1, S, S))
        return torch.sigmoid(logit).reshape(B, C)

    @torch.no_grad()
    def hand_shapes(self, x: torch.Tensor, heats: torch.Tensor, ref_mm: torch.Tensor):
        """psi: images (N, 1, S, S), heatmaps (N, 1, S, S), reference depths (N,) mm ->
        hand region (N, S, S) bool and hand depth (N, S, S) mm."""
        out = self.nets["hand"](x, heats)
        depth = ref_mm[:, None, None] + self.norm.scale_mm * out["depth"]
        if "region_logit" in out:
            region = hand_region(
                torch.sigmoid(out["region_logit"]), self.nets["hand"].cfg.region_threshold
            )
        else:  # a depth-only network (the Fig. 4 ablation) draws the background far away
            region = depth < 0.5 * HAND_BACKGROUND_MM
        return region, depth

    @torch.no_grad()
    def recall_crops(self, crops_mm: list[np.ndarray], all_channels: bool = False):
        """The networks on a batch of object images (S, S) mm -> methods per image, timings.
        With ``overlap`` (the default on a machine of two cores or more) the pose network
        runs on a second thread beside psi: the same outputs (tested), its time hidden."""
        t0 = time.perf_counter()
        x, refs = self.inputs(crops_mm)
        t1 = time.perf_counter()
        phi = self.nets["position"](x)  # (B, C, S, S)
        B, C, S, _ = phi.shape
        t2 = time.perf_counter()
        cert = self.certainties(x, phi)
        if not (torch.isfinite(phi).all() and torch.isfinite(cert).all()):
            raise MultigraspError(
                f"the model {self.identity.get('path', '')} gave non-finite heatmaps or "
                "certainties on this frame; its weights or normalisation are broken: retrain "
                "it or use another model"
            )
        t3 = time.perf_counter()
        # the pose network beside psi, on the second core: both need only phi and Phi
        pose_job = self._side().submit(self._poses, x, phi, cert) if self.overlap else None
        want = torch.ones_like(cert, dtype=torch.bool) if all_channels else cert > self.threshold
        hands = {}
        if want.any():
            sel = want.flatten()
            ref = refs.repeat_interleave(C)[sel]
            region, depth = self.hand_shapes(
                x.repeat_interleave(C, 0)[sel], phi.reshape(B * C, 1, S, S)[sel], ref
            )
            for j, flat in enumerate(torch.nonzero(sel)[:, 0].tolist()):
                hands[flat] = (region[j].cpu().numpy(), depth[j].cpu().numpy())
        t4 = time.perf_counter()
        poses, pose_s = pose_job.result() if pose_job is not None else self._poses(x, phi, cert)
        t5 = time.perf_counter()
        phi_np, cert_np = phi.contiguous().cpu().numpy(), cert.cpu().numpy()
        uv = peaks(phi).cpu().numpy().astype(np.float64)  # (B, C, 2)
        results = []
        for b in range(B):
            ms = []
            for c in range(C):
                m = GraspMethod(
                    channel=c,
                    uv_crop=uv[b, c].copy(),
                    uv_frame=uv[b, c].copy(),
                    point_m=None,
                    heatmap=phi_np[b, c],
                    certainty=float(cert_np[b, c]),
                    graspable=bool(cert_np[b, c] > self.threshold),
                )
                m.pose_output = poses.get(b * C + c)
                if b * C + c in hands:
                    region, dmm = hands[b * C + c]
                    m.hand_mask = region
                    m.hand_depth_mm = np.where(region, dmm, np.nan).astype(np.float32)
                ms.append(m)
            results.append(sorted(ms, key=lambda m: -m.certainty))
        timings = {
            "normalise": t1 - t0,
            "position": t2 - t1,
            "certainty": t3 - t2,
            "hand": t4 - t3,
            "pose": t5 - t4,  # what the pose network adds after psi (all of it in sequence)
            "pose.network": pose_s,  # its own time, beside psi's when overlapped
        }
        return results, timings

    @torch.no_grad()
    def _poses(self, x: torch.Tensor, phi: torch.Tensor, cert: torch.Tensor):
        """The pose network on the graspable channels -> ({flat channel index: (6-D
        rotation, offset m, joints, scale)}, seconds it took)."""
        t0 = time.perf_counter()
        B, C, S, _ = phi.shape
        poses = {}
        graspable = (cert > self.threshold).flatten()
        if "pose" in self.nets and graspable.any():
            pose = self.nets["pose"]
            heats = method_heatmaps(
                pose.cfg,
                phi.reshape(B * C, 1, S, S)[graspable],
                peaks(phi).reshape(B * C, 2)[graspable],
            )
            out = pose(x.repeat_interleave(C, 0)[graspable], heats)
            d6, off, jnt, sc = (out[k].cpu().numpy() for k in NETWORKS["pose"].output_keys)
            if not all(np.isfinite(a).all() for a in (d6, off, jnt, sc)):
                raise MultigraspError(
                    f"the model {self.identity.get('path', '')} gave non-finite hand "
                    "configurations on this frame; its pose network is broken: retrain it "
                    "(multigrasp train --only pose --init MODEL) or use another model"
                )
            for j, flat in enumerate(torch.nonzero(graspable)[:, 0].tolist()):
                poses[flat] = (d6[j], OFFSET_UNIT_M * off[j], jnt[j], float(sc[j]))
        return poses, time.perf_counter() - t0

    def _side(self):
        """A second thread for the pose network (made on first use)."""
        if self._side_pool is None:
            self._side_pool = ThreadPoolExecutor(1, thread_name_prefix="multigrasp-pose")
        return self._side_pool


def hand_region(likelihood: torch.Tensor, threshold: float) -> torch.Tensor:
    """The hand region (N, S, S) bool from psi's region likelihood (N, S, S): above
    ``threshold``; where fewer than ``MIN_HAND_POINTS`` pixels pass it, the pixels at
    ``HAND_PEAK_SHARE`` of the likelihood's peak if that peak reaches ``HAND_MIN_PEAK``
    (else no hand: the method is not graspable)."""
    region = likelihood > threshold
    peak = likelihood.amax(dim=(1, 2))
    weak = (region.sum(dim=(1, 2)) < MIN_HAND_POINTS) & (peak >= HAND_MIN_PEAK)
    if weak.any():
        region[weak] = likelihood[weak] >= HAND_PEAK_SHARE * peak[weak, None, None]
    return region
