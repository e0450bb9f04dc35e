"""What files made by older versions lack, and the values they were made with.

The one place a reader looks to learn how an older dataset or model directory is read:
every loader fills a missing field from here, so the current defaults elsewhere are the
current recipe and nothing else.

- Datasets (``dataset.json``): ``DATASET_CONFIG`` fills the synthesis settings a
  dataset predates; ``OLD_THUMB_ORDER`` reorders the joints of one made before the
  thumb's order was fixed (no ``joints_order`` key).
- Model directories (``model.json``): ``NETWORK_CONFIG`` fills each network's config keys
  that a model predates; ``NETWORKS_ADDED`` are networks a model directory may lack.
- Training runs (``RUN/config.json``): ``TRAIN_CONFIG`` fills the settings a run
  predates, so that resuming it asks for the ones it was started with.
"""

from __future__ import annotations

DATASET_CONFIG = {
    "type_order": "catalogue",
    "physics": "off",
    "force_closure": False,
    "neighbours": 0.0,
    "items": 0.0,
    "placements": "contact",
}

# the thumb's four angles were stored as cmc_flex, mcp, ip, cmc_abd: this index puts
# them in hand.kinematics.JOINT_NAMES order
OLD_THUMB_ORDER = (*range(16), 16, 19, 17, 18)
JOINTS_ORDER = "joint_names"  # dataset.json's "joints_order" once the order was fixed

# psi and Phi once saw the crop at full size (stride 1); the pose network had one
# convolution a stage, rotations in the crop's frame and saw phi's heatmap
NETWORK_CONFIG = {
    "hand": {"stride": 1},
    "certainty": {"stride": 1},
    "pose": {"convs": 1, "frame": "crop", "sees": "heatmap"},
}
NETWORKS_ADDED = ("pose",)

TRAIN_CONFIG = {"hand_depth_loss": "eq3"}  # psi trained on Eq. 3 as written


def dataset_config(config: dict) -> dict:
    """A dataset.json config with the fields it predates filled in."""
    return {**DATASET_CONFIG, **config}


def network_config(name: str, config: dict) -> dict:
    """A model.json network config with the keys it predates filled in."""
    return {**NETWORK_CONFIG.get(name, {}), **config}
