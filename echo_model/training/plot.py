"""`echo-train plot RUN --out curves.png`: the curves of RUN/metrics.jsonl, one panel per logged quantity."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from echo_data.store.errors import DatasetError
from echo_model.training.metrics import METRICS, read_metrics

NOT_PLOTTED = ("step", "time_s")


def plot_run(run: Path | str, out: Path | str, smooth: int = 25) -> str:
    """Write the run's curves to `out` (PNG): every logged term against the step, raw and as a running mean over
    `smooth` steps. Returns a one-line summary. DatasetError when the run has no metric lines."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    run, out = Path(run), Path(out)
    rows = read_metrics(run)
    if not rows:
        raise DatasetError(run / METRICS, "no metric lines", "pass a run directory made by echo-train pretrain/policy")
    names = [k for k in rows[-1] if k not in NOT_PLOTTED]
    steps = np.array([r["step"] for r in rows])
    cols = min(3, len(names))
    fig, axes = plt.subplots(math.ceil(len(names) / cols), cols, figsize=(4.2 * cols, 3 * math.ceil(len(names) / cols)),
                             squeeze=False)
    for ax, name in zip(axes.flat, names):
        values = np.array([r.get(name, np.nan) for r in rows], dtype=float)
        ax.plot(steps, values, color="0.75", linewidth=0.8)
        if len(values) >= smooth:
            mean = np.convolve(values, np.ones(smooth) / smooth, mode="valid")
            ax.plot(steps[smooth - 1:], mean, color="C0", linewidth=1.5, label=f"mean of {smooth}")
            ax.legend(fontsize=7)
        ax.set_title(name, fontsize=10)
        ax.set_xlabel("step", fontsize=8)
        ax.tick_params(labelsize=7)
        if name == "lr":
            ax.ticklabel_format(axis="y", style="sci", scilimits=(0, 0))
    for ax in list(axes.flat)[len(names):]:
        ax.axis("off")
    fig.suptitle(f"{run.name}: {len(rows)} logged steps", fontsize=11)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return f"plotted {len(names)} curves over {len(rows)} steps of {run} -> {out}"
