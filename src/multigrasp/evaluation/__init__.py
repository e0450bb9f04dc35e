"""Measuring a model: ``metrics`` (pure scorers), ``evaluate`` (a dataset's splits, like
the paper's Fig. 9), ``scanned`` (scanned meshes rendered like the training data),
``report`` (Markdown and the files eval writes), ``bench`` (speed on this machine)."""
