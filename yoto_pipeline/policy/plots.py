"""The loss curve PNG written beside each checkpoint: per-step loss against observations seen (the
budget that matters on a CPU, DESIGN.md), with a moving average, log scale."""
from __future__ import annotations

import io

import numpy as np


def loss_curve_png(losses: np.ndarray, batch_size: int, title: str) -> bytes:
    import matplotlib
    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    losses = np.asarray(losses, dtype=np.float64)
    fig = Figure(figsize=(6.4, 3.6), dpi=100)
    ax = fig.add_subplot(1, 1, 1)
    if losses.size:
        x = (np.arange(losses.size) + 1) * batch_size
        ax.plot(x, losses, color="0.75", linewidth=0.8, label="step")
        win = max(1, losses.size // 50)
        if win > 1:
            smooth = np.convolve(losses, np.ones(win) / win, mode="valid")
            ax.plot(x[win - 1:], smooth, color="C0", linewidth=1.6, label=f"mean of {win}")
        if np.all(losses > 0):
            ax.set_yscale("log")
        ax.legend(loc="upper right", fontsize=8)
    ax.set_xlabel("observations seen")
    ax.set_ylabel("diffusion loss")
    ax.set_title(title, fontsize=10)
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()
