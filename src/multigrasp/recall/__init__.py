"""Recall: a depth frame -> the objects on its support -> every grasping method of each
(``recaller``), the networks on a batch of crops (``networks``), what recall returns
(``results``), the files it writes (``outputs``) and its 3-D scene (``scene``)."""

from multigrasp.recall.recaller import Recaller, set_threads

__all__ = ["Recaller", "set_threads"]
