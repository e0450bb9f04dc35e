"""Regenerate the sample frames shipped in src/multigrasp/assets/samples.

    python scripts/make_samples.py

Whole 512x424 Kinect-v2-like depth frames (uint16 mm) rendered by multigrasp's own
synthesis (objects, table, sensor model); nothing here comes from elsewhere.
"""

import json
from pathlib import Path

from PIL import Image

from multigrasp.synth.scene import render_frame

OUT = Path(__file__).resolve().parents[1] / "src" / "multigrasp" / "assets" / "samples"
SAMPLES = [  # type, seed, distance (m), elevation (deg), azimuth (deg)
    ("cylinder_mug", 1, 0.8, 35, 20),
    ("straight_cup", 2, 1.0, 45, 60),
    ("round_teapot", 3, 1.1, 40, 100),
]

if __name__ == "__main__":
    OUT.mkdir(parents=True, exist_ok=True)
    for name, seed, dist, el, az in SAMPLES:
        depth, K, _, _ = render_frame(name, seed, distance_m=dist, elevation_deg=el, azimuth_deg=az)
        Image.fromarray(depth).save(OUT / f"{name}_depth.png")
    info = {
        **K.to_dict(),
        "depth_unit": "millimetre",
        "invalid": 0,
        "camera": "kinect_v2 preset (synthetic sample)",
    }
    (OUT / "intrinsics.json").write_text(json.dumps(info, indent=1) + "\n")
    print(f"wrote {len(SAMPLES)} frames to {OUT}")
