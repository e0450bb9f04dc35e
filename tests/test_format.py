"""Dataset format round trip, determinism, resume and clear errors."""

import json
import zipfile
from dataclasses import replace

import numpy as np
import pytest

from multigrasp.conventions import HAND_BACKGROUND_MM
from multigrasp.data import format as fmt
from multigrasp.data.dataset import load_arrays
from multigrasp.synth.config import SynthConfig
from multigrasp.synth.generate import generate
from multigrasp.synth.objects import GRASP_KINDS
from multigrasp.synth.summary import summarise


def test_round_trip_with_plain_numpy(tiny_dataset, tiny_cfg):
    info = json.loads((tiny_dataset / "dataset.json").read_text())
    assert info["format"] == fmt.FORMAT_NAME and info["version"] == fmt.FORMAT_VERSION
    assert info["num_shards"] == 2
    with np.load(fmt.shard_path(tiny_dataset, 0), allow_pickle=False) as z:
        assert z["object_depth_mm"].dtype == np.uint16
        assert z["object_depth_mm"].shape[1:] == (64, 64)
        hand = z["hand_depth_mm"]
        mask = z["hand_mask"].astype(bool)
        assert np.all(hand[~mask] == HAND_BACKGROUND_MM)
        assert np.all((hand[mask] > 300) & (hand[mask] < 2500))
        # the peak is 255 at a label on a pixel centre, at worst half a pixel off in u and v
        worst = 255 * np.exp(-0.5 * 0.5 / tiny_cfg.heatmap_sigma_px**2)
        assert z["heatmap"].dtype == np.uint8 and worst <= z["heatmap"].max() <= 255
    arrays, _ = fmt.read_shard(fmt.shard_path(tiny_dataset, 0))
    for name, (dtype, _) in {**fmt.VIEW_FIELDS, **fmt.SAMPLE_FIELDS}.items():
        assert arrays[name].dtype == np.dtype(dtype), name
    assert len(arrays["view"]) == tiny_cfg.views * tiny_cfg.grasps_per_view * 2
    s = json.loads((tiny_dataset / "summary.json").read_text())
    assert s["complete"] and s["observations"] == summarise(tiny_dataset)["observations"]
    assert s["observations_per_split"]["validation"] > 0  # the kettle is held out


def test_same_seed_same_bytes_and_resume(tmp_path):
    cfg = SynthConfig(objects=2, seed=3, types=("straight_cup",), val_types=(), objects_per_shard=1)
    generate(cfg, tmp_path / "a", progress=False)
    generate(cfg, tmp_path / "b", workers=2, progress=False)
    for i in range(2):
        assert (
            fmt.shard_path(tmp_path / "a", i).read_bytes()
            == fmt.shard_path(tmp_path / "b", i).read_bytes()
        )
    # an interrupted run: one shard missing, a stale temporary file beside it
    victim = fmt.shard_path(tmp_path / "a", 1)
    before = victim.read_bytes()
    victim.unlink()
    (victim.parent / ".shard-000001.npz.x.tmp").write_bytes(b"partial")
    s = generate(cfg, tmp_path / "a", progress=False)
    assert s["this_run"]["shards_made"] == 1 and victim.read_bytes() == before


def test_array_job_shards_split_the_work(tmp_path):
    cfg = SynthConfig(objects=3, seed=1, types=("tumbler",), val_types=(), objects_per_shard=1)
    s0 = generate(cfg, tmp_path, shard=0, num_shards=2, progress=False)
    assert not s0["complete"] and s0["shards"]["done"] == 2  # shards 0 and 2
    s1 = generate(cfg, tmp_path, shard=1, num_shards=2, progress=False)
    assert s1["complete"] and (tmp_path / "summary.json").exists()


def test_other_settings_in_same_dir_refused(tmp_path):
    generate(SynthConfig(objects=1, types=("tumbler",), val_types=()), tmp_path, progress=False)
    with pytest.raises(ValueError, match="other settings"):
        generate(
            SynthConfig(objects=1, seed=9, types=("tumbler",), val_types=()),
            tmp_path,
            progress=False,
        )


def test_resume_with_other_per_type_placements_refused(tmp_path):
    """A dataset's bytes depend on the per-type placements' file: a run begun with one
    version of it is not finished with another."""
    cfg = SynthConfig(objects=1, types=("tumbler",), val_types=(), objects_per_shard=1)
    generate(cfg, tmp_path, progress=False)
    info = json.loads((tmp_path / "dataset.json").read_text())
    assert len(info["type_placements_sha256"]) == 64
    info["type_placements_sha256"] = "0" * 64
    (tmp_path / "dataset.json").write_text(json.dumps(info))
    with pytest.raises(ValueError, match="per-type placements"):
        generate(cfg, tmp_path, progress=False)


def test_corrupt_and_foreign_files_get_clear_errors(tmp_path, tiny_dataset):
    bad = tmp_path / "shard-000000.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(fmt.FormatError, match="not a readable shard"):
        fmt.read_shard(bad)
    with zipfile.ZipFile(tmp_path / "other.npz", "w") as z:
        z.writestr("x.npy", b"")
    with pytest.raises(fmt.FormatError):
        fmt.read_shard(tmp_path / "other.npz")
    info = json.loads((tiny_dataset / "dataset.json").read_text())
    info["version"] = 999
    (tmp_path / "dataset.json").write_text(json.dumps(info))
    with pytest.raises(fmt.FormatError, match="version 999"):
        fmt.read_dataset_json(tmp_path)
    with pytest.raises(fmt.FormatError, match=r"no dataset\.json"):
        fmt.read_dataset_json(tmp_path / "nowhere")


def test_any_five_objects_cover_the_five_families():
    from multigrasp.synth.catalogue import TYPES
    from multigrasp.synth.config import object_type, type_cycle

    cfg = SynthConfig(objects=5)
    assert {TYPES[object_type(cfg, j)].family for j in range(5)} == {
        t.family for t in TYPES.values()
    }
    cycle = type_cycle(cfg)  # every type its weight's turns per cycle
    assert {t: cycle.count(t) for t in TYPES} == {n: t.weight for n, t in TYPES.items()}
    old = SynthConfig(objects=5, type_order="catalogue")
    assert [object_type(old, j) for j in range(3)] == list(TYPES)[:3]


@pytest.mark.parametrize(
    "field, value",
    [("grasp_uv", np.nan), ("grasp_xyz", 1e38), ("joints", np.inf), ("afforded_uv", np.nan)],
)
def test_poisoned_labels_are_refused(tmp_path, tiny_dataset, field, value):
    arrays, meta = fmt.read_shard(fmt.shard_path(tiny_dataset, 0))
    arrays[field] = arrays[field].copy()
    if field == "afforded_uv":  # a real afforded place (kind >= 0) must be finite
        v, a = np.argwhere(arrays["afforded_kind"] >= 0)[0]
        arrays[field][v, a, 0] = value
    else:
        arrays[field].reshape(len(arrays[field]), -1)[2, 0] = value
    fmt.write_shard(tmp_path, 0, arrays, meta)
    with pytest.raises(fmt.FormatError, match=f"{field} holds non-finite or out-of-range"):
        fmt.read_shard(fmt.shard_path(tmp_path, 0))


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"objects": 0}, "at least 1"),
        ({"types": ("saucepan",)}, "unknown object type"),
        ({"camera": "webcam"}, "unknown camera"),
        ({"sensor_off": ("rain",)}, "unknown sensor effect"),
    ],
)
def test_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SynthConfig(**kwargs)


def test_unwritable_directory(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(ValueError, match="cannot write"):
        generate(SynthConfig(objects=1), blocker / "sub", progress=False)


def test_instance_split_and_real_backgrounds(tmp_path):
    from PIL import Image

    bg = tmp_path / "bg"
    bg.mkdir()
    frame = np.full((424, 512), 700, np.uint16)  # a flat "real" background 0.7 m away
    frame[:, :100] = 0
    Image.fromarray(frame).save(bg / "frame.png")
    cfg = SynthConfig(
        objects=5,
        seed=2,
        types=("tumbler",),
        val_types=(),
        split="instance",
        val_fraction=0.4,
        backgrounds=str(bg),
        objects_per_shard=5,
    )
    generate(cfg, tmp_path / "d", progress=False)
    a, _ = fmt.read_shard(fmt.shard_path(tmp_path / "d", 0))
    per_object = {int(o): int(s) for o, s in zip(a["object_index"], a["split"])}
    assert set(per_object.values()) == {0, 1}  # some instances held out, of one type
    # away from the object the image shows the background frame, shifted to table depth
    d = a["object_depth_mm"].astype(float)
    far = (a["object_mask"] == 0) & (d > 0)
    spread = [
        np.subtract(*np.percentile(d[v][far[v]], [90, 10]))
        for v in range(len(d))
        if far[v].sum() > 100
    ]
    assert np.median(spread) < 10.0  # flat background: no table slope across the crop


def test_physics_labels_are_stored_counted_and_kept(tmp_path):
    from multigrasp.synth.config import SynthConfig
    from multigrasp.synth.generate import generate

    cfg = dict(objects=1, seed=3, types=("straight_cup",), val_types=(), views=2)
    cfg.update(grasps_per_view=2, split="instance")
    s = generate(SynthConfig(**cfg, physics="label"), tmp_path / "label", 1, progress=False)
    arrays, info = load_arrays(tmp_path / "label")
    assert info["physics_outcomes"][0] == "holds"
    assert arrays["physics"].shape == arrays["grasp_kind"].shape
    assert s["physics"]["checked"] == len(arrays["physics"])  # one check per kept grasp
    held = 100 * float((arrays["physics"] == 0).mean())
    assert s["physics"]["holds"] == pytest.approx(held)
    assert s["physics_first"] == s["physics"]  # label: one check per observation
    s = generate(SynthConfig(**cfg, physics="keep"), tmp_path / "keep", 1, progress=False)
    arrays, _ = load_arrays(tmp_path / "keep")
    assert (arrays["physics"] == 0).all()  # only grasps that hold are kept
    dropped = sum(v for k, v in s["rejections"].items() if ":physics_" in k)
    assert s["physics"]["checked"] == len(arrays["physics"]) + dropped
    # each of the 2 x 2 observations counts its first checked grasp once
    first = s["physics_first"]["checked"]
    assert len(arrays["physics"]) <= first <= min(4, s["physics"]["checked"])
    # a dataset made without physics has no such array, and loads as before
    plain = generate(SynthConfig(**cfg, physics="off"), tmp_path / "plain", 1, progress=False)
    assert "physics" not in plain and "physics" not in load_arrays(tmp_path / "plain")[0]


def test_shards_from_before_the_tab_kind_join_the_newer_ones(tmp_path):
    """A dataset resumed by a version with more grasp kinds has shards with fewer
    afforded places a view; they load padded with empty places, the rest unchanged."""
    cfg = SynthConfig(objects=2, types=("tumbler",), val_types=(), objects_per_shard=1)
    generate(replace(cfg, physics="off"), tmp_path, progress=False)
    before, _ = load_arrays(tmp_path)
    arrays, meta = fmt.read_shard(fmt.shard_path(tmp_path, 0))
    old = len(GRASP_KINDS) - 1  # the five kinds before "tab"
    assert (arrays["afforded_kind"][:, old:] == -1).all()
    arrays["afforded_kind"] = arrays["afforded_kind"][:, :old]
    for name in ("afforded_uv", "afforded_xyz"):
        arrays[name] = arrays[name][:, :old]
    fmt.write_shard(tmp_path, 0, arrays, meta)
    after, _ = load_arrays(tmp_path)
    for name, a in before.items():
        np.testing.assert_array_equal(after[name], a, err_msg=name)


def test_several_datasets_load_as_one_and_mismatched_ones_are_refused(tiny_dataset, tmp_path):
    import shutil

    from multigrasp.errors import MultigraspError

    one, info = load_arrays(tiny_dataset)
    two, info2 = load_arrays([tiny_dataset, tiny_dataset])
    assert info2 == info
    n, views = len(one["grasp_kind"]), len(one["split"])
    for name, a in one.items():
        if name != "view":
            np.testing.assert_array_equal(two[name], np.concatenate([a, a]), err_msg=name)
    # the second copy's samples point at the second copy's views, not the first's
    np.testing.assert_array_equal(two["view"], np.concatenate([one["view"], one["view"] + views]))
    assert len(two["grasp_kind"]) == 2 * n
    record = fmt.dataset_provenance([tiny_dataset, tiny_dataset])
    assert [r["path"] for r in record["data"]] == [str(tiny_dataset)] * 2
    assert record["data"][1]["config"] == record["dataset_config"]
    assert fmt.dataset_provenance([tiny_dataset]) == fmt.dataset_provenance(tiny_dataset)

    other = tmp_path / "other"
    shutil.copytree(tiny_dataset, other)
    meta = json.loads((other / "dataset.json").read_text())
    meta["config"]["crop_size_m"] = 0.4  # its labels in another crop: not the same samples
    (other / "dataset.json").write_text(json.dumps(meta))
    with pytest.raises(MultigraspError, match="crop_size_m differ"):
        load_arrays([tiny_dataset, other])
