"""Plots of a run folder as PNG, in the style of the seed's figures.

- ``fig8_pnd_maps.png``: mean P_ND per depth column at the snapshots, the path so far
  coloured by iteration and thin lines to the centroid of the winning stimuli (Fig. 8);
- ``fig9_mean_pnd.png``: mean P_ND vs iteration (Fig. 9), over the whole area and over
  the cells sensed so far (the seed's measure);
- ``fig12_clusters.png``: which memory cluster was created, merged or replaced when
  (Fig. 12);
- ``paths.png``: every vessel's path over the final map.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from services.runs.jsonl import read_jsonl

__all__ = ["plot_run"]


def _load(run: Path):
    summary = json.loads((run / "summary.json").read_text())
    scenario = json.loads((run / "scenario.json").read_text())
    traj = read_jsonl(run / "trajectory.jsonl", missing_ok=False)
    snaps = np.load(run / "snapshots.npz")
    return summary, scenario, traj, snaps


def _paths(traj, summary):
    out = {}
    for vid in summary["vessels"]:
        rows = [r for r in traj if r["vessel"] == vid]
        out[vid] = (np.array([r["iteration"] for r in rows]), np.array([r["position"][:2] for r in rows]),
                    [r.get("centroid") for r in rows])
    return out


def plot_run(run_dir) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    run = Path(run_dir)
    summary, scenario, traj, snaps = _load(run)
    shape = tuple(int(v) for v in snaps["grid_shape"])
    sx, sy = scenario["grid"]["size_m"][:2]
    extent = (0, sx / 1000, 0, sy / 1000)
    paths = _paths(traj, summary)
    written = []
    its = sorted(int(k.split("_")[-1]) for k in snaps.files if k.startswith("p_global_"))
    show = its if len(its) <= 6 else [its[int(round(i))] for i in np.linspace(0, len(its) - 1, 6)]

    fig, axes = plt.subplots(2, 3, figsize=(13, 8.5), constrained_layout=True)
    for ax in axes.ravel()[len(show):]:
        ax.axis("off")
    for ax, it in zip(axes.ravel(), show):
        col = snaps[f"p_global_{it}"].reshape(shape).mean(axis=2)
        im = ax.imshow(col.T, origin="lower", extent=extent, vmin=0, vmax=max(0.7, float(col.max())), cmap="jet")
        for vid, (iters, pos, cents) in paths.items():
            sel = iters <= it
            if sel.any():
                ax.scatter(pos[sel, 0] / 1000, pos[sel, 1] / 1000, c=iters[sel], s=5, cmap="autumn",
                           vmin=0, vmax=summary["iterations"])
                for k in np.flatnonzero(sel)[::3]:
                    c = cents[k]
                    if c is not None:
                        ax.plot([pos[k, 0] / 1000, c[0] / 1000], [pos[k, 1] / 1000, c[1] / 1000], "w-", lw=0.3,
                                alpha=0.5)
        ax.set_title(f"iteration {it}: mean P_ND {snaps[f'p_global_{it}'].mean():.3f}")
        ax.set_xlabel("x (km)")
        ax.set_ylabel("y (km)")
    fig.colorbar(im, ax=axes, shrink=0.6, label="mean P_ND of the depth column")
    fig.suptitle(f"{summary['scenario']}: path over mean P_ND per depth column (cf. Fig. 8)")
    written.append(run / "plots" / "fig8_pnd_maps.png")
    fig.savefig(written[-1], dpi=90)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(7, 4.5), constrained_layout=True)
    ax.plot(summary["mean_p_by_iteration"], label="mean P_ND, whole area")
    ax.plot(summary["mean_p_sensed_by_iteration"], "--", label="mean P_ND, cells sensed so far (seed's Fig. 9)")
    for key, height in (("t80", 0.95), ("t90", 0.85)):  # staggered: the two can be close
        if summary[key] is not None:
            ax.axvline(summary[key], color="grey", lw=0.8, ls=":")
            ax.text(summary[key], summary["mean_p_initial"] * height, f" {key}={summary[key]}", fontsize=8)
    ax.set_xlabel(f"iteration ({summary['dt_s']:.0f} s each)")
    ax.set_ylabel("mean P_ND")
    ax.set_ylim(0, summary["mean_p_initial"] * 1.05)
    ax.legend()
    ax.set_title(f"{summary['scenario']}: probability reduction (cf. Fig. 9)")
    written.append(run / "plots" / "fig9_mean_pnd.png")
    fig.savefig(written[-1], dpi=90)
    plt.close(fig)

    # the sonar depth each vessel sailed at (speculation may change it) beside how each
    # target depth level was cleared: why a vessel went deeper, and what it bought
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 6.5), sharex=True, constrained_layout=True)
    for vid in summary["vessels"]:
        rows = [r for r in traj if r["vessel"] == vid]
        ax1.step([r["iteration"] for r in rows], [r["sonar_depth_m"] for r in rows], where="post", label=vid)
    ax1.invert_yaxis()
    ax1.set_ylabel("sonar depth (m)")
    ax1.legend(fontsize=8, ncol=min(6, len(summary["vessels"])))
    ax1.set_title(f"{summary['scenario']}: sonar depth, and mean P_ND by target depth")
    levels = scenario["grid"]["depths_m"]
    by_level = np.array([snaps[f"p_global_{it}"].reshape(shape).mean(axis=(0, 1)) for it in its])  # (T, nz)
    for k, d in enumerate(levels):
        ax2.plot(its, by_level[:, k], "-", label=f"targets at {d:.0f} m")
    ax2.set_xlabel("iteration")
    ax2.set_ylabel("mean P_ND of the level")
    ax2.set_ylim(0, max(0.05, float(by_level.max()) * 1.05))
    ax2.legend(fontsize=7, ncol=2 if len(levels) <= 8 else 3)
    written.append(run / "plots" / "sonar_depth.png")
    fig.savefig(written[-1], dpi=90)
    plt.close(fig)

    rules = read_jsonl(run / "rules.jsonl", missing_ok=False)
    vids = summary["vessels"]
    fig, axes = plt.subplots(len(vids), 1, figsize=(8, 2.6 * len(vids) + 0.8), squeeze=False, constrained_layout=True)
    marks = {"created": ("o", "tab:green"), "merged": (".", "tab:blue"), "replaced": ("x", "tab:red"),
             "adopted": ("^", "tab:purple")}
    for ax, vid in zip(axes[:, 0], vids):
        rr = [r for r in rules if r["vessel"] == vid and r["row"] == "rt" and r["event"] in marks]
        for ev, (m, c) in marks.items():
            pts = [(r["iteration"], r["slot"] + 1) for r in rr if r["event"] == ev]
            if pts:
                a = np.array(pts)
                ax.scatter(a[:, 0], a[:, 1], marker=m, c=c, s=18 if m != "." else 8, label=ev)
        ax.set_ylabel(f"{vid}: cluster")
        ax.set_xlim(-1, summary["iterations"] + 1)
        ax.set_ylim(0.5, max([r["slot"] + 1 for r in rr] + [1]) + 0.5)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="upper left", fontsize=7, ncol=4)
    axes[-1, 0].set_xlabel("iteration")
    fig.suptitle("reactive memory: cluster updates and replacements (cf. Fig. 12)")
    written.append(run / "plots" / "fig12_clusters.png")
    fig.savefig(written[-1], dpi=90)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(7, 6.3), constrained_layout=True)
    last = its[-1]
    col = snaps[f"p_global_{last}"].reshape(shape).mean(axis=2)
    im = ax.imshow(col.T, origin="lower", extent=extent, vmin=0, vmax=0.7, cmap="Greys")
    for vid, (iters, pos, _) in paths.items():
        ax.plot(pos[:, 0] / 1000, pos[:, 1] / 1000, "-", lw=1.2, label=vid)
        ax.plot(pos[0, 0] / 1000, pos[0, 1] / 1000, "o", ms=5, color=ax.lines[-1].get_color())
    ax.set_xlim(extent[0], extent[1])
    ax.set_ylim(extent[2], extent[3])
    ax.set_xlabel("x (km)")
    ax.set_ylabel("y (km)")
    ax.legend(fontsize=8)
    fig.colorbar(im, ax=ax, shrink=0.7, label="final mean P_ND of the depth column")
    ax.set_title(f"{summary['scenario']} ({summary['planner']}, sharing {summary['sharing']}): paths, "
                 f"final mean P_ND {summary['mean_p_final']:.3f}")
    written.append(run / "plots" / "paths.png")
    fig.savefig(written[-1], dpi=90)
    plt.close(fig)
    return written
