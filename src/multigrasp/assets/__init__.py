"""Where the files shipped inside the package live: the trained model and sample frames."""

from __future__ import annotations

from pathlib import Path

ASSETS = Path(__file__).parent
SHIPPED_MODEL = ASSETS / "model"  # the model directory trained by this project (README)
SAMPLES = ASSETS / "samples"  # synthetic depth frames + intrinsics.json (scripts/make_samples.py)
