"""Speed on this machine: ``timing`` (``multigrasp bench``: recall latency against its
floor, the stream, training steps, synthesis) and ``peers`` (GG-CNN and GR-ConvNet as
published, timed beside it)."""
