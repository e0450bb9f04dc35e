"""The command line: arguments reach the library; errors are messages, not tracebacks."""

from multigrasp.cli import build_parser, main, train_config


def test_train_flags_reach_the_config():
    args = build_parser().parse_args(
        "train --data d --out r --position-steps 7 --hand-steps 5 --certainty-steps 3 "
        "--channels 4 --batch-size 16 --relaxed-wta 0.05 --teacher-forcing --w 0.5 "
        "--wta-warmup 7".split()
    )
    cfg = train_config(args)
    assert (cfg.position_steps, cfg.hand_steps, cfg.certainty_steps) == (7, 5, 3)
    assert cfg.position["channels"] == 4 and cfg.batch_size == 16
    assert cfg.relaxed_wta == 0.05 and cfg.teacher_forcing
    assert cfg.w == 0.5 and cfg.wta_warmup_steps == 7
    cfg = train_config(build_parser().parse_args("train --data d --out r --steps 9".split()))
    assert (cfg.position_steps, cfg.hand_steps, cfg.certainty_steps) == (9, 9, 9)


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


def test_errors_are_messages(tmp_path, capsys):
    assert main(["synth", "--out", str(tmp_path), "--objects", "0"]) == 2
    assert "objects must be at least 1" in capsys.readouterr().err
    assert main(["show", str(tmp_path / "nothing")]) == 2
    assert "no dataset.json" in capsys.readouterr().err
    assert main(["recall", str(tmp_path / "x.png"), "--model", str(tmp_path)]) == 2
    assert "not a model directory" in capsys.readouterr().err
