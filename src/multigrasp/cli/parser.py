"""The ``multigrasp`` arguments: one module per subcommand (``cli/<verb>.py``, its flags
and its call); this one puts them together, building only the subcommand named."""

from __future__ import annotations

import argparse

from multigrasp import __version__
from multigrasp.cli import (
    bench,
    export,
    hand,
    recall,
    show,
    synth,
    train,
    train_segmenter,
    view,
)
from multigrasp.cli import eval as eval_
from multigrasp.cli.options import HelpFormatter

HELP = {  # shown by multigrasp --help without building every subcommand
    "synth": "generate a synthetic dataset of grasp observations",
    "train-segmenter": "render cluttered tables and train the segmenter that tells touching "
    "objects apart",
    "train": "train the position, hand, certainty, pose networks",
    "recall": "recall grasping methods on depth frames",
    "view": "show a recall's points and posed hands in the browser (3-D, local)",
    "eval": "measure a model like the paper's Fig. 9, and more",
    "bench": "recall latency, training and synthesis speed",
    "export": "write the networks as ONNX",
    "hand": "write the kinematic hand as URDF and/or MuJoCo MJCF",
    "show": "preview figure and summary of a dataset",
}


VERBS = {  # each subcommand and the module that holds its flags (add) and its call (run)
    "synth": synth,
    "train-segmenter": train_segmenter,
    "train": train,
    "recall": recall,
    "view": view,
    "eval": eval_,
    "bench": bench,
    "export": export,
    "hand": hand,
    "show": show,
}


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The ``multigrasp`` parser. With ``argv``, only the subcommand it names gets its
    flags (the others their one-line help): the flags' defaults import the networks,
    the generator and OpenCV, which ``multigrasp --help`` does not need."""
    p = argparse.ArgumentParser(
        prog="multigrasp",
        description="Recall several grasping methods (position, certainty, hand shape) "
        "from one depth image; make the data, train, measure.",
    )
    p.add_argument("--version", action="version", version=f"multigrasp {__version__}")
    p.add_argument("-v", "--verbose", action="store_true", help="log debug messages")
    sub = p.add_subparsers(dest="command", required=True)
    named = None if argv is None else next((a for a in argv if a in VERBS), "")
    for name, add in VERBS.items():
        if named is None or named == name:
            add.add(sub, HelpFormatter)
        else:
            sub.add_parser(name, help=HELP[name])
    return p
