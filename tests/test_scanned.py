"""The grasp-region rule for scanned meshes, on a mesh of known geometry and on real scans."""

import numpy as np
import pytest
import trimesh

from conftest import REALDATA
from multigrasp.evaluation.scanned import find_meshes, render_views, scanned_object
from multigrasp.synth.objects import WIDE_RIM_M


def _open_mug(tmp_path, offset=(0.03, -0.02)):
    """An open cylindrical shell (r 4 cm, h 10 cm, no top: not watertight) with a torus
    handle (loop centre 6 cm from the axis, outer bar at 8.5 cm), all shifted by
    ``offset`` so that the rule must find the axis itself."""
    shell = trimesh.creation.cylinder(radius=0.04, height=0.1, sections=64)
    shell.apply_translation([0, 0, 0.05])
    keep = shell.face_normals[:, 2] < 0.5  # drop the top cap: an open cup
    shell.update_faces(keep)
    handle = trimesh.creation.torus(major_radius=0.025, minor_radius=0.005)
    handle.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    handle.apply_translation([0.06, 0, 0.055])  # loop centre 6 cm out, bar at 8.5 cm
    mesh = trimesh.util.concatenate([shell, handle])
    mesh.apply_translation([*offset, 0])
    d = tmp_path / "open_mug"
    d.mkdir()
    mesh.export(d / "model.obj")
    return tmp_path


def test_rule_on_a_known_mug(tmp_path):
    folder = _open_mug(tmp_path)
    obj = scanned_object(find_meshes(folder)["open_mug"])
    assert set(obj.regions) == {"rim", "handle"}  # a handle blocks the side grasp
    assert obj.regions["rim"].point == pytest.approx([0, 0, 0.1], abs=0.004)
    # the outer half of the torus lies 6 to 9 cm out; its centroid ~7.7 cm, at z 5.5 cm
    bar = obj.regions["handle"].point
    assert (
        0.07 < bar[0] < 0.085 and abs(bar[1]) < 0.005 and bar[2] == pytest.approx(0.055, abs=0.01)
    )
    assert obj.radius == pytest.approx(0.04, abs=0.004)
    assert obj.lookalikes["handle_inside"][0][0] == pytest.approx(0.06, abs=0.01)


def test_rendered_views_carry_the_places(tmp_path):
    obj = scanned_object(find_meshes(_open_mug(tmp_path))["open_mug"])
    a = render_views(obj, views=3)
    assert len(a["object_depth_mm"]) == 3
    assert (a["object_mask"].sum((1, 2)) > 100).all()
    uv = a["afforded_uv"][:, :2]
    assert np.isfinite(uv).all() and ((uv >= 0) & (uv < 64)).all()


@pytest.mark.realdata
@pytest.mark.skipif(not (REALDATA / "meshes").exists(), reason="no ../shared/realdata")
def test_rule_on_real_scans():
    meshes = find_meshes(REALDATA / "meshes")
    mug = scanned_object(meshes["ACE_Coffee_Mug_Kristen_16_oz_cup"])
    bowl = scanned_object(meshes["Threshold_Bead_Cereal_Bowl_White"])
    # the 17 cm bowl is wider than a hand wraps: a rim held at its edge, no side wrap
    assert set(mug.regions) == {"rim", "handle"} and set(bowl.regions) == {"rim"}
    assert bowl.regions["rim"].size > WIDE_RIM_M > mug.regions["rim"].size
    # the mug is 0.126 m across its handle and about 8 cm across its body
    assert 0.055 < np.linalg.norm(mug.regions["handle"].point[:2]) < 0.08


def test_bad_meshes_in_a_scan_folder_are_reported_and_skipped(tmp_path):
    import shutil

    from multigrasp.errors import MultigraspError
    from multigrasp.evaluation.report import scanned_table
    from multigrasp.evaluation.scanned import evaluate_scanned
    from multigrasp.recall.recaller import Recaller

    def put(name, mesh):
        (tmp_path / name).mkdir()
        mesh.export(tmp_path / name / "m.ply")

    rng = np.random.default_rng(0)
    put("junk", trimesh.Trimesh(rng.random((12, 3)) * 0.1, np.arange(12).reshape(4, 3)))
    huge = trimesh.creation.cylinder(0.04, 0.1)
    huge.apply_scale([1000.0, 1000.0, 1.0])  # 80 m wide
    put("huge", huge)
    flat = trimesh.creation.box([0.1, 0.1, 0.1])
    flat.vertices[:, 2] = 0.0  # no height
    put("flat", flat)
    put("cup", trimesh.creation.annulus(0.03, 0.04, 0.1, sections=64))
    res, _ = evaluate_scanned(Recaller.load(), tmp_path, views=2, progress=False)
    assert list(res["objects"]) == ["cup"]
    assert "4 triangles, not a scan" in res["skipped"]["junk"]
    assert "80 x 80 x 0.1 m" in res["skipped"]["huge"] and "x 0 m" in res["skipped"]["flat"]
    assert "Skipped huge" in scanned_table(res)
    shutil.rmtree(tmp_path / "cup")
    with pytest.raises(MultigraspError, match="no usable scanned mesh"):
        evaluate_scanned(Recaller.load(), tmp_path, views=2, progress=False)
