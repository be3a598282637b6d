"""Rendering of :func:`tinyplaces.experiments.novelty_study.run_novelty`: the report's
section "Knowing when it does not know" and its two figures. Nothing is computed here.

    novelty_lines(results)            -> Markdown lines (calibration, false-novel rate,
                                         camera faults, open set, the targets)
    figure_novelty(scores)            -> histograms of the novelty score (normal, faulty,
                                         unseen-room frames), in units of the cut
    figure_reliability(calibration)   -> reliability diagrams, raw and with a temperature
    render_novelty(results, scores, out_dir)  -> novelty.png, reliability.png, and the
                                         section appended to report.md
"""

import functools
from pathlib import Path

import numpy as np

from tinyplaces._format import pct

__all__ = ["figure_novelty", "figure_reliability", "novelty_lines", "render_novelty"]

DPI = 200

# the targets
TARGETS = {"fault": 0.99, "false_novel": 0.05, "auroc": 0.80, "auroc_gain": 0.05,
           "ece": 0.05}


_pct = functools.partial(pct, unit=" %", missing="n/a")


def _num(v, digits=3):
    return "n/a" if v is None or not np.isfinite(v) else f"{v:.{digits}f}"


def _meets(ok):
    return "met" if ok else "**not met**"


# how the report says the frames under the cut are ranked (NoveltyDetector.below_cut_)
_RANKING = {"models": "; under that cut the score ranks frames by the sum of the models' "
                      "statistics",
            "all": "; under that cut the score ranks frames by the sum of all statistics",
            "max": ""}


def novelty_lines(results):
    """The report section as a list of Markdown lines."""
    cal, fn, faults, op = (results.get(k) for k in ("calibration", "false_novel", "faults",
                                                    "openset"))
    lines = ["## Knowing when it does not know", "",
             "Novelty model: the statistics of models learned from the training frames "
             "(the DBN's free energy of the whitened frame and its upside-down likelihood "
             "ratio, a small network's log-odds that the frame is upside down, the "
             "distance from the frame's DBN code to the nearest code of the frames the DBN "
             "learned) with the frame's own, which whitening discards (brightness, "
             "contrast, roughness along rows and columns, top-bottom balance, pixels "
             "clipped at full white, the darkest pixel), each scaled against training "
             "frames held out of the DBN (10 %, in time-contiguous blocks). A frame is "
             "novel when its most "
             f"unusual statistic is beyond the {results['novelty_quantile']:g} quantile of "
             "theirs" + _RANKING.get(results.get("novelty_ranking", "max"), "") + ". A "
             "novel frame is answered 'novel', an uncertain one 'unknown'.", ""]
    if cal:
        raw, tem = cal["pooled"]["raw"], cal["pooled"]["temperature"]
        thr = cal["threshold"]
        lines += ["### Calibration", "",
                  f"Expected calibration error ({cal['n_bins']} equal-width bins of the top "
                  "probability), pooled over every cell's test frames, and the threshold "
                  f"{thr:g}'s gain and acceptance (means over cells). 'temperature': one "
                  "temperature per cell fitted on 20 time-contiguous blocks (20 %) of its "
                  "training run held out from the softmax (never on test frames).", "",
                  "| softmax | pooled ECE | mean ECE per cell | accuracy | accuracy at "
                  f"{thr:g} | gain | accepted |", "|---|---|---|---|---|---|---|"]
        for name, s in (("raw", raw), ("temperature", tem)):
            lines.append(f"| {name} | {_num(s['pooled_ece'])} | {_num(s['mean_ece'])} | "
                         f"{_pct(s['mean_no_threshold'])} | {_pct(s['mean_threshold'])} | "
                         f"{_pct(s['mean_threshold_gain'])} | {_pct(s['mean_acceptance'])} |")
        lines += ["", "| lab | trained on | ECE raw | ECE temperature | T |",
                  "|---|---|---|---|---|"]
        for c in cal["cells"]:
            lines.append(f"| {c['lab']} | {c['train_condition'] or 'train/'} | "
                         f"{_num(c['raw']['ece'])} | {_num(c['temperature']['ece'])} | "
                         f"{c['temperature']['T']:.2f} |")
        lines += ["", f"- Target 'pooled ECE <= {TARGETS['ece']:g} with a temperature': "
                  f"{_num(tem['pooled_ece'])}, "
                  f"{_meets(tem['pooled_ece'] <= TARGETS['ece'])} (raw "
                  f"{_num(raw['pooled_ece'])}).", ""]
    if fn:
        lines += ["### Normal frames called novel", "",
                  "Each test frame of the protocol's cells once; 'new runs': the test runs "
                  "the alphabet never saw.", "", "| test frames | called novel | on new runs "
                  "| frames |", "|---|---|---|---|"]
        for k, v in fn.items():
            lines.append(f"| {k} | {_pct(v['rate'])} | {_pct(v['rate_new_runs'])} | "
                         f"{v['n_frames']} |")
        lines += ["", f"- Target 'at most {TARGETS['false_novel']:.0%} of the normal test "
                  f"frames called novel': {_pct(fn['all']['rate'])}, "
                  f"{_meets(fn['all']['rate'] <= TARGETS['false_novel'])}.", ""]
    if faults:
        lines += ["### Camera faults", "",
                  "Made from each cell's test frames, answered by that cell's softmax and "
                  "the novelty model.", "",
                  "| fault | novel or unknown | novel | unknown | frames |",
                  "|---|---|---|---|---|"]
        for k, v in faults.items():
            lines.append(f"| {k} | {_pct(v['novel_or_unknown'])} | {_pct(v['novel'])} | "
                         f"{_pct(v['unknown'])} | {v['n_frames']} |")
        short = [k for k, v in faults.items() if v["novel_or_unknown"] < TARGETS["fault"]]
        lines += ["", f"- Target 'every fault answered novel or unknown for >= "
                  f"{TARGETS['fault']:.0%} of its frames': {_meets(not short)}"
                  + (f" (short: {', '.join(short)})" if short else "") + "."]
        if "other_dataset" not in faults:
            lines.append("- The 'frame from another data set' fault was not run (no other "
                         "data set given).")
        lines.append("")
    if op:
        m = op["mean"]
        lines += ["### Open set: leave one room out", "",
                  "Alphabet, novelty model and softmax learned without the room; its test "
                  "frames are the novel ones. AUROC of the novelty score against the peer's "
                  "score (1 - max softmax) and two more scores that know the classes "
                  "(energy of the logits, Mahalanobis distance to the nearest class mean "
                  "in the softmax's features), per room the mean over cells; 'new runs': "
                  "only the test runs the alphabet never saw.", "",
                  "| room left out | AUROC novelty | AUROC max-softmax | energy | "
                  "Mahalanobis | new runs: novelty "
                  "| new runs: max-softmax | room called novel | known called novel | "
                  "known accuracy | at the cut |", "|---|---|---|---|---|---|---|---|---|---|---|"]
        for room, r in list(op["per_room"].items()) + [("**mean**", m)]:
            lines.append(f"| {room} | {_num(r['auroc'])} | {_num(r['auroc_max_softmax'])} | "
                         f"{_num(r.get('auroc_energy'))} | "
                         f"{_num(r.get('auroc_mahalanobis'))} | "
                         f"{_num(r['auroc_new_runs'])} | "
                         f"{_num(r['auroc_max_softmax_new_runs'])} | "
                         f"{_pct(r['novel_called_novel'])} | {_pct(r['known_called_novel'])} "
                         f"| {_pct(r['known_accuracy'])} | {_pct(r['known_accuracy_at_cut'])} |")
        ok = m["auroc"] is not None and m["auroc"] >= TARGETS["auroc"] and \
            m["auroc_gain"] >= TARGETS["auroc_gain"]
        lines += ["", f"- Target 'mean AUROC >= {TARGETS['auroc']:g} and >= "
                  f"{TARGETS['auroc_gain']:g} above max-softmax': {_num(m['auroc'])} vs "
                  f"{_num(m['auroc_max_softmax'])} ({m['auroc_gain']:+.3f}), {_meets(ok)}.",
                  ""]
    lines += ["![novelty](novelty.png)" + (" ![reliability](reliability.png)" if cal else ""),
              ""]
    return lines


def _new_figure(**kwargs):
    from matplotlib.figure import Figure

    return Figure(layout="constrained", **kwargs)


def figure_novelty(scores):
    """Histograms of log10(novelty score / cut): normal test frames, each camera fault,
    and (when run) the open set's unseen-room and known-room frames; the cut at 0."""
    fig = _new_figure(figsize=(8, 3.6))
    panels = 2 if scores.get("openset") is not None else 1
    axes = np.atleast_1d(fig.subplots(1, panels))

    def logs(s):
        return np.clip(np.log10(np.clip(np.asarray(s, dtype=float), 1e-9, None)), -1.5, 2.5)

    bins = np.linspace(-1.5, 2.5, 81)
    ax = axes[0]
    ax.hist(logs(scores["normal"]), bins=bins, density=True, color="0.5", alpha=0.6,
            label="normal test frames")
    for name, s in scores.get("faults", {}).items():
        ax.hist(logs(s), bins=bins, density=True, histtype="step", label=name)
    ax.set_title("Normal and faulty frames", fontsize=9)
    if panels == 2:
        ax = axes[1]
        ax.hist(logs(scores["openset"]["known"]), bins=bins, density=True, color="0.5",
                alpha=0.6, label="known rooms")
        ax.hist(logs(scores["openset"]["novel"]), bins=bins, density=True,
                histtype="step", color="C3", lw=1.5, label="room left out")
        ax.set_title("Open set (each room left out in turn)", fontsize=9)
    for ax in axes:
        ax.axvline(0, color="k", ls="--", lw=0.8)
        ax.set_xlabel("log10(novelty score / cut)  (novel right of the dashed line)",
                      fontsize=8)
        ax.set_ylabel("density", fontsize=8)
        ax.legend(fontsize=6)
    return fig


def figure_reliability(calibration):
    """Reliability diagrams of the pooled test frames: accuracy against confidence per
    bin, raw softmax and with a temperature; bar widths the share of frames."""
    fig = _new_figure(figsize=(4.8, 3.6))
    ax = fig.subplots()
    for name, color in (("raw", "C0"), ("temperature", "C1")):
        d = calibration["reliability"][name]
        conf = np.array([np.nan if v is None else v for v in d["confidence"]])
        acc = np.array([np.nan if v is None else v for v in d["accuracy"]])
        ece = calibration["pooled"][name]["pooled_ece"]
        ax.plot(conf, acc, "o-", color=color, ms=3, label=f"{name} (ECE {ece:.3f})")
    ax.plot([0, 1], [0, 1], "k--", lw=0.8, label="calibrated")
    ax.set_xlabel("confidence (top probability)")
    ax.set_ylabel("accuracy")
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("Reliability, every cell's test frames pooled", fontsize=9)
    return fig


def render_novelty(results, scores, out_dir, report_name="report.md"):
    """Write ``novelty.png`` and ``reliability.png`` into ``out_dir`` and append the
    section to its ``report_name`` (created when missing). Returns the files written."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = {"novelty_figure": out / "novelty.png"}
    figure_novelty(scores).savefig(files["novelty_figure"], dpi=DPI)
    if results.get("calibration"):
        files["reliability_figure"] = out / "reliability.png"
        figure_reliability(results["calibration"]).savefig(files["reliability_figure"],
                                                           dpi=DPI)
    md = out / report_name
    text = md.read_text() if md.exists() else ""
    md.write_text(text.rstrip("\n") + "\n\n" + "\n".join(novelty_lines(results)))
    files["report"] = md
    return {k: str(v) for k, v in files.items()}
