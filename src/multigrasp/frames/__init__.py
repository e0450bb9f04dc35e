"""Depth frames and the objects in them: reading files (``depth``), the support plane
(``support``), masks and regions (``masks``), finding the objects (``objects``),
splitting touching ones (``split``) and the learned splitter (``segmenter``)."""
