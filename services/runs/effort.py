"""Where a run's vessel time went (:func:`world.measures.sweep_effort`), read from a run
folder: the per-iteration map of view.npz, the positions of trajectory.jsonl and the
scenario's T_physical; up to t90 (or the run's end when t90 was not reached). Printed by
``orgsearch replay`` and drawn as ``plots/effort.png``: one band per vessel, each
iteration coloured by its class."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from services.runs.jsonl import read_jsonl
from services.runs.run_folder import VIEW_FILE
from world.measures import EFFORT_CLASSES, sweep_effort

__all__ = ["run_effort", "effort_lines", "plot_effort"]

#: the band colours, in EFFORT_CLASSES' order
_COLOURS = ("#2a9d3f", "#8ecae6", "#f4a261", "#c0392b")


def _inputs(run: Path):
    summary = json.loads((run / "summary.json").read_text())
    scenario = json.loads((run / "scenario.json").read_text())
    view = np.load(run / VIEW_FILE)
    nx, ny, nz = (int(v) for v in view["shape"])
    p = view["p"].astype(float) / 255.0  # round(P_ND * 255) a cell
    col_p = p.reshape(p.shape[0], nx, ny, nz).mean(axis=3).reshape(p.shape[0], nx * ny)
    cx, cy = scenario["grid"]["cell_m"][:2]
    x, y = np.meshgrid((np.arange(nx) + 0.5) * cx, (np.arange(ny) + 0.5) * cy, indexing="ij")
    col_xy = np.stack([x.ravel(), y.ravel()], axis=1)
    T = p.shape[0] - 1
    tracks = {vid: np.full((T, 2), np.nan) for vid in summary["vessels"]}
    for r in read_jsonl(run / "trajectory.jsonl", missing_ok=False):
        it = int(r["iteration"])
        if r["vessel"] in tracks and 1 <= it <= T:
            tracks[r["vessel"]][it - 1] = r["position"][:2]
    return summary, scenario, col_p, col_xy, tracks


def run_effort(run_dir) -> dict | None:
    """:func:`world.measures.sweep_effort` of a run folder, up to its t90 (or its last
    iteration); a vessel's iterations without a position (gone) count as transit. None
    for a folder without every iteration's map (view.npz)."""
    run = Path(run_dir)
    if not (run / VIEW_FILE).exists():
        return None
    summary, scenario, col_p, col_xy, tracks = _inputs(run)
    T = col_p.shape[0] - 1
    until = summary.get("t90") or T
    until = max(1, min(int(until), T))
    far = np.array([1e12, 1e12])  # no position: nothing within reach
    tracks = {v: np.where(np.isfinite(xy), xy, far) for v, xy in tracks.items()}
    out = sweep_effort(col_p, col_xy, tracks, float(scenario["sensing"]["t_physical_m"]), until)
    out["reached_t90"] = summary.get("t90") is not None
    return out


def effort_lines(e: dict) -> list[str]:
    """The effort as a few lines of text."""
    head = f"up to t90 ({e['until']})" if e.get("reached_t90", True) else f"up to the end ({e['until']}, no t90)"
    share = ", ".join(f"{name} {e['share'][name]:.2f}" for name in EFFORT_CLASSES)
    b = e["thirds"]
    rates = ", ".join(f"{b[k]}-{b[k + 1]}: {r:.2f}" if r is not None else f"{b[k]}-{b[k + 1]}: -"
                      for k, r in enumerate(e["swept_per_vessel_iteration"]))
    last = e["share_by_third"][-1]
    tail = ", ".join(f"{name} {last[name]:.2f}" for name in EFFORT_CLASSES)
    return [f"vessel time {head}: {share}",
            f"  in the last third ({b[2]}-{b[3]}): {tail}",
            f"  columns swept per vessel-iteration by thirds: {rates}"]


def plot_effort(run_dir, e: dict | None = None) -> Path:
    """plots/effort.png: each vessel's iterations up to t90 coloured by class."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    run = Path(run_dir)
    e = e or run_effort(run)
    if e is None:
        raise FileNotFoundError(f"{run / VIEW_FILE}: the effort needs every iteration's map")
    summary = json.loads((run / "summary.json").read_text())
    u = e["until"]
    rows = [e["series"][vid] for vid in summary["vessels"]]
    fig, ax = plt.subplots(figsize=(10, 0.6 * len(rows) + 1.6), constrained_layout=True)
    ax.imshow(np.array(rows), aspect="auto", cmap=ListedColormap(_COLOURS), vmin=-0.5, vmax=3.5,
              extent=(0.5, u + 0.5, len(rows) - 0.5, -0.5), interpolation="nearest")
    ax.set_yticks(range(len(rows)), summary["vessels"])
    ax.set_xlabel("iteration")
    ax.legend(handles=[Patch(color=c, label=f"{n} {e['share'][n]:.2f}") for n, c in zip(EFFORT_CLASSES, _COLOURS)],
              loc="upper center", bbox_to_anchor=(0.5, -0.35 if len(rows) < 3 else -0.15), ncol=4, fontsize=8)
    ax.set_title(f"{summary['scenario']} ({summary.get('planner', 'org')}): where the vessel time went "
                 f"up to iteration {u}")
    path = run / "plots" / "effort.png"
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
