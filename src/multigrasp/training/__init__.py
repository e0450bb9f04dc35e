"""Training (the paper's Fig. 2 and Fig. 5): phi with Eq. 1-2, then psi with Eq. 3 on
(x, phi(x)^k) and Phi with Eq. 4 on every channel of the trained phi.

``config`` holds the settings, ``stages`` what is each network's own, ``loop`` the one
loop they share, ``data`` the batches, ``checkpoint`` and ``log`` the run directory's
files. A run directory holds checkpoints, a CSV log, TensorBoard scalars, the loss
figure and, once every network is trained, the model directory ``RUN/model``.
"""
