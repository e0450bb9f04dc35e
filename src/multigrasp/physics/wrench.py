"""Force closure of a grasp from its contacts alone (no simulation): the grasp wrench
space and its epsilon quality (Ferrari and Canny, "Planning optimal grasps", ICRA 1992).

Each contact pushes into the object along its inward normal with unit normal force and
any friction force inside the Coulomb cone (coefficient ``mu``), the cone approximated by
``EDGES`` edge forces. A force f at contact point p exerts the wrench (f, (p - c) x f / L)
about the object's centre c, torques over a length L (the object's size) so that forces
and torques weigh alike. The grasp is in force closure when the origin lies strictly
inside the convex hull of all edge wrenches: it can then resist a wrench from any
direction. Epsilon is the distance from the origin to the hull's nearest facet: the
smallest disturbance, in every direction, that unit contact forces can always resist
(0 when not in force closure).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import ConvexHull, QhullError

EDGES = 8  # edges of each friction cone's polyhedral approximation


def contact_wrenches(
    points: np.ndarray,
    normals: np.ndarray,
    centre: np.ndarray,
    mu: float,
    length: float,
    edges: int = EDGES,
) -> np.ndarray:
    """Edge wrenches (K * edges, 6) of contacts at ``points`` (K, 3) with outward object
    ``normals`` (K, 3), about ``centre``, torques divided by ``length``."""
    p = np.asarray(points, float)
    n = np.asarray(normals, float)
    n = n / np.linalg.norm(n, axis=1, keepdims=True)
    # two tangents per contact, orthogonal to the normal
    helper = np.where(np.abs(n[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    t1 = np.cross(n, helper)
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    t2 = np.cross(n, t1)
    a = 2 * np.pi * np.arange(edges) / edges
    f = -n[:, None] + mu * (
        np.cos(a)[None, :, None] * t1[:, None] + np.sin(a)[None, :, None] * t2[:, None]
    )
    tau = np.cross((p - centre)[:, None], f) / length
    return np.concatenate([f, tau], axis=-1).reshape(-1, 6)


def epsilon(
    points: np.ndarray,
    normals: np.ndarray,
    centre: np.ndarray,
    mu: float,
    length: float,
    edges: int = EDGES,
) -> float:
    """Ferrari-Canny epsilon of the contacts (0 when they are not in force closure)."""

    if len(points) < 2:
        return 0.0
    w = contact_wrenches(points, normals, centre, mu, length, edges)
    try:
        hull = ConvexHull(w)
    except QhullError:  # the wrenches span less than 6 dimensions: no closure
        return 0.0
    # facets: normal . x + offset <= 0 inside; the origin is inside when every offset < 0
    return float(max(0.0, -hull.equations[:, -1].max()))
