"""Rendering: the figures a roboticist looks at first, from the per-frame outputs of each
test run (:func:`tinyplaces.experiments.runs.run_outputs`). Nothing is computed here.

- :func:`figure_path`: the robot's path on the floor (``x``, ``y`` from the frame names,
  metres, equal aspect), each frame coloured by its predicted room, the wrongly recognised
  frames marked with black crosses, and the true rooms as a faint background. Real COLD
  has no floor-plan file, so the background is drawn from the frames themselves: every
  point of the floor within ``radius`` of the path takes the true room of the nearest
  frame.
- :func:`figure_timeline`: for one run, each room's probability over time (single frame,
  and filtered by the HMM), the threshold line, the decisions as coloured strips on top
  (``unknown`` grey, ``novel`` black) and the true room as a band underneath.

A room has one colour in every figure (:func:`room_colors`). Figures are matplotlib
Figures (no pyplot); :func:`plot_runs` saves them at 200 dpi.
"""

import functools
import re
from pathlib import Path

import numpy as np

from tinyplaces._format import pct
from tinyplaces._progress import report
from tinyplaces.exceptions import InputError
from tinyplaces.experiments._figures import new_figure, room_name, save

__all__ = ["figure_path", "figure_timeline", "plot_runs", "room_colors"]

# One colour per COLD room category, the same in every figure.
ROOM_COLORS = {
    "CR": "#1f77b4", "PA": "#ff7f0e", "1PO": "#2ca02c", "2PO": "#d62728",
    "LO": "#9467bd", "KT": "#8c564b", "TL": "#e377c2", "ST": "#bcbd22",
    "LAB": "#17becf", "TR": "#393b79", "RL": "#e7ba52", "CNR": "#843c39",
}
# Rooms of other data sets (photograph classes, full labels such as 2PO1-A), in sorted order.
OTHER_COLORS = ("#637939", "#7b4173", "#3182bd", "#e6550d", "#31a354", "#756bb1",
                "#a55194", "#ad494a", "#8ca252", "#6baed6", "#fd8d3c", "#74c476")
# Answers that are no room: below the threshold, and (later) a place never seen in training.
SPECIAL_COLORS = {"unknown": "0.72", "novel": "0.0"}
KIND_NAMES = {"single": "single frame", "filtered": "HMM filter"}


def room_colors(rooms, unknown_label="unknown"):
    """The colour of each room (and of ``unknown_label`` / ``novel``), one per name.

    COLD's room categories have fixed colours (:data:`ROOM_COLORS`); any other room takes
    the next of :data:`OTHER_COLORS` in sorted order, so one call gives consistent colours
    for every figure drawn from it.

    Returns
    -------
    dict mapping each name of ``rooms`` (and ``unknown_label``, ``"novel"``) to a colour.
    """
    names = sorted({str(r) for r in rooms})
    special = {unknown_label: SPECIAL_COLORS["unknown"], "novel": SPECIAL_COLORS["novel"]}
    others = [r for r in names if r not in ROOM_COLORS and r not in special]
    colors = {r: c for r, c in ROOM_COLORS.items() if r in names}   # in COLD's order
    colors.update({r: OTHER_COLORS[i % len(OTHER_COLORS)] for i, r in enumerate(others)})
    colors.update(special)
    return colors


def _colors_of(runs):
    rooms = set()
    for run in runs:
        rooms |= set(np.asarray(run["classes"]).tolist()) | set(run["true"].tolist())
        for d in run["decisions"].values():
            rooms |= set(np.asarray(d).tolist())
    return room_colors(rooms, runs[0]["unknown_label"] if runs else "unknown")


def _ordered(names, colors):
    """``names`` in the order of ``colors`` (COLD's rooms, the others, unknown, novel)."""
    names = set(names)
    return [r for r in colors if r in names] + sorted(names - set(colors))


def _legend_handles(names, colors):
    from matplotlib.patches import Patch

    return [Patch(facecolor=colors.get(r, "white"), edgecolor="0.3", linewidth=0.3,
                  label=room_name(r)) for r in _ordered(names, colors)]


_pct = functools.partial(pct, unit=" %")


def _title(run, model):
    model = run.get("model", model)
    cond = f" ({run['condition']})" if run["condition"] else ""
    return f"{run['run']}{cond}" + (f" — {model}" if model else "")


# -- the path on the floor ---------------------------------------------------------------

def _true_room_map(x, y, true, colors, radius, cell):
    """RGBA image of the floor: the true room of the nearest frame, lightened, where a
    frame is within ``radius`` metres; transparent elsewhere. Returns (image, extent)."""
    from matplotlib.colors import to_rgb
    from scipy.spatial import cKDTree

    x0, x1 = x.min() - radius, x.max() + radius
    y0, y1 = y.min() - radius, y.max() + radius
    gx = np.arange(x0, x1 + cell, cell)
    gy = np.arange(y0, y1 + cell, cell)
    X, Y = np.meshgrid(gx, gy)                                        # (ny, nx)
    dist, nearest = cKDTree(np.c_[x, y]).query(np.c_[X.ravel(), Y.ravel()],
                                               distance_upper_bound=radius)
    rooms = list(dict.fromkeys(true.tolist()))
    code = np.array([rooms.index(r) for r in true.tolist()])
    palette = np.array([[*(1 - 0.3 * (1 - np.array(to_rgb(colors.get(r, "white"))))), 1.0]
                        for r in rooms])                                # (rooms, 4)
    image = np.zeros((X.size, 4))
    near = np.isfinite(dist)
    image[near] = palette[code[nearest[near]]]
    return image.reshape(*X.shape, 4), (x0 - cell / 2, x1 + cell / 2, y0 - cell / 2,
                                        y1 + cell / 2)


def figure_path(run, model="", colors=None, radius=1.0):
    """The robot's path on the floor, coloured by the predicted room, wrong frames marked.

    One panel per decision of the run (single frame; HMM filter when the run has it): the
    path (a thin grey line through the frames in time order, a star at its start, a
    square at its end), each
    frame a dot in the colour of its predicted room (top probability, no threshold: every
    frame is answered), every frame whose prediction is not its true room a black cross
    (the cross collection is labelled ``"wrong (N)"``), and under it all the true room of
    the nearest frame, faint, within ``radius`` metres of the path.

    Parameters
    ----------
    run : dict
        One entry of :func:`tinyplaces.experiments.runs.run_outputs`; its ``x`` and ``y``
        must not be None (frames without a pose, NaN, are left out and counted in the
        title).
    model : str, default=""
        The model's name for the title (a run's own ``model`` wins).
    colors : dict or None
        Room -> colour (:func:`room_colors`); None: from this run alone.
    radius : float, default=1.0
        How far from the path (metres) the true rooms are drawn.

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib.lines import Line2D

    if run.get("x") is None or run.get("y") is None:
        raise InputError(f"run {run['run']} has no poses (x, y): no path to draw.")
    colors = colors or _colors_of([run])
    posed = np.isfinite(run["x"]) & np.isfinite(run["y"])
    x, y, true = run["x"][posed], run["y"][posed], run["true"][posed]
    kinds = list(run["predicted"])
    span_x, span_y = np.ptp(x) + 2 * radius, np.ptp(y) + 2 * radius
    stacked = span_x >= 1.5 * span_y          # a long corridor: panels above each other
    rows, cols = (len(kinds), 1) if stacked else (1, len(kinds))
    width = 8.0
    panel_w = (width - 0.8) / cols
    panel_h = float(np.clip(panel_w * span_y / span_x, 1.2, 6.0)) + 0.5  # + title, ticks
    fig = new_figure(layout="compressed", figsize=(width, panel_h * rows + 1.2))
    axes = fig.subplots(rows, cols, sharex=True, sharey=True, squeeze=False).ravel()
    image, extent = _true_room_map(x, y, true, colors, radius,
                                   cell=max(span_x, span_y) / 400)
    for ax, kind in zip(axes, kinds, strict=True):
        pred = np.asarray(run["predicted"][kind])[posed]
        wrong = pred != true
        ax.imshow(image, origin="lower", extent=extent, interpolation="nearest",
                  zorder=0)
        ax.plot(x, y, "-", color="0.45", lw=0.5, zorder=1)
        ax.scatter(x, y, s=12, c=[colors.get(p, "white") for p in pred.tolist()],
                   linewidths=0, zorder=2)
        # small thin crosses on the dots: the predicted colour stays visible around them
        ax.scatter(x[wrong], y[wrong], s=7, marker="x", c="black", linewidths=0.45,
                   zorder=3, label=f"wrong ({int(wrong.sum())})")
        ax.plot(x[:1], y[:1], "*", ms=9, mfc="white", mec="black", mew=0.8, zorder=4)
        ax.plot(x[-1:], y[-1:], "s", ms=5, mfc="white", mec="black", mew=0.8, zorder=4)
        ax.set_aspect("equal")
        ax.grid(alpha=0.25, lw=0.5)
        ax.set_axisbelow(True)
        ax.tick_params(labelsize=7)
        ax.set_ylabel("y (m)", fontsize=8)
        ax.set_title(f"{KIND_NAMES.get(kind, kind)}: {_pct(run['accuracy'][kind])} right, "
                     f"{int(wrong.sum())} of {len(pred)} frames wrong", fontsize=8)
    for ax in axes if not stacked else axes[-1:]:
        ax.set_xlabel("x (m)", fontsize=8)
    rooms = set(true.tolist()) | {p for k in kinds for p in
                                  np.asarray(run["predicted"][k])[posed].tolist()}
    handles = _legend_handles(rooms, colors) + [
        Line2D([], [], ls="", marker="x", color="black", mew=0.8,
               label="wrong (predicted ≠ true room)"),
        Line2D([], [], ls="", marker="*", ms=8, mfc="white", mec="black", label="start"),
        Line2D([], [], ls="", marker="s", ms=5, mfc="white", mec="black", label="end")]
    fig.legend(handles=handles, loc="outside lower center", fontsize=7,
               ncols=min(len(handles), 5), frameon=False)
    missing = int((~posed).sum())
    fig.suptitle(f"Path of {_title(run, model)}\ndots: predicted room (no threshold); "
                 f"background: true room of the nearest frame (within {radius:g} m)"
                 + (f"; {missing} frames without a pose not drawn" if missing else ""),
                 fontsize=9)
    return fig


# -- the posteriors over time ------------------------------------------------------------

def _edges(t):
    """Cell edges around the frame times ``t`` (midpoints; half a step beyond the ends)."""
    t = np.asarray(t, float)
    if len(t) == 1:
        return np.array([t[0] - 0.5, t[0] + 0.5])
    mid = (t[1:] + t[:-1]) / 2
    return np.r_[t[0] - (mid[0] - t[0]), mid, t[-1] + (t[-1] - mid[-1])]


def _strip(ax, labels, edges, colors, name):
    """``labels`` (one per frame) as a strip of coloured segments, ``name`` at its left."""
    labels = np.asarray(labels)
    starts = np.flatnonzero(np.r_[True, labels[1:] != labels[:-1]])
    ends = np.r_[starts[1:], len(labels)]
    by_label = {}
    for a, b in zip(starts, ends, strict=True):
        by_label.setdefault(str(labels[a]), []).append((edges[a], edges[b] - edges[a]))
    for label, spans in by_label.items():
        ax.broken_barh(spans, (0, 1), facecolors=colors.get(label, "white"), linewidth=0)
    ax.set_ylim(0, 1)
    ax.set_yticks([])
    ax.set_ylabel(name, fontsize=7, rotation=0, ha="right", va="center")
    for side in ("top", "right"):
        ax.spines[side].set_visible(False)


def figure_timeline(run, model="", colors=None):
    """Each room's probability over one run, the decisions on top, the true room under.

    Rows, top to bottom: the decision strips (single frame; HMM filter when the run has
    it), each frame's decision at the run's threshold (``unknown`` grey, ``novel``
    black); the probability of each room, single frame, then filtered, with the threshold
    as a dashed line; the true room as a band. Time in seconds from the run's first frame
    (frame number when the run has no timestamps).

    Parameters
    ----------
    run : dict
        One entry of :func:`tinyplaces.experiments.runs.run_outputs`.
    model : str, default=""
    colors : dict or None
        Room -> colour (:func:`room_colors`); None: from this run alone.

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib.lines import Line2D

    colors = colors or _colors_of([run])
    kinds = list(run["decisions"])
    probas = {"single": run["proba"], **({"filtered": run["filtered"]}
                                         if "filtered" in run else {})}
    t = run["time"] if run["time"] is not None else np.arange(run["n_frames"], dtype=float)
    edges = _edges(t)
    thr = run["threshold"]
    heights = [0.3] * len(kinds) + [1.5] * len(probas) + [0.3]
    fig = new_figure(figsize=(10.0, 1.3 + sum(heights)))
    axes = fig.subplots(len(heights), 1, sharex=True, gridspec_kw={"height_ratios": heights})
    at = "" if thr is None else f" at {thr:g}"
    for ax, kind in zip(axes[:len(kinds)], kinds, strict=True):
        _strip(ax, run["decisions"][kind], edges, colors,
               f"{KIND_NAMES.get(kind, kind)}\ndecision{at}")
    classes = [str(c) for c in run["classes"]]
    for ax, (kind, P) in zip(axes[len(kinds):-1], probas.items(), strict=True):
        for j in np.argsort([list(colors).index(c) if c in colors else 99
                             for c in classes]):
            ax.plot(t, P[:, j], "-", lw=0.7, color=colors.get(classes[j], "0.5"))
        if thr is not None:
            ax.axhline(thr, color="black", ls="--", lw=0.8)
        ax.set_ylim(-0.02, 1.02)
        ax.set_yticks([0, 0.5, 1])
        ax.tick_params(labelsize=7)
        ax.grid(axis="y", alpha=0.3, lw=0.5)
        ax.set_ylabel(f"P(room)\n{KIND_NAMES.get(kind, kind)}", fontsize=7)
    _strip(axes[-1], run["true"], edges, colors, "true room")
    axes[-1].set_xlim(edges[0], edges[-1])
    axes[-1].tick_params(labelsize=7)
    axes[-1].set_xlabel("time (s)" if run["time"] is not None else "frame", fontsize=8)
    shown = set(classes) | set(run["true"].tolist()) | {
        d for k in kinds for d in np.asarray(run["decisions"][k]).tolist()}
    handles = _legend_handles(shown, colors)
    if thr is not None:
        handles.append(Line2D([], [], color="black", ls="--", lw=0.8,
                              label=f"threshold {thr:g}"))
    fig.legend(handles=handles, loc="outside lower center", fontsize=7,
               ncols=min(len(handles), 7), frameon=False)
    accs = ", ".join(f"{KIND_NAMES.get(k, k)} {_pct(run['accuracy'][k])}" for k in kinds)
    fig.suptitle(f"Room probabilities over {_title(run, model)}\naccuracy (top room, no "
                 f"threshold): {accs}", fontsize=9)
    return fig


# -- writing -----------------------------------------------------------------------------

def slug(name):
    """A file-name-safe form of a run's name: ``saarbruecken/seq1_night1`` ->
    ``saarbruecken_seq1_night1``."""
    return re.sub(r"[^A-Za-z0-9._-]+", "_", str(name)).strip("_") or "run"


def plot_runs(runs, out_dir, *, model="", max_runs=12):
    """Save the path figure (where the run has poses) and the timeline of each run.

    Files: ``path_<run>.png`` and ``timeline_<run>.png`` in ``out_dir`` (created), the
    run's name made safe for a file name (``/`` -> ``_``). One set of room colours for all.

    Parameters
    ----------
    runs : list of dict
        :func:`tinyplaces.experiments.runs.run_outputs`.
    out_dir : str or Path
    model : str, default=""
        The model's name for the titles.
    max_runs : int, default=12
        Draw at most this many runs (the first ones); a note says how many were left out.

    Returns
    -------
    figures : list of dict
        Per drawn run: ``run``, ``path`` (file, or None without poses), ``timeline``.
    notes : list of str
        What was not drawn, and why.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    colors = _colors_of(runs)
    drawn, notes = runs[:max_runs], []
    if len(runs) > len(drawn):
        notes.append(f"{len(runs) - len(drawn)} of {len(runs)} runs not drawn (at most "
                     f"{max_runs})")
    no_pose = [r["run"] for r in drawn if r.get("x") is None]
    if no_pose:
        notes.append(f"no path figure for {', '.join(no_pose)}: the frames have no pose "
                     "(x, y) in their names")
    stage = f"figures of {len(drawn)} run{'' if len(drawn) == 1 else 's'}"
    figures = []
    report(stage, 0, len(drawn))
    for i, run in enumerate(drawn):
        entry = {"run": run["run"], "path": None, "timeline": None}
        if run.get("x") is not None:
            entry["path"] = str(out / f"path_{slug(run['run'])}.png")
            save(figure_path(run, model, colors), entry["path"])
        entry["timeline"] = str(out / f"timeline_{slug(run['run'])}.png")
        save(figure_timeline(run, model, colors), entry["timeline"])
        figures.append(entry)
        report(stage, i + 1, len(drawn))
    return figures, notes
