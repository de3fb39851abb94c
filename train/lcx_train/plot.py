"""Learning-curve PNG from a run's progress.csv and episodes.csv."""

from __future__ import annotations

import csv
import os


def _read(path):
    if not os.path.exists(path):
        return []
    with open(path) as f:
        return list(csv.DictReader(f))


def _f(x):
    try:
        return float(x)
    except (TypeError, ValueError):
        return float("nan")


def plot_run(run_dir, out=None):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    prog = _read(os.path.join(run_dir, "progress.csv"))
    eps = _read(os.path.join(run_dir, "episodes.csv"))
    fig, axes = plt.subplots(2, 2, figsize=(11, 7))
    ax = axes[0][0]
    if eps:
        xs = [_f(r["steps"]) for r in eps]
        ax.plot(xs, [_f(r["return"]) for r in eps], ".", ms=3, alpha=0.5, label="episode return")
        ax.set_xlabel("agent steps")
        ax.set_title("episode return (all agents, individual + group)")
    ax = axes[0][1]
    if eps:
        for k, lab in (("c0", "0-simplices"), ("c1", "1-simplices"), ("c2", "2-simplices"), ("observations", "observations")):
            ax.plot(xs, [_f(r[k]) for r in eps], ".", ms=3, alpha=0.5, label=lab)
        ax.set_yscale("symlog")
        ax.legend()
        ax.set_title("complex at episode end")
    ax = axes[1][0]
    if prog:
        xp = [_f(r["steps"]) for r in prog]
        for k in ("policy_loss", "entropy"):
            ax.plot(xp, [_f(r[k]) for r in prog], label=k)
        ax.legend()
        ax.set_xlabel("agent steps")
    ax = axes[1][1]
    if prog:
        ax.plot(xp, [_f(r["stage"]) for r in prog], label="stage")
        ax.plot(xp, [_f(r["obstacles"]) for r in prog], label="obstacles")
        ax.plot(xp, [10 * _f(r["destroy"]) for r in prog], label="10 x p_l")
        ax.legend()
        ax.set_title("curriculum")
    fig.tight_layout()
    out = out or os.path.join(run_dir, "learning_curve.png")
    fig.savefig(out, dpi=80)
    plt.close(fig)
    return out
