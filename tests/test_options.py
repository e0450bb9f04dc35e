"""Every number an option takes is checked in one place (cli/options.py): a new option
cannot skip it, --help states each range, and out-of-range values are refused."""

import argparse

import pytest

from multigrasp.cli import main
from multigrasp.cli.options import (
    COUNT,
    NON_NEGATIVE,
    POSITIVE,
    SHARE,
    WHOLE,
    Interval,
    Ranged,
)
from multigrasp.cli.parser import build_parser


def _subcommands():
    parser = build_parser()
    (sub,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return sub.choices


def test_every_numeric_option_is_ranged_and_its_help_says_the_range():
    for name, sp in _subcommands().items():
        for action in sp._actions:
            assert action.type not in (int, float), f"{name} {action.option_strings}: unranged"
        text = " ".join(sp.format_help().split())
        for action in sp._actions:
            if isinstance(action.type, (Ranged, Interval)):
                assert f"[{action.type.text}]" in text, (name, action.option_strings)


@pytest.mark.parametrize(
    ("kind", "good", "bad"),
    [
        (COUNT, ["1", "7"], ["0", "-5", "1.5", "x", ""]),
        (WHOLE, ["0", "3"], ["-1", "nan"]),
        (POSITIVE, ["0.5", "1e-3"], ["0", "-1", "nan", "inf", "x"]),
        (NON_NEGATIVE, ["0", "2.5"], ["-0.1", "nan"]),
        (SHARE, ["0", "1", "0.3"], ["1.01", "-0.2"]),
    ],
)
def test_each_range_takes_what_is_in_it_and_refuses_the_rest(kind, good, bad):
    for text in good:
        assert kind(text) == kind.kind(text)
    for text in bad:
        with pytest.raises(argparse.ArgumentTypeError):
            kind(text)


def test_an_interval_takes_lo_hi_inside_its_bounds_and_refuses_the_rest():
    distance = Interval(0.3, 4.0)
    assert distance("0.3,0.5") == (0.3, 0.5)
    assert distance("1,1") == (1.0, 1.0)
    for text in ["0.5,0.3", "0.2,0.5", "1,5", "1", "1,2,3", "a,b", ""]:
        with pytest.raises(argparse.ArgumentTypeError):
            distance(text)


@pytest.mark.parametrize(
    "argv",
    [
        "synth --out o --distance 0.1,0.5",
        "synth --out o --elevation 30,100",
        "eval --clutter -1",
        "eval --clutter 0",
        "eval --tol-px -1",
        "eval --max-views 0",
        "eval --views 0",
        "train --data d --out r --steps 0",
        "train --data d --out r --position-steps 0",
        "train --data d --out r --channels 0",
        "train --data d --out r --lr 0",
        "train-segmenter --out r --steps 0",
        "train-segmenter --out r --tables 0",
        "train-segmenter --out r --tables -5",
        "train-segmenter --out r --batch 0",
        "synth --out o --neighbours 1.5",
        "recall x.png --depth-scale 0",
        "bench --frames 0",
        "show d --rows 0",
    ],
)
def test_out_of_range_options_are_refused_before_anything_runs(argv, capsys):
    assert main(argv.split()) == 2
    assert "out of range" in capsys.readouterr().err


def test_the_one_line_helps_are_the_subcommands_own():
    """multigrasp --help shows HELP without building the subcommands: the same words."""
    from multigrasp.cli.parser import HELP, VERBS

    full = _subcommands()
    assert set(HELP) == set(VERBS) == set(full)
    parser = build_parser()
    (sub,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    for action in sub._choices_actions:
        assert HELP[action.dest] == action.help, action.dest


def test_only_the_subcommand_named_is_built():
    lean = build_parser(["--help"])
    (sub,) = [a for a in lean._actions if isinstance(a, argparse._SubParsersAction)]
    assert all(len(sp._actions) == 1 for sp in sub.choices.values())  # -h alone
    one = build_parser(["recall", "x.png"])
    (sub,) = [a for a in one._actions if isinstance(a, argparse._SubParsersAction)]
    assert len(sub.choices["recall"]._actions) > 5 and len(sub.choices["train"]._actions) == 1
