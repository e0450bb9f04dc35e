"""One training stage per network of the registry: what a step computes and logs.

A stage turns a batch into a loss and the terms to log; the generic loop
(``training.loop``) does the rest: optimiser, schedule, checkpoints, resume, logging.
``STAGES`` maps each registered network's name to its stage class.
"""

from __future__ import annotations

import logging

import numpy as np
import torch
import torch.nn.functional as F
from torch.utils.data import DataLoader

from multigrasp.files import atomic_write_json
from multigrasp.heatmaps import gaussian_torch, near_labels, peaks, shifted
from multigrasp.losses import (
    certainty_loss,
    hand_loss,
    pose_loss,
    position_loss,
    position_terms,
    relaxed_term1,
    relaxed_wta_weights,
    select_channel,
)
from multigrasp.models.normalise import InputNorm
from multigrasp.models.pose import OFFSET_UNIT_M, rotation_6d_to_matrix
from multigrasp.training.config import TrainConfig, TrainingError
from multigrasp.training.data import FIELDS, POSE_FIELDS, TrainItems, collate

log = logging.getLogger(__name__)


class Stage:
    """The part of training that is one network's own. ``upstream`` holds the trained
    networks it ``needs`` (registry), in eval mode; ``reads``: the batch keys (TrainSample)
    that its loss and ``begin`` read, the only ones made for it."""

    name = ""
    reads: frozenset[str] = FIELDS

    def __init__(self, cfg: TrainConfig, items: TrainItems, upstream: dict, device, norm):
        self.cfg, self.items, self.upstream, self.device = cfg, items, upstream, device
        self.norm: InputNorm = norm

    def begin(self, write: bool, run_dir) -> None:
        """Before the first step of this call (``write``: rank 0 may write files)."""

    def loss(self, model, batch: dict, step: int) -> tuple[torch.Tensor, dict]:
        """One batch -> (loss to minimise, terms to log)."""
        raise NotImplementedError

    def window(self, values: dict) -> dict:
        """The logged means of one window, as they go to the log."""
        return values

    def state(self) -> dict:
        """Counters saved with each checkpoint (JSON)."""
        return {}

    def load_state(self, meta: dict) -> None:
        """Counters from a checkpoint's JSON."""

    def summary(self) -> dict:
        """What the stage adds to the training summary."""
        return {}


class PositionStage(Stage):
    """phi with Eq. 1 and Eq. 2 (or the relaxed winner-take-all option); logs each
    channel's win count and peak value, so a dead or saturated channel shows."""

    name = "position"
    reads = frozenset(("x", "heatmap"))

    def __init__(self, *args):
        super().__init__(*args)
        self.C = self.cfg.position["channels"]
        self.wins = np.zeros(self.C, dtype=np.int64)

    def loss(self, model, batch, step):
        cfg = self.cfg
        phi = model(batch["x"])
        y = batch["heatmap"]
        w = 0.0 if step < cfg.wta_warmup_steps else cfg.w
        if cfg.relaxed_wta > 0:
            k = select_channel(phi, y, cfg.binary_threshold)
            t1 = relaxed_term1(phi, y, relaxed_wta_weights(k, phi.shape[1], cfg.relaxed_wta))
            _, t2 = position_terms(phi, y, k, cfg.eps)
            loss = (t1 + w * t2).mean()
        else:
            loss, k, t1, t2 = position_loss(phi, y, w, cfg.eps, cfg.binary_threshold)
        C = phi.shape[1]
        wins = torch.bincount(k, minlength=C).float()
        peak = phi.detach().flatten(2).max(-1).values.mean(0)
        terms = {"term1": t1.mean().detach(), "term2": t2.mean().detach(), "w": torch.tensor(w)}
        terms.update({f"win_{i}": wins[i] for i in range(C)})
        terms.update({f"peak_{i}": peak[i] for i in range(C)})
        self.wins += np.array([int(terms[f"win_{i}"]) for i in range(self.C)])
        return loss, terms

    def window(self, values):
        n = sum(values[f"win_{i}"] for i in range(self.C))
        for i in range(self.C):  # win rate of each channel in this window
            values[f"win_rate_{i}"] = values.pop(f"win_{i}") / max(n, 1e-9)
        return values

    def state(self):
        return {"wins": self.wins.tolist()}

    def load_state(self, meta):
        if meta.get("wins") is not None:
            self.wins = np.array(meta["wins"], dtype=np.int64)

    def summary(self):
        out = {"wins": self.wins.tolist()}
        dead = [i for i, w in enumerate(self.wins) if w == 0]
        if dead:
            log.warning("position channel(s) %s never won Eq. 2: they learn nothing", dead)
            out["dead_channels"] = dead
        return out


def _method_heatmap(stage: Stage, batch) -> torch.Tensor:
    """The heatmap a method network trains on: phi(x)^k, k chosen by Eq. 2 (as at recall,
    where it sees phi's channel), or the true heatmap with teacher forcing -> (B, S, S)."""
    if stage.cfg.teacher_forcing:
        return batch["heatmap"]
    with torch.no_grad():
        phi = stage.upstream["position"](batch["x"])
        k = select_channel(phi, batch["heatmap"], stage.cfg.binary_threshold)
        return phi[torch.arange(len(k)), k]


class HandStage(Stage):
    """psi with Eq. 3 on (x, phi(x)^k), k chosen by Eq. 2 (or the true heatmap with
    teacher forcing); a depth-only network (Fig. 4 c) regresses every pixel."""

    name = "hand"
    reads = frozenset(("x", "ref_mm", "heatmap", "hand_mask", "hand_depth_mm"))

    def loss(self, model, batch, step):
        x = batch["x"]
        out = model(x, _method_heatmap(self, batch)[:, None])
        ref = batch["ref_mm"][:, None, None]
        depth_mm = ref + self.norm.scale_mm * out["depth"]
        if "region_logit" not in out:  # Fig. 4 (c): one channel regresses every pixel
            y = batch["hand_depth_mm"]
            loss = ((depth_mm - y) / y).pow(2).flatten(1).mean(1).mean()
            return loss, {"depth": loss.detach()}
        loss, region, depth = hand_loss(
            out["region_logit"],
            depth_mm,
            batch["hand_mask"],
            batch["hand_depth_mm"],
            self.cfg.hand_depth_loss,
        )
        return loss, {"region": region.mean(), "depth": depth.mean()}


@torch.no_grad()
def per_type_channels(posnet, items: TrainItems, cfg, device, max_samples: int = 3000):
    """The paper's Sec. 2.3 choice made in advance: for each object family, the channels
    whose peak lands on an afforded place in at least half of its training images (at
    least the best one) -> (chosen: bool (families, C), hit rates (families, C), images
    per family), measured on an evenly spaced subsample."""
    idx = np.linspace(0, len(items) - 1, min(max_samples, len(items))).round().astype(int)
    batches = [[(int(i), 0) for i in idx[j : j + 64]] for j in range(0, len(idx), 64)]
    loader = DataLoader(items, batch_sampler=batches, collate_fn=collate, num_workers=cfg.workers)
    C = cfg.position["channels"]
    hits = np.zeros((len(items.families), C))
    seen = np.zeros(len(items.families))
    for b in loader:
        phi = posnet(b["x"].to(device))
        y = near_labels(
            peaks(phi),
            b["afforded_uv"].to(device),
            b["afforded_ok"].to(device),
            cfg.certainty_tol_px,
        ).cpu()
        f = b["family"].numpy()
        np.add.at(hits, f, y.numpy())
        np.add.at(seen, f, 1)
    rate = hits / np.maximum(seen, 1)[:, None]
    table = rate >= 0.5
    table[np.arange(len(rate)), rate.argmax(1)] = True
    table[seen == 0] = False  # a family without training images has no channel chosen
    return table, rate, seen


class CertaintyStage(Stage):
    """Phi with Eq. 4 on every channel of the trained phi, labelled where each peak lies
    (or by the paper's per-family channels), plus the documented extra examples."""

    name = "certainty"
    reads = frozenset(("x", "afforded_uv", "afforded_ok", "lookalike_uv", "lookalike_ok", "family"))

    def __init__(self, *args):
        super().__init__(*args)
        self.table = None

    def begin(self, write, run_dir):
        if self.cfg.certainty_labels != "per_type":
            return
        items = self.items
        chosen, rate, seen = per_type_channels(
            self.upstream["position"], items, self.cfg, self.device
        )
        self.table = torch.from_numpy(chosen).to(self.device)
        if write:
            atomic_write_json(
                run_dir / "certainty_channels.json",
                {
                    f: {
                        "channels": np.nonzero(chosen[i])[0].tolist(),
                        "hit_rate": rate[i].tolist(),
                        "images": int(seen[i]),
                    }
                    for i, f in enumerate(items.families)
                },
            )

    def loss(self, model, batch, step):
        cfg, x = self.cfg, batch["x"]
        with torch.no_grad():
            phi = self.upstream["position"](x)  # (B, C, S, S)
        B, C, S, _ = phi.shape
        xs = x.repeat_interleave(C, 0)

        def on_afforded(maps):  # (B, C, S, S) -> 1 where a map's peak is on an afforded place
            return near_labels(
                peaks(maps), batch["afforded_uv"], batch["afforded_ok"], cfg.certainty_tol_px
            )

        def logits_of(maps):  # Phi on every map of (B, C, S, S) -> (B, C)
            return model(xs, maps.reshape(B * C, 1, S, S)).reshape(B, C)

        # the paper's rule: the family's chosen channels; else where each peak lies
        table = self.table
        labels = table[batch["family"]].float() if table is not None else on_afforded(phi)
        logits = logits_of(phi)
        loss = certainty_loss(logits, labels)  # Eq. 4 over the C channels
        terms = {"eq4": loss.detach(), "positive_rate": labels.mean()}
        if cfg.certainty_extra:
            uv = torch.cat([batch["afforded_uv"], batch["lookalike_uv"]], 1)
            ok = torch.cat([batch["afforded_ok"], batch["lookalike_ok"]], 1)
            lab = torch.cat(
                [torch.ones_like(batch["afforded_ok"]), torch.zeros_like(batch["lookalike_ok"])],
                1,
            ).float()
            heats = gaussian_torch(uv, S)
            n = uv.shape[1]
            sel = ok.flatten()
            extra = model(x.repeat_interleave(n, 0)[sel], heats.reshape(B * n, 1, S, S)[sel])
            bce = F.binary_cross_entropy_with_logits(extra, lab.flatten()[sel])
            terms["extra"] = bce.detach()
            loss = loss + bce
        if cfg.certainty_shift_px > 0:
            gen = torch.Generator().manual_seed(cfg.seed * 1_000_003 + step)  # exact on resume
            m = cfg.certainty_shift_px
            shift = torch.randint(-m, m + 1, (B * C, 2), generator=gen).to(x.device)
            moved = shifted(phi.reshape(B * C, S, S), shift).reshape(B, C, S, S)
            lab = on_afforded(moved)
            bce = F.binary_cross_entropy_with_logits(logits_of(moved), lab)
            terms["shifted"], terms["shifted_positive_rate"] = bce.detach(), lab.mean()
            loss = loss + bce
        acc = ((logits > 0).float() == labels).float().mean()
        terms["accuracy"] = acc
        return loss, terms


class PoseStage(Stage):
    """The pose network on (x, phi(x)^k) like psi, against each observation's true hand
    configuration in the crop frame (hand.pose_labels; losses.pose_loss)."""

    name = "pose"
    reads = frozenset(("x", "heatmap")) | POSE_FIELDS

    def loss(self, model, batch, step):
        keep = batch["has_pose"]
        if not keep.any():
            raise TrainingError(
                "this batch has no hand configurations (wrist_pose all zero): the dataset "
                "cannot train the pose network; train without it (--only position|hand|"
                "certainty) or make the data with multigrasp synth"
            )
        sees_place = self.cfg.network("pose").get("sees") == "place"
        heat = batch["heatmap"] if sees_place else _method_heatmap(self, batch)
        out = model(batch["x"], heat[:, None])
        R = rotation_6d_to_matrix(out["rotation6d"])
        per, terms = pose_loss(
            R,
            OFFSET_UNIT_M * out["offset"],
            out["joints"],
            out["scale"],
            batch["pose_rotation"],
            batch["pose_offset_m"],
            batch["joints"],
            batch["hand_scale"],
            points=self.cfg.pose_points,
        )
        w = keep.float()
        n = w.sum()
        return (per * w).sum() / n, {k: (v * w).sum() / n for k, v in terms.items()}


STAGES: dict[str, type[Stage]] = {
    s.name: s for s in (PositionStage, HandStage, CertaintyStage, PoseStage)
}
