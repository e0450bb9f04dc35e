"""Measuring a model: ``metrics`` (pure scorers), ``config`` (what eval measures with),
``evaluate`` (a dataset's splits, like the paper's Fig. 9), ``scanned`` (scanned meshes
rendered like the training data), ``clutter`` (synthetic tables), ``real`` (labelled
real frames), ``report`` (Markdown and the files eval writes); speed is ``bench/``."""
