"""The run's log: a CSV row of every term per logging window, TensorBoard scalars, and
the summary `multigrasp train` prints."""

from __future__ import annotations

import csv
from pathlib import Path


class RunLog:
    """CSV rows (every term) and TensorBoard scalars; a no-op on ranks other than 0."""

    def __init__(self, run: Path, enabled: bool):
        self.enabled = enabled
        self.path = run / "log.csv"
        self.tb = None
        self.rows: list[dict] = []  # read once; the file is rewritten as stages add columns
        if enabled:
            from torch.utils.tensorboard import SummaryWriter

            self.tb = SummaryWriter(str(run / "tensorboard"))
            if self.path.exists():
                self.rows = list(csv.DictReader(self.path.open()))

    def truncate(self, stage: str, step: int) -> None:
        """Drop rows of ``stage`` beyond ``step`` (logged after the checkpoint we resume)."""
        if not self.enabled:
            return
        self.rows = [r for r in self.rows if not (r["stage"] == stage and int(r["step"]) > step)]
        self._write()

    def _write(self):
        rows = self.rows
        keys = sorted({k for r in rows for k in r}, key=lambda k: (k not in ("stage", "step"), k))
        with self.path.open("w", newline="") as f:
            wr = csv.DictWriter(f, keys)
            wr.writeheader()
            wr.writerows(rows)

    def row(self, stage: str, step: int, values: dict) -> None:
        if not self.enabled:
            return
        self.rows.append(
            {"stage": stage, "step": step, **{k: f"{v:.6g}" for k, v in values.items()}}
        )
        self._write()
        for k, v in values.items():
            self.tb.add_scalar(f"{stage}/{k}", v, step)
        self.tb.flush()

    def close(self):
        if self.tb is not None:
            self.tb.close()


def summary_text(summary: dict) -> str:
    """``train``'s summary as lines to print."""
    who = f"[rank {summary['rank']}] " if summary["world"] > 1 else ""
    lines = []
    for name, s in summary["stages"].items():
        if not isinstance(s, dict):
            lines.append(f"{name}: {s}")
            continue
        extra = f", channel wins {s['wins']}" if "wins" in s else ""
        lines.append(
            f"{who}{name}: {s['steps']} steps, {s['samples_per_s']:.0f} samples/s "
            f"in {s.get('precision', 'fp32')} "
            f"({100 * s.get('waiting_for_data', 0.0):.0f} % waiting for data){extra}, "
            f"weights {s['weights_sha256'][:16]}"
        )
        if s.get("began", "").startswith("from scratch:"):
            lines.append(f"{who}{name}: trained {s['began']}")
        if s["stopped_early"]:
            lines.append(f"{who}stopped after --stop-after steps; continue with --resume")
        if s.get("dead_channels"):
            lines.append(f"warning: position channels {s['dead_channels']} never won (dead)")
    if summary.get("model"):
        lines.append(f"model written to {summary['model']}")
    elif summary["rank"] == 0:
        lines.append("the model directory is written once every network is trained")
    return "\n".join(lines)
