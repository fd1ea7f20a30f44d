"""Figures of a run (matplotlib, PNG, no display needed), like the paper's
"Output convergence" and "Error convergence" figures plus a log-scale error plot with the
switching intervals shaded and the empty-graph intervals marked."""
from __future__ import annotations

from pathlib import Path

import numpy as np


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def outputs_and_references(fd, res):
    """y_i = Ds x_i and its reference -(Dw w_i + D0 x0), so that e_i = y_i - reference."""
    out = {}
    for a in fd.scenario.agents:
        b = fd.agents[a.id]
        y = res.x[a.id] @ b.Ds.T
        ref = -(res.x0 @ b.D0.T)
        if b.q:
            ref -= res.w[a.id] @ b.Dw.T
        out[a.id] = (y, ref)
    return out


def save_figures(fd, res, path: str | Path) -> list[Path]:
    """Write PATH (outputs), PATH-error.png and PATH-logerror.png; return the paths."""
    plt = _plt()
    path = Path(path)
    stem = path.with_suffix("")
    paths = [path, Path(f"{stem}-error.png"), Path(f"{stem}-logerror.png")]
    t = res.t
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    yr = outputs_and_references(fd, res)
    fig, ax = plt.subplots(figsize=(9, 5))
    for c, (aid, (y, ref)) in enumerate(yr.items()):
        col = colours[c % len(colours)]
        ax.plot(t, y[:, 0], color=col, label=f"$y_{aid}$")
        ax.plot(t, ref[:, 0], color=col, ls="--", lw=1, label=f"reference of agent {aid}")
    ax.set_xlabel("t (s)"); ax.set_ylabel("output"); ax.set_title(f"{res.scenario}: output convergence")
    ax.legend(ncol=3, fontsize=8); ax.grid(alpha=0.3)
    fig.tight_layout(); fig.savefig(paths[0], dpi=120); plt.close(fig)

    fig, ax = plt.subplots(figsize=(9, 5))
    for c, aid in enumerate(res.ids):
        ax.plot(t, res.e[aid][:, 0], color=colours[c % len(colours)], label=f"$e_{aid}$")
    ax.set_xlabel("t (s)"); ax.set_ylabel("$e_i$"); ax.set_title(f"{res.scenario}: error convergence")
    ax.legend(); ax.grid(alpha=0.3)
    fig.tight_layout(); fig.savefig(paths[1], dpi=120); plt.close(fig)

    fig, ax = plt.subplots(figsize=(9, 5))
    _shade_switching(ax, fd, res)
    for c, aid in enumerate(res.ids):
        mag = np.maximum(np.max(np.abs(res.e[aid]), axis=1), 1e-17)
        ax.semilogy(t, mag, color=colours[c % len(colours)], label=f"$|e_{aid}|$")
    ax.set_xlabel("t (s)"); ax.set_ylabel("$|e_i|$ (log)")
    ax.set_title(f"{res.scenario}: |e_i|; shaded: graph intervals, hatched red: empty-graph intervals")
    ax.legend(loc="upper right"); ax.grid(alpha=0.3, which="both")
    fig.tight_layout(); fig.savefig(paths[2], dpi=120); plt.close(fig)
    return paths


def _shade_switching(ax, fd, res):
    graphs = fd.graphs
    names = list(fd.scenario.graphs)
    greys = {g: 0.06 + 0.08 * (k % 3) for k, g in enumerate(names)}
    k, steps = 0, res.steps
    while k < steps:
        g = res.graph[k]
        k1 = k
        while k1 < steps and res.graph[k1] == g:
            k1 += 1
        t0, t1 = res.t[k], res.t[k1 - 1] + res.dt
        if graphs[g]["spanning_tree"]:
            ax.axvspan(t0, t1, color="k", alpha=greys[g], lw=0)
        else:
            ax.axvspan(t0, t1, facecolor="none", edgecolor="tab:red", hatch="//", alpha=0.5, lw=0)
        k = k1
