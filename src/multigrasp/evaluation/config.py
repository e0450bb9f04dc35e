"""What ``multigrasp eval`` measures with: tolerances, how many views, what is checked
(light: the command line takes its defaults from here)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from multigrasp.conventions import HIT_TOL_PX
from multigrasp.errors import MultigraspError


@dataclass
class EvalConfig:
    tol_px: float = HIT_TOL_PX  # a recalled peak "hits" a place within this many crop px
    max_views: int | None = None  # per split; evenly spread over the split's object images
    batch: int = 64
    figure_views: int = 6  # object images per split in the figure
    grasp_pose: bool = True  # wrist pose, approach and width against the true hand
    grasp_pose_every: int = 1  # of the observations (the rule costs ~5 ms each)
    closure_every: int = 4  # closure from recall on every n-th observation (~50 ms each;
    # 0: off); needs the dataset's objects, regenerated from its dataset.json
    physics: bool = False  # also the MuJoCo protocol on those (~0.1 s each)
    certainty_tol_px: float | None = None  # the certainty label's tolerance (None: the
    # model's training setting), so models trained with different ones score alike

    def __post_init__(self):
        t = self.certainty_tol_px
        if t is not None and not (math.isfinite(t) and t >= 0):
            raise MultigraspError(f"certainty_tol_px must be a finite number >= 0, not {t}")
