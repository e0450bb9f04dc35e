"""The depth-sensor model's settings and the cameras' presets (``render`` applies them).

Sensor model (each part switchable; ``SensorConfig.noise_free()`` turns all off):
- axial noise after Nguyen, Izadi and Lovell (2012), "Modeling Kinect sensor noise
  for improved 3D reconstruction and tracking", 3DIMPVT:
  sigma_z = 1.2 mm + 1.9 mm (z - 0.4 m)^2 / m^2 + 0.1 mm / sqrt(z / m) * theta^2 / (pi/2 - theta)^2;
- lateral noise sigma_L = 0.8 px (their value at normal incidence), as ray jitter;
- disparity quantisation (1/8 pixel of disparity over the emitter baseline);
- invalid pixels at depth edges, in emitter shadows and at grazing angles;
- a working range.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class SensorConfig:
    """Depth sensor model; defaults resemble a Kinect v2 in a tabletop scene."""

    axial_noise: bool = True  # Nguyen et al. 2012 sigma_z(z, theta)
    lateral_noise: bool = True  # ray jitter of LATERAL_SIGMA_PX
    quantisation: bool = True  # disparity quantisation
    edges: bool = True  # invalid pixels at depth discontinuities
    shadows: bool = True  # invalid where the emitter does not see the surface
    grazing: bool = True  # invalid at grazing incidence
    baseline_m: float = 0.05  # emitter-to-camera offset along camera +x
    subpixel: float = 8.0  # disparity resolution: 1/subpixel px
    lateral_sigma_px: float = 0.8  # Nguyen et al. 2012, theta < 60 deg
    grazing_start_deg: float = 70.0  # dropout probability rises from here ...
    grazing_max_deg: float = 82.0  # ... to 1 here
    edge_jump_rel: float = 0.03  # a neighbour this much nearer/farther (fraction of z) is an edge
    edge_dropout: float = 0.6  # probability that an edge pixel is invalid
    min_range_m: float = 0.3
    max_range_m: float = 4.5
    far_cut_prob: float = 0.3  # chance that a frame is cut off not far behind the object ...
    far_cut_m: tuple[float, float] = (0.2, 0.6)  # ... at this range behind it (as captures do)

    @classmethod
    def noise_free(cls) -> SensorConfig:
        return cls(False, False, False, False, False, False, far_cut_prob=0.0)

    def to_dict(self) -> dict:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


SENSOR_PRESETS = {
    "kinect_v2": SensorConfig(),
    "kinect_v1": SensorConfig(baseline_m=0.075),
    "realsense": SensorConfig(baseline_m=0.05, max_range_m=3.0),
}
