"""The command line: arguments reach the library; errors are messages, not tracebacks."""

import pytest

from multigrasp import compat
from multigrasp.cli import build_parser, main, train_config
from multigrasp.models.registry import build


def test_train_flags_reach_the_config():
    args = build_parser().parse_args(
        "train --data d --out r --position-steps 7 --hand-steps 5 --certainty-steps 3 "
        "--channels 4 --batch-size 16 --relaxed-wta 0.05 --teacher-forcing --w 0.5 "
        "--wta-warmup 7 --certainty-tol-px 3 --precision bf16 --hand-depth-loss eq3".split()
    )
    cfg = train_config(args)
    assert cfg.certainty_tol_px == 3.0 and cfg.precision == "bf16"
    assert cfg.hand_depth_loss == "eq3"
    assert (cfg.position_steps, cfg.hand_steps, cfg.certainty_steps) == (7, 5, 3)
    assert cfg.position["channels"] == 4 and cfg.batch_size == 16
    assert cfg.relaxed_wta == 0.05 and cfg.teacher_forcing
    assert cfg.w == 0.5 and cfg.wta_warmup_steps == 7
    cfg = train_config(build_parser().parse_args("train --data d --out r --steps 9".split()))
    assert cfg.hand_depth_loss == "l1"
    paper = train_config(build_parser().parse_args("train --data d --out r --paper".split()))
    assert (paper.w, paper.relaxed_wta, paper.hand_depth_loss) == (1.0, 0.0, "eq3")
    assert (cfg.position_steps, cfg.hand_steps, cfg.certainty_steps) == (9, 9, 9)
    args = build_parser().parse_args(
        "train --data d --out r --channels 4 --widths position=4,12,24,32 "
        "--widths hand=3,6,12,24".split()
    )
    cfg = train_config(args)
    assert cfg.position["widths"] == [4, 12, 24, 32] and cfg.position["channels"] == 4
    assert cfg.hand["widths"] == [3, 6, 12, 24] and cfg.certainty["widths"] == [8, 16, 32, 64]
    args = build_parser().parse_args(
        "train --data d --out r --widths pose=8,16,32,64 --pose-convs 2 --pose-points 0.5".split()
    )
    cfg = train_config(args)
    assert cfg.pose["widths"] == [8, 16, 32, 64] and cfg.pose["convs"] == 2
    assert cfg.pose_points == 0.5 and cfg.pose["frame"] == "gravity"
    args = "train --data d --out r --pose-convs 1 --pose-frame crop --pose-sees heatmap"
    old = train_config(build_parser().parse_args(args.split()))
    assert old.pose == {
        **cfg.pose,
        "widths": [16, 32, 64, 128],
        "convs": 1,
        "frame": "crop",
        "sees": "heatmap",
    }
    before = compat.network_config  # what a model.json without the options is read as
    assert build("pose", old.pose).cfg == build("pose", before("pose", {})).cfg
    assert cfg.hand["stride"] == cfg.certainty["stride"] == 2  # half the size unless told
    full = train_config(build_parser().parse_args("train --data d --out r --stride hand=1".split()))
    assert build("hand", full.hand).cfg == build("hand", before("hand", {})).cfg  # the paper's


def test_bad_widths_are_messages(capsys):
    for bad, says in [
        ("elbow=1,2", "unknown network 'elbow'"),
        ("hand=4,x", "positive whole numbers"),
        ("hand=0,4", "positive whole numbers"),
        ("hand", "positive whole numbers"),
    ]:
        assert main(["train", "--data", "d", "--out", "r", "--widths", bad]) == 2
        assert says in capsys.readouterr().err
    assert main(["train", "--data", "d", "--out", "r", "--pose-convs", "0"]) == 2
    assert "--pose-convs: 0 is out of range: give a whole number >= 1" in capsys.readouterr().err
    assert main(["train", "--data", "d", "--out", "r", "--stride", "hand=3"]) == 2
    assert "--stride 'hand=3': give 1, 2 or 4" in capsys.readouterr().err
    assert main(["train", "--data", "d", "--out", "r", "--stride", "position=2"]) == 2
    assert "'position' takes no stride; these do: hand, certainty" in capsys.readouterr().err
    assert main(["train", "--data", "d", "--out", "r", "--stride", "seed=2"]) == 2
    assert "'seed' takes no stride" in capsys.readouterr().err
    assert main(["train", "--data", "d", "--out", "r", "--pose-points", "-1"]) == 2
    assert "--pose-points: -1 is out of range" in capsys.readouterr().err
    for bad in ("8,x", "8,0", ""):
        assert main(["train-segmenter", "--out", "r", "--widths", bad]) == 2
        assert "give positive whole numbers" in capsys.readouterr().err


def test_train_segmenter_widths_parse():
    parse = build_parser().parse_args
    assert parse("train-segmenter --out r".split()).widths == (8, 16, 32, 64, 64)
    assert parse("train-segmenter --out r --widths 8,16,32,96,128".split()).widths == (
        8,
        16,
        32,
        96,
        128,
    )


def test_synth_and_show_from_the_command_line(tmp_path, capsys):
    out = tmp_path / "d"
    assert (
        main(
            [
                "synth",
                "--out",
                str(out),
                "--objects",
                "1",
                "--types",
                "tumbler",
                "--val-types",
                "",
                "--quiet",
            ]
        )
        == 0
    )
    assert "observations: 24" in capsys.readouterr().out
    assert main(["show", str(out)]) == 0
    assert (out / "preview.png").exists() and (out / "summary.json").exists()


def test_synth_takes_the_cameras_range_and_the_loose_items(tmp_path, monkeypatch):
    from multigrasp.synth import generate

    class Made(Exception):
        pass

    def capture(cfg, *args, **kwargs):
        raise Made(cfg)

    monkeypatch.setattr(generate, "generate", capture)
    argv = ["synth", "--out", str(tmp_path), "--distance", "0.3,0.5", "--elevation", "40,80"]
    with pytest.raises(Made) as made:
        main([*argv, "--items", "0.7"])
    cfg = made.value.args[0]
    assert cfg.distance_m == (0.3, 0.5) and cfg.elevation_deg == (40.0, 80.0)
    assert cfg.items == 0.7


def test_errors_are_messages(tmp_path, capsys):
    assert main(["synth", "--out", str(tmp_path), "--objects", "0"]) == 2
    assert "--objects: 0 is out of range: give a whole number >= 1" in capsys.readouterr().err
    assert main(["show", str(tmp_path / "nothing")]) == 2
    assert "no dataset.json" in capsys.readouterr().err
    assert main(["recall", str(tmp_path / "x.png"), "--model", str(tmp_path)]) == 2
    assert "not a model directory" in capsys.readouterr().err


def test_recall_over_many_frames_keeps_every_result_and_skips_bad_ones(tmp_path, capsys):
    import json

    import numpy as np
    from PIL import Image

    from multigrasp.assets import SAMPLES

    frames = tmp_path / "frames"
    for sub in ("a", "b"):  # the same file name in two folders
        (frames / sub).mkdir(parents=True)
        (frames / sub / "mug.png").write_bytes((SAMPLES / "cylinder_mug_depth.png").read_bytes())
    Image.new("RGB", (8, 8)).save(frames / "a" / "photo.png")  # not depth
    np.save(frames / "a" / "mug.npy", np.zeros((0,)))  # same stem as a/mug.png, and empty
    inputs = [str(p) for p in sorted(frames.rglob("*.*"))]
    out = tmp_path / "out"
    code = main(
        ["recall", *inputs, "--intrinsics", str(SAMPLES / "intrinsics.json"), "--out", str(out)]
    )
    err = capsys.readouterr().err
    assert (
        code == 1 and "2 of 4 frame(s) failed" in err and "skipped: " in err and "photo.png" in err
    )
    made = sorted(p.name for p in out.iterdir())
    assert made == ["a__mug_png", "b__mug_png"]  # neither overwrote the other
    for d in made:
        rec = json.loads((out / d / "object_0" / "recall.json").read_text())
        assert len(rec["model"]["weights_sha256"]) == 64 and rec["frame"].endswith("mug.png")


def test_bad_flags_are_messages(tmp_path, capsys):
    from multigrasp.assets import SAMPLES

    frame = str(SAMPLES / "cylinder_mug_depth.png")
    k = str(SAMPLES / "intrinsics.json")
    assert main(["recall", frame, "--intrinsics", k, "--box", "1,2,3"]) == 2
    assert "four numbers" in capsys.readouterr().err
    assert main(["recall", frame, "--intrinsics", k, "--threads", "0"]) == 2
    assert "--threads: 0 is out of range: give a whole number >= 1" in capsys.readouterr().err
    (tmp_path / "K.json").write_text("null")
    assert (
        main(["recall", frame, "--intrinsics", str(tmp_path / "K.json"), "--out", str(tmp_path)])
        == 1
    )
    assert "expected a JSON object" in capsys.readouterr().err


def test_recall_writes_a_folder_per_object_unless_one_is_picked(tmp_path):
    import json

    import numpy as np

    depth = np.full((424, 512), 1000, np.uint16)
    depth[0:30, 0:40] = 950
    depth[200:240, 250:280] = 950
    np.save(tmp_path / "two.npy", depth.astype(np.float32))
    (tmp_path / "K.json").write_text('{"fx": 365, "fy": 365, "cx": 256, "cy": 212}')
    out = tmp_path / "out"
    args = ["recall", str(tmp_path / "two.npy"), "--intrinsics", str(tmp_path / "K.json")]
    assert main([*args, "--out", str(out), "--json-only"]) == 0
    got = sorted(p.name for p in (out / "two").iterdir())
    assert got == ["object_0", "object_1"]
    boxes = [json.loads((out / "two" / d / "recall.json").read_text())["object_box"] for d in got]
    assert boxes == [[250, 200, 280, 240], [0, 0, 40, 30]]
    # --pixel and --box pick one object, written to the frame's folder itself
    assert main([*args, "--out", str(tmp_path / "one"), "--json-only", "--pixel", "10,10"]) == 0
    one = json.loads((tmp_path / "one" / "two" / "recall.json").read_text())
    assert one["object_box"] == [0, 0, 40, 30]
    assert main([*args, "--out", str(tmp_path / "x"), "--pixel=-1,5"]) == 1  # refused
    assert main([*args, "--out", str(tmp_path / "x"), "--pixel", "1", "--box", "0,0,9,9"]) == 2


def test_hand_files_from_the_command_line(tmp_path, capsys):
    assert main(["hand", "--urdf", str(tmp_path / "u"), "--mjcf", str(tmp_path / "m")]) == 0
    assert (tmp_path / "u" / "multigrasp_hand.urdf").exists()
    assert (tmp_path / "m" / "multigrasp_hand.xml").exists()
    assert main(["hand"]) == 2 and "--urdf DIR" in capsys.readouterr().err
    assert main(["hand", "--urdf", str(tmp_path), "--scale", "9"]) == 2


def test_train_takes_several_datasets():
    one = train_config(build_parser().parse_args("train --data a --out r".split()))
    assert one.data == "a"  # a single dataset is recorded as before
    two = train_config(build_parser().parse_args("train --data a b --out r".split()))
    assert two.data == ["a", "b"]


def test_a_run_given_steps_for_some_networks_says_what_the_others_do():
    from multigrasp.cli.parser import build_parser
    from multigrasp.cli.train import default_steps_note
    from multigrasp.training.config import TrainConfig

    def note(*extra):
        argv = ["train", "--data", "d", "--out", "r", *extra]
        return default_steps_note(build_parser(argv).parse_args(argv))

    said = note("--position-steps", "6")
    for n in ("hand", "certainty", "pose"):
        assert f"{n} trains its default {TrainConfig.defaults()[f'{n}_steps']}" in said
    assert "position trains" not in said
    assert note("--steps", "6") is None and note() is None
    assert note("--position-steps", "6", "--only", "position") is None


def test_each_flag_says_its_default_once():
    import argparse
    import re

    parser = build_parser()
    (sub,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    for verb, p in sub.choices.items():
        # each option's entry runs from its line ("  --flag ...") to the next one's
        entries = re.split(r"\n(?=  -)", p.format_help())
        for entry in entries:
            assert entry.count("(default:") <= 1, f"multigrasp {verb} --help: {entry}"
