"""Rendering: results dict (+ image arrays) -> report.md and figures. Nothing is computed here.

Every function takes what :func:`tinyplaces.experiments.run_protocol` returned — the
JSON-able ``results`` dict and the ``artifacts`` dict of image arrays — and writes files, so
a report can be re-rendered from a saved ``results.json`` without training anything.

Reference: A. Hasasneh, E. Frenoux, P. Tarroux, "Semantic Place Recognition based on Deep
Belief Networks and Tiny Images", ICINCO 2012 (Table 1, Figures 1-4).
"""

import json
import math
from pathlib import Path

import numpy as np

from tinyplaces._format import pct
from tinyplaces._progress import report
from tinyplaces.experiments._figures import add_room_legend as _add_room_legend
from tinyplaces.experiments._figures import new_figure as _new_figure
from tinyplaces.experiments._figures import save as _save
from tinyplaces.experiments.paper import PAPER, PAPER_THRESHOLD, attach_paper

__all__ = ["PAPER", "render_report", "write_results"]

METRICS = ("no_threshold", "svm", "threshold", "acceptance", "temporal",
           "temporal_scaled_likelihood", "visit_vote_oracle", "pixels_softmax")


def _titles(threshold):
    """Short names of the rates and gains, the threshold's value from the configuration."""
    return {
        "no_threshold": "softmax", "svm": "SVM", "threshold": f"softmax, thr {threshold:g}",
        "acceptance": f"accepted at {threshold:g}", "temporal": "HMM filter",
        "temporal_threshold": f"HMM filter, thr {threshold:g}",
        "temporal_acceptance": f"HMM filter, accepted at {threshold:g}",
        "temporal_scaled_likelihood": "HMM (scaled likelihood)",
        "visit_vote_oracle": "visit majority vote (reference)",
        "pixels_softmax": "pixels softmax",
        "threshold_gain": "threshold gain", "temporal_gain": "HMM filter gain",
        "visit_vote_gain": "visit vote gain", "svm_minus_softmax": "SVM - softmax",
        "dbn_minus_pixels": "DBN - pixels",
    }


def write_results(results, path):
    """Write ``results`` as indented JSON (NaN written as null)."""
    def clean(v):
        if isinstance(v, float) and not math.isfinite(v):
            return None
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [clean(x) for x in v]
        if isinstance(v, np.generic):
            return clean(v.item())
        if isinstance(v, np.ndarray):
            return clean(v.tolist())
        return v

    Path(path).write_text(json.dumps(clean(results), indent=1) + "\n")


_pct = pct


def _range(key):
    lo, hi = PAPER[key]
    return f"{100 * lo:.0f}–{100 * hi:.0f}"


def _threshold(results):
    """The run's threshold, from its configuration (never assumed to be the paper's)."""
    return float(results["config"]["threshold"])


def _trained(cell):
    return cell["train_condition"] or "train/"


def render_markdown(results):
    """The report as Markdown text: Table 1 beside the paper's cells, every rate per cell
    and per test illumination, what the numbers say."""
    if "paper" not in results:
        results = attach_paper(results)
    thr = _threshold(results)
    titles = _titles(thr)
    data = results["data"]
    kind = "REAL images" if data.get("real") else "SIMULATED world (not real COLD images)"
    cells = results["table1"]
    s = results["summary"]
    lines = [
        "# tinyplaces: reproduction of Hasasneh, Frenoux & Tarroux (ICINCO 2012)",
        "",
        f"**Data: {kind}** — {data.get('kind')} `{data.get('path', '')}`, "
        f"{data.get('n_frames')} frames, fingerprint `{data.get('fingerprint', '')[:16]}`.",
        f"Mode: {'quick' if results['config'].get('quick') else 'full'}; "
        f"seed {results['seeds'].get('random_state')}; tinyplaces "
        f"{results['versions'].get('tinyplaces')}.",
        "",
        *_table1_lines(results, thr),
        *_per_condition_lines(results, thr),
        "## All rows per cell (%)",
        "",
        "Rates pooled over each cell's test frames.",
        "",
        "| lab | trained on | " + " | ".join(titles[m] for m in METRICS) + " |",
        "|---" * (len(METRICS) + 2) + "|",
    ]
    for cell in cells:
        lines.append(f"| {cell['lab']} | {_trained(cell)} | "
                     + " | ".join(_pct(cell.get(m)) for m in METRICS) + " |")
    lines.append(f"| **mean** ({s['n_cells_total']} cells) | | "
                 + " | ".join(f"**{_pct(s.get(m))}**{_over(s, m)}" for m in METRICS) + " |")
    lines.append(f"| paper (COLD, text) | | {_range('no_threshold')} | ≈ softmax | "
                 f"{_range('threshold')} at {PAPER_THRESHOLD:g} | {_range('acceptance')} | "
                 "(not in paper) | (not in paper) | (not in paper) | (not in paper) |")
    lines += ["", *_dropped_lines(s, titles, thr), *_settings_lines(results, thr),
              *_baseline_lines(results)]
    lines += [
        "## What the numbers say",
        "",
        f"- Target 'threshold {thr:g} raises accuracy on accepted frames by >= 10 points "
        f"while accepting >= 70 %': "
        f"{_verdict(s['threshold_gain'], 0.10, s['acceptance'], 0.70)}.",
        f"- Target 'HMM filter raises accuracy over single frames by >= 10 points': "
        f"{_verdict(s['temporal_gain'], 0.10)}.",
        *_visit_vote_lines(s),
        *_coverage_lines(results.get("coverage")),
        f"- The paper found SVM and softmax within a point: here "
        f"{_signed(s['svm_minus_softmax'])} points.",
        f"- The same filter fed scaled likelihoods (posterior / prior): "
        f"{_signed(_diff(s, 'temporal_scaled_likelihood', 'no_threshold'))} points.",
        f"- DBN features vs whitened pixels (same softmax): "
        f"{_signed(s['dbn_minus_pixels'])} points — the DBN "
        f"{_compare(s['dbn_minus_pixels'])} the pixel baseline here.",
        *_locality_lines(results.get("dbn", {}).get("locality")),
        "",
        "## Figures",
        "",
        "Figure 1: frames and their 32x24 tiny images, per lab and room. Figure 2: "
        "first-layer DBN features, the most and the least localized. Figures 3 and 4: "
        "accuracy per cell and test "
        f"illumination, without threshold and with threshold {thr:g}. Then the "
        "accuracy-coverage curve and the confusion matrices.",
        "",
        "![Figure 1](fig1_samples.png) ![Figure 2](fig2_filters.png)",
        "",
        "![Figure 3](fig3_accuracy.png) ![Figure 4](fig4_threshold.png)",
        "",
        "![coverage](coverage.png) ![confusion](confusion.png)",
        "",
        *_run_figure_lines(results.get("run_figures")),
        "## Run",
        "",
        "```json",
        json.dumps({"config": results["config"], "timings": results.get("timings", {})},
                   indent=1),
        "```",
        "",
    ]
    return "\n".join(lines)


def _table1_lines(results, thr):
    """Table 1 as the paper states it (cell = mean over the test illuminations), each of
    our cells beside the paper's, the Ullah et al. row included, and the means."""
    cells, paper = results["table1"], results["paper"]
    s = results["summary"]
    ours = s.get("per_test_condition_mean", {})
    at = f"{thr:g}" + ("" if thr == PAPER_THRESHOLD else f" (paper: {PAPER_THRESHOLD:g})")
    lines = [
        "## Table 1 — the paper's cells beside ours",
        "",
        paper["compared"],
        "",
        "Accuracy (%) of each lab and training illumination as the paper states a cell: the "
        "mean over the test illuminations (ours | paper). Ullah et al. (SIFT + SVM) is "
        "quoted from the paper, not run here. The paper gives the acceptance only as a "
        f"range ({_range('acceptance')} % at {PAPER_THRESHOLD:g}).",
        "",
        "| lab | trained on | Ullah et al. (paper) | softmax: ours | paper | SVM: ours | "
        f"paper | threshold {at}: ours | paper | accepted: ours |",
        "|---" * 10 + "|",
    ]
    for cell in cells:
        p = cell.get("paper") or {}
        m = cell.get("per_test_condition_mean", {})
        lab = cell["lab"] if not p or p["lab"] == cell["lab"] else \
            f"{cell['lab']} (paper: {p['lab']})"
        lines.append(f"| {lab} | {_trained(cell)} | {_pct(p.get('ullah2008'))} | "
                     f"{_pct(m.get('no_threshold'))} | {_pct(p.get('no_threshold'))} | "
                     f"{_pct(m.get('svm'))} | {_pct(p.get('svm'))} | "
                     f"{_pct(m.get('threshold'))}{_over(ours, 'threshold', cell=m)} | "
                     f"{_pct(p.get('threshold'))} | {_pct(m.get('acceptance'))} |")
    n = s["n_cells_total"]
    lines.append(f"| **mean, ours** ({n} cells) | | | **{_pct(ours.get('no_threshold'))}**"
                 f"{_over(ours, 'no_threshold', n)} | | **{_pct(ours.get('svm'))}**"
                 f"{_over(ours, 'svm', n)} | | **{_pct(ours.get('threshold'))}**"
                 f"{_over(ours, 'threshold', n)} | | **{_pct(ours.get('acceptance'))}** |")
    rows = [("the same cells", paper.get("matched_means"), paper["n_matched"]),
            ("all its cells", paper["means"], 9)]
    for name, means, k in rows:
        if not means:
            continue
        lines.append(f"| **mean, paper** ({name}: {k}) | | {_pct(means['ullah2008'])} | | "
                     f"{_pct(means['no_threshold'])} | | {_pct(means['svm'])} | | "
                     f"{_pct(means['threshold'])} | {_range('acceptance')} (text) |")
    lines += ["", f"Source: {paper['source']}.", ""]
    return lines


_SETTINGS_ROWS = {
    "paper": "paper's settings (the rows above)",
    "recommended": "recommended alphabet, softmax alone",
    "fine_tuned": "recommended (fine-tuned)",
    "pixels": "pixels, recommended whitening",
    "paper_pixels": "pixels, paper's whitening"}


def _settings_lines(results, thr):
    """The paper's settings beside the recommended ones and the fine-tuned DBN
    (``results["settings_rows"]``, from :func:`tinyplaces.experiments.protocol.
    settings_rows`), cell by cell, with training times and the comparisons in words."""
    r = results.get("settings_rows")
    if not r:
        return []
    rows = [k for k in _SETTINGS_ROWS if k in r["summary"]]
    sm, t = r["summary"], r["timings"]
    lines = ["## The paper's settings, the recommended settings, fine-tuning (%)", "",
             "Softmax accuracy without threshold on each cell's test frames. The paper's "
             "settings: 768-256-128, 100 epochs, batch 100, learning rate 0.002 and weight "
             "decay 0.0002 in both layers, momentum (ZCA epsilon 0.01). The recommended "
             "ones (PlaceRecognizer's defaults): 768-512-128, ZCA epsilon 0.001 at unit "
             "variance, first layer at learning rate 0.01 with sparsity target 0.05 (cost "
             "0.5) and L1 weight decay 0.005, mirror images, and that DBN and the softmax "
             "then fine-tuned together by back-propagation on the cell's training run "
             f"only, {_fine_tune_frames(results)}, stopped early on time-contiguous blocks "
             "of it held out from training (what PlaceRecognizer() does from 1,000 "
             "training frames; every cell is fine-tuned here, with the run mode's "
             "fine-tuning settings); chosen on the development world and the "
             "photographs, not on this data unless it is one of them. 'Softmax "
             "alone': the same alphabet without the fine-tuning (fine_tune=False). "
             "Epochs and frames as the run's mode says.", "",
             "| lab | trained on | " + " | ".join(_SETTINGS_ROWS[k] for k in rows)
             + " | fine-tuning: epoch kept, s |",
             "|---" * (len(rows) + 3) + "|"]
    for cell in r["cells"]:
        ft = cell["fine_tuned"]
        lines.append(f"| {cell['lab']} | {_trained(cell)} | "
                     + " | ".join(_pct(cell[k]["no_threshold"]) for k in rows)
                     + f" | {ft['best_epoch']}, {ft['train_s']:.1f} |")
    lines.append(f"| **mean** ({sm['n_cells']} cells) | | "
                 + " | ".join(f"**{_pct(sm[k]['no_threshold'])}**" for k in rows) + " | |")
    lines.append(f"| with threshold {thr:g} (accepted) | | " + " | ".join(
        f"{_pct(sm[k]['threshold'])} ({_pct(sm[k]['acceptance'])})"
        if sm[k].get("threshold") is not None else "–" for k in rows) + " | |")
    paper_dbn_s = results.get("timings", {}).get("dbn_fit_s")
    lines += ["", f"Training: the paper's alphabet "
              f"{'–' if paper_dbn_s is None else f'{paper_dbn_s:.0f}'} s, the recommended "
              f"{t['recommended_dbn_fit_s']:.0f} s (once for all cells); the softmax on it "
              f"{t['recommended_cells_s']:.1f} s and fine-tuning {t['fine_tune_cells_s']:.1f} "
              "s over all cells (training and prediction).", ""]
    loc = r.get("dbn", {}).get("locality")
    if loc:
        lines += [*_locality_lines(loc, "The recommended alphabet's first-layer features "
                                        "(the generative DBN, before fine-tuning)")]
        tuned = r["dbn"].get("fine_tuned_median_spread")
        if tuned is not None:
            lines.append(f"- Its first layers fine-tuned on each cell: median spread "
                         f"{tuned:.1f} px (the median over the cells; ratio "
                         f"{tuned / loc['random_median_spread']:.2f} to random filters').")
        lines += ["![Figure 2 of the recommended settings](fig2_filters_recommended.png)",
                  ""]
    rec, ft = sm["recommended"]["no_threshold"], sm["fine_tuned"]["no_threshold"]
    lines.append(f"- Recommended (fine-tuned) vs the paper's settings: "
                 f"{_signed(_minus(ft, sm, 'paper'))} points — the recommended row "
                 f"{_compare(_minus(ft, sm, 'paper'))} the paper's row here; the softmax "
                 f"alone on the recommended alphabet {_signed(_minus(rec, sm, 'paper'))}.")
    lines.append(f"- Fine-tuned vs the softmax alone: {_signed(ft - rec)} points — "
                 f"fine-tuning {_compare(ft - rec)} the generative DBN here.")
    pix = sm["pixels"]["no_threshold"]
    gap = ft - pix
    lines.append(f"- Target 'the recommended DBN softmax beats the same softmax on whitened "
                 f"pixels by >= 3 points': {_signed(gap)} points — "
                 f"{'met' if gap >= 0.03 else 'not met'} (the softmax alone on the "
                 f"alphabet: {_signed(rec - pix)}).")
    return lines + [""]


def _fine_tune_frames(results):
    """What the run's fine-tuning trained on, from its recorded ``fine_tune_params``
    (``max_shift``; runs recorded before it existed trained on the frames as they are)."""
    params = (results.get("settings_rows", {}).get("settings", {}).get("fine_tune_params")
              or {})
    shift = params.get("max_shift", 0)
    if not shift:
        return "on its frames as they are"
    return f"on its frames shifted by up to {shift} pixels (drawn anew each epoch)"


def _minus(value, summary, row):
    other = summary.get(row, {}).get("no_threshold")
    return None if other is None or value is None else value - other


def _baseline_lines(results):
    """The baselines (``results["baselines"]``, from :func:`tinyplaces.experiments.
    baselines.run_baselines`) beside the DBN's softmax, cell by cell, with their costs."""
    b = results.get("baselines")
    if not b:
        return []
    names, summary = b["names"], b["summary"]
    lines = ["## Baselines on the same tiny images and cells (%)", "",
             "Accuracy without threshold on each cell's test frames; every step of a "
             "baseline is fitted on the cell's training run only.", "",
             "| lab | trained on | DBN softmax | " + " | ".join(names) + " |",
             "|---" * (len(names) + 3) + "|"]
    for cell, row in zip(results["table1"], b["cells"], strict=True):
        lines.append(f"| {cell['lab']} | {_trained(cell)} | {_pct(cell.get('no_threshold'))} "
                     "| " + " | ".join(_pct(row["baselines"][n]["accuracy"]) for n in names)
                     + " |")
    lines.append(f"| **mean** | | **{_pct(results['summary'].get('no_threshold'))}** | "
                 + " | ".join(f"**{_pct(summary[n]['accuracy'])}**" for n in names) + " |")

    def cost(n, key, desc):
        extra = summary[n].get(desc)
        return f"{summary[n][key]:.3g}" + ("" if extra is None else f" + {extra:.3g}")

    lines.append("| training, s (all cells; + descriptors) | | | "
                 + " | ".join(cost(n, "fit_s", "descriptor_s") for n in names) + " |")
    lines.append("| prediction, ms a frame (+ descriptor) | | | "
                 + " | ".join(cost(n, "predict_ms_per_frame", "descriptor_ms_per_frame")
                              for n in names) + " |")
    lines.append("")
    lines += [f"- {n}: {why}" for n, why in b.get("skipped", {}).items()]
    return lines + [""] if b.get("skipped") else lines


def _tested(cells, condition):
    """A test column's name: its illumination, or for an image folder (no illuminations)
    its evaluation split (``eval/``, ``test/``, ...)."""
    if condition:
        return condition
    split = next((c["test_sequences"][0] for c in cells if c.get("test_sequences")), "eval")
    return f"{split}/"


def _per_condition_lines(results, thr):
    cells = results["table1"]
    conds = list(dict.fromkeys(c for cell in cells for c in cell["per_test_condition"]))
    lines = [
        "## Per test illumination (%)",
        "",
        f"Each entry: accuracy without threshold / accuracy on the frames accepted at "
        f"threshold {thr:g} (fraction of frames accepted); 'all' pools the cell's test "
        "frames.",
        f"Paper ({PAPER['source']}): without threshold {_range('no_threshold')} %; "
        f"with threshold {PAPER_THRESHOLD:g} {_range('threshold')} % on "
        f"{_range('acceptance')} % of the frames.",
        "",
    ]
    for lab in dict.fromkeys(cell["lab"] for cell in cells):
        lines += [f"### {lab}", "",
                  "| trained on | " + " | ".join(f"tested on {_tested(cells, c)}"
                                                 for c in conds)
                  + " | all |",
                  "|---" * (len(conds) + 2) + "|"]
        for cell in (c for c in cells if c["lab"] == lab):
            row = [_trained(cell)]
            for c in conds:
                m = cell["per_test_condition"].get(c)
                row.append("–" if m is None else f"{_pct(m['no_threshold'])} / "
                           f"{_pct(m['threshold'])} ({_pct(m['acceptance'])})")
            row.append(f"**{_pct(cell['no_threshold'])} / {_pct(cell['threshold'])} "
                       f"({_pct(cell['acceptance'])})**")
            lines.append("| " + " | ".join(row) + " |")
        lines.append("")
    return lines


def _run_figure_lines(run_figures):
    """The section on the test runs drawn (:func:`render_report`'s ``run_figures``)."""
    if not run_figures:
        return []
    lines = [
        "## On the robot: one test run per lab",
        "",
        "Each run's path on the floor (x, y from the frame names, metres): every frame a "
        "dot in the colour of its predicted room (top probability, no threshold), the "
        "wrongly recognised frames as black crosses, the true room of the nearest frame "
        "as a faint background; above, the single-frame decision, below, the HMM filter's. "
        "Then each room's probability over the run (single frame, then filtered), the "
        "threshold dashed, the decisions at the threshold as strips on top (unknown: "
        "grey) and the true room as a band underneath.",
        "",
    ]
    for entry in run_figures:
        acc = entry.get("accuracy", {})
        lines.append(f"- **{entry['run']}** ({entry['model']}): single frame "
                     f"{_pct(acc.get('single'))} %, HMM filter {_pct(acc.get('filtered'))} "
                     "%.")
    lines.append("")
    for entry in run_figures:
        shown = [f"![path of {entry['run']}]({entry['path']})" if entry.get("path") else
                 f"(no path figure for {entry['run']}: its frames have no pose)",
                 f"![timeline of {entry['run']}]({entry['timeline']})"]
        lines += [" ".join(shown), ""]
    return lines


def _over(summary, key, total=None, cell=None):
    """`` (k of n cells)`` when a mean over cells is over fewer than all of them, or for
    ``cell`` (a cell's ``per_test_condition_mean``) `` (k of n illuminations)``; else
    nothing."""
    if cell is not None:
        k = cell.get("n_conditions", {}).get(key)
        left_out = len(cell.get("dropped_conditions", {}).get(key, ()))
        return f" ({k} of {k + left_out} illuminations)" if left_out else ""
    k = summary.get("n_cells", {}).get(key)
    n = summary.get("n_cells_total") if total is None else total
    return "" if k is None or n is None or k >= n else f" ({k} of {n} cells)"


def _dropped_lines(summary, titles, thr):
    """Say which cells a mean left out, and why (nothing accepted: no accuracy)."""
    out = []
    for where, block in (("", summary),
                         (" (Table 1, mean over test illuminations)",
                          summary.get("per_test_condition_mean", {}))):
        n = summary["n_cells_total"]
        for key, names in block.get("dropped_cells", {}).items():
            out.append(f"- The mean of '{titles.get(key, key)}'{where} is over "
                       f"{n - len(names)} of {n} cells: it is undefined in "
                       f"{', '.join(names)}, where threshold {thr:g} accepted no frame.")
    return out + [""] if out else []


def _diff(s, a, b):
    return None if s.get(a) is None or s.get(b) is None else s[a] - s[b]


def _verdict(gain, need, accept=None, need_accept=None):
    if gain is None:
        return "not measured (no time order or nothing accepted)"
    ok = gain >= need and (accept is None or accept >= need_accept)
    more = "" if accept is None else f", accepting {_pct(accept)} %"
    return f"{'met' if ok else 'NOT met'} ({_signed(gain)} points{more})"


def _visit_vote_lines(summary):
    gain = summary.get("visit_vote_gain")
    if gain is None:
        return []  # no time order (image folders): no visits
    return [f"- Visit majority vote (each true room visit takes the majority of its "
            f"single-frame decisions; it knows the true visits, so it is a reference, not "
            f"a method nor an upper bound): {_signed(gain)} points over single frames, "
            f"against {_signed(summary.get('temporal_gain'))} for the HMM filter, which "
            "must find the visits itself, online."]


def _locality_lines(loc, subject="First-layer features"):
    """The alphabet's locality: median first-layer spread against random filters'."""
    if not loc:
        return []
    verdict = "localized" if loc["ratio_to_random"] <= 0.5 else "not localized"
    return [f"- {subject}: median spread {loc['median_spread']:.1f} px against "
            f"{loc['random_median_spread']:.1f} px for Gaussian random filters (ratio "
            f"{loc['ratio_to_random']:.2f}; target <= 0.5: {verdict})."]


def _coverage_lines(curve, keep=(0.75, 0.80)):
    """What the pooled accuracy-coverage curve gives at the paper's acceptance rates."""
    if not curve or not curve.get("coverage"):
        return []
    cov, acc, thr = (np.asarray(curve[k], float) for k in ("coverage", "accuracy",
                                                           "thresholds"))
    parts = []
    for q in keep:
        i = min(int(np.searchsorted(cov, q)), len(cov) - 1)
        parts.append(f"{100 * acc[i]:.1f} % on {100 * cov[i]:.0f} % of the frames "
                     f"(threshold {thr[i]:.2f})")
    return [f"- At the paper's acceptance rates, the pooled accuracy-coverage curve gives "
            f"{'; '.join(parts)}; all frames: {100 * acc[-1]:.1f} %."]


def _compare(diff):
    """'beats' / 'is level with' (within a point) / 'does not beat'."""
    if diff is None or (isinstance(diff, float) and math.isnan(diff)):
        return "cannot be compared with"
    return "is level with" if abs(diff) < 0.01 else "beats" if diff > 0 else "does not beat"


def _signed(v):
    return "–" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{100 * v:+.1f}"


# -- figures ------------------------------------------------------------------------------
#
# Each figure_* function builds a matplotlib Figure (no pyplot, no global state) from the
# results; plot_* saves it at _figures.DPI. Tests look at the Figure objects.

def figure_samples(samples):
    """Figure 1: per lab and room (rows), the frame of each illumination beside its
    32x24 tiny image (columns).

    ``samples`` is a list of dicts with ``room``, ``condition``, ``frame`` (H, W) or
    (H, W, 3) uint8, ``tiny`` (24, 32) in [0, 1] and, optionally, ``lab``.
    """
    rows = list(dict.fromkeys((s.get("lab", ""), s["room"]) for s in samples))
    conds = list(dict.fromkeys(s["condition"] for s in samples))
    fig = _new_figure(figsize=(1.25 * 2 * len(conds) + 1.0, 0.95 * len(rows) + 0.9))
    axes = fig.subplots(len(rows), 2 * len(conds), squeeze=False)
    for ax in axes.ravel():
        ax.set_xticks([])
        ax.set_yticks([])
        for side in ax.spines.values():
            side.set_visible(False)
    for s in samples:
        r, c = rows.index((s.get("lab", ""), s["room"])), conds.index(s["condition"])
        frame = np.asarray(s["frame"])
        axes[r, 2 * c].imshow(frame, cmap=None if frame.ndim == 3 else "gray", vmin=0,
                              vmax=255)
        axes[r, 2 * c + 1].imshow(np.asarray(s["tiny"]).reshape(24, 32), cmap="gray",
                                  vmin=0, vmax=1, interpolation="nearest")
    for c, cond in enumerate(conds):
        axes[0, 2 * c].set_title(f"{cond + ': ' if cond else ''}frame", fontsize=8)
        axes[0, 2 * c + 1].set_title(f"{cond + ': ' if cond else ''}32x24", fontsize=8)
    for r, (lab, room) in enumerate(rows):
        axes[r, 0].set_ylabel(f"{room}\n{lab}" if lab else room, fontsize=7, rotation=0,
                              ha="right", va="center", labelpad=4)
    fig.suptitle("Figure 1. Frames and their 32x24 tiny images (rows: lab and room; "
                 "columns: illumination)", fontsize=9)
    _add_room_legend(fig, [room for _, room in rows])
    return fig


def plot_samples(samples, path):
    """Save :func:`figure_samples` to ``path``."""
    _save(figure_samples(samples), path)


def figure_filters(components, n_show=100, which=None):
    """Figure 2: first-layer features (rows of ``components``, (n_hidden, 768)) as 32x24,
    sorted by spatial spread (:func:`tinyplaces.experiments.alphabet.filter_spread`):
    the ``n_show // 2`` most localized, then the least localized, each titled with its
    spread in pixels; ``which`` names the settings in the title (e.g. "the recommended
    settings")."""
    from tinyplaces.experiments.alphabet import filter_spread, random_filter_spread

    W = np.asarray(components)
    spread = filter_spread(W)
    order = np.argsort(np.where(np.isfinite(spread), spread, np.inf), kind="stable")
    if len(order) > n_show:
        order = np.r_[order[:n_show // 2], order[len(order) - (n_show - n_show // 2):]]
    n = len(order)
    cols = int(math.ceil(math.sqrt(n)))
    rows = int(math.ceil(n / cols))
    fig = _new_figure(figsize=(max(cols * 0.75, 5.0), rows * 0.72 + 0.8))
    axes = fig.subplots(rows, cols, squeeze=False)
    for ax in axes.ravel():
        ax.axis("off")
    for ax, i in zip(axes.ravel(), order, strict=False):
        lim = np.abs(W[i]).max() or 1.0
        ax.imshow(W[i].reshape(24, 32), cmap="gray", vmin=-lim, vmax=lim)
        ax.set_title(f"{spread[i]:.1f}", fontsize=6, pad=1)
    shown = (f"the {n_show // 2} most and {n - n_show // 2} least localized of {len(W)}"
             if n < len(W) else f"all {len(W)}, most localized first")
    of = f" ({which})" if which else ""
    fig.suptitle(f"Figure 2{of}. First-layer DBN features, 32x24: {shown}\nspread in px above "
                 f"each (median {np.nanmedian(spread):.1f}; Gaussian random filters "
                 f"{random_filter_spread():.1f}); grey = 0, each scaled to its largest "
                 "weight", fontsize=8)
    return fig


def plot_filters(components, path, n_show=100, which=None):
    """Save :func:`figure_filters` to ``path``."""
    _save(figure_filters(components, n_show, which), path)


def figure_bars(cells, metric, title):
    """Figures 3/4: per lab (rows) and training illumination (columns), one bar per test
    illumination with its value written in it; the paper's cell (mean over the test
    illuminations) as a dashed line where the cell has one (``cell["paper"]``); with
    ``metric="threshold"`` a grey bar beside each with the fraction of frames accepted."""
    labs = list(dict.fromkeys(c["lab"] for c in cells))
    trains = list(dict.fromkeys(c["train_condition"] for c in cells))
    conds = list(dict.fromkeys(t for c in cells for t in c["per_test_condition"]))
    fig = _new_figure(figsize=(1.0 + 2.7 * len(trains), 1.0 + 2.3 * len(labs)))
    axes = fig.subplots(len(labs), len(trains), squeeze=False, sharey=True)
    paper_row = {"no_threshold": "no_threshold", "threshold": "threshold"}.get(metric)
    pairs = [(metric, "C0", "accuracy" if metric != "threshold" else
              "accuracy on the accepted frames")]
    if metric == "threshold":
        pairs.append(("acceptance", "0.75", "frames accepted"))
    width = 0.8 / len(pairs)
    x = np.arange(len(conds))
    for cell in cells:
        ax = axes[labs.index(cell["lab"]), trains.index(cell["train_condition"])]
        for k, (key, color, label) in enumerate(pairs):
            vals = [cell["per_test_condition"].get(t, {}).get(key) for t in conds]
            vals = [np.nan if v is None else 100 * v for v in vals]
            bars = ax.bar(x + (k - (len(pairs) - 1) / 2) * width, vals, width * 0.92,
                          color=color, label=label)
            ax.bar_label(bars, labels=["" if np.isnan(v) else f"{v:.0f}" for v in vals],
                         label_type="center", fontsize=7,
                         color="white" if color == "C0" else "black")
        paper = (cell.get("paper") or {}).get(paper_row) if paper_row else None
        if paper is not None:
            ax.axhline(100 * paper, color="0.15", ls="--", lw=1,
                       label="paper's Table 1, this cell (COLD, mean over test "
                             "illuminations)")
        ax.set_xticks(x, [_tested(cells, t) for t in conds], fontsize=8)
        ax.set_xlabel("tested on", fontsize=8)
        ax.set_ylim(0, 100)
        ax.set_yticks(range(0, 101, 20))
        ax.tick_params(axis="y", labelsize=7)
        ax.grid(axis="y", alpha=0.3)
        ax.set_axisbelow(True)
    for j, t in enumerate(trains):
        axes[0, j].set_title(f"trained on {t or 'train/'}", fontsize=9)
    for i, lab in enumerate(labs):
        axes[i, 0].set_ylabel(f"{lab}\n% of frames", fontsize=8)
    handles = {label: None for _, _, label in pairs}   # bars first, then the paper's line
    for ax in axes.ravel():
        for h, label in zip(*ax.get_legend_handles_labels(), strict=True):
            handles[label] = handles.get(label) or h
    fig.legend(list(handles.values()), list(handles), loc="outside lower center",
               fontsize=7, ncols=len(handles), frameon=False)
    fig.suptitle(title, fontsize=10)
    return fig


def plot_bars(cells, path, metric, title):
    """Save :func:`figure_bars` to ``path``."""
    _save(figure_bars(cells, metric, title), path)


def figure_coverage(curve, threshold):
    """Accuracy on accepted frames against the fraction accepted, over all thresholds."""
    fig = _new_figure(figsize=(4.8, 3.6))
    ax = fig.subplots()
    cov, acc, thr = (np.asarray(curve[k], float) for k in ("coverage", "accuracy",
                                                              "thresholds"))
    ax.plot(100 * cov, 100 * acc, "-", label="softmax on DBN features")
    if len(thr):
        i = int(np.searchsorted(-thr, -threshold, side="right")) - 1
        if 0 <= i < len(thr):
            ax.plot(100 * cov[i], 100 * acc[i], "ro", label=f"threshold {threshold:g}")
    (a0, a1), (y0, y1) = PAPER["acceptance"], PAPER["threshold"]
    from matplotlib.patches import Rectangle

    ax.add_patch(Rectangle((100 * a0, 100 * y0), 100 * (a1 - a0), 100 * (y1 - y0),
                           facecolor="0.6", alpha=0.35, edgecolor="0.3",
                           label=f"paper, threshold {PAPER_THRESHOLD:g} (COLD)"))
    ax.set_xlabel("frames accepted (%)")
    ax.set_ylabel("accuracy on accepted frames (%)")
    ax.set_xlim(0, 100)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("Accuracy-coverage, every cell's test frames pooled", fontsize=9)
    return fig


def plot_coverage(curve, path, threshold):
    """Save :func:`figure_coverage` to ``path``."""
    _save(figure_coverage(curve, threshold), path)


def figure_confusions(cells):
    """One row-normalised confusion matrix per cell (rows: true room, columns: predicted
    room, softmax without threshold), the fractions written in the cells."""
    labs = list(dict.fromkeys(c["lab"] for c in cells))
    trains = list(dict.fromkeys(c["train_condition"] for c in cells))
    k = max(len(c["confusion"]["labels"]) for c in cells)
    side = 1.0 + 0.32 * k
    fig = _new_figure(figsize=(side * len(trains) + 1.2, side * len(labs) + 1.0))
    axes = fig.subplots(len(labs), len(trains), squeeze=False)
    image = None
    rooms = []
    for cell in cells:
        ax = axes[labs.index(cell["lab"]), trains.index(cell["train_condition"])]
        labels = cell["confusion"]["labels"]
        rooms += labels
        M = np.asarray(cell["confusion"]["matrix"], float)
        M = M / np.maximum(M.sum(axis=1, keepdims=True), 1)
        image = ax.imshow(M, cmap="Blues", vmin=0, vmax=1)
        for (i, j), v in np.ndenumerate(M):
            if v >= 0.005:
                ax.text(j, i, f"{v:.2f}"[1:] if v < 1 else "1", ha="center", va="center",
                        fontsize=5.5, color="white" if v > 0.6 else "black")
        ax.set_xticks(range(len(labels)), labels, rotation=90, fontsize=6)
        ax.set_yticks(range(len(labels)), labels, fontsize=6)
        ax.set_xlabel("predicted room", fontsize=7)
        ax.set_ylabel("true room", fontsize=7)
        ax.set_title(f"{cell['lab']}: trained on {_trained(cell)}", fontsize=7)
    for ax in axes.ravel():
        if not ax.images:
            ax.axis("off")
    bar = fig.colorbar(image, ax=axes.ravel().tolist(), shrink=0.8)
    bar.set_label("fraction of the true room's frames", fontsize=8)
    bar.ax.tick_params(labelsize=7)
    fig.suptitle("Confusion matrices (softmax, no threshold); rows sum to 1", fontsize=9)
    _add_room_legend(fig, rooms)
    return fig


def plot_confusions(cells, path):
    """Save :func:`figure_confusions` to ``path``."""
    _save(figure_confusions(cells), path)


def render_report(results, artifacts, out_dir):
    """Write ``results.json``, ``report.md`` and every figure into ``out_dir``.

    The paper's values are attached first (:func:`tinyplaces.experiments.paper.attach_paper`):
    ``results.json`` holds them under each cell and in ``paper``.

    Parameters
    ----------
    results : dict
        As returned by :func:`tinyplaces.experiments.run_protocol`, with ``data``,
        ``config`` (``threshold`` at least), ``seeds`` and ``versions`` added.
    artifacts : dict
        ``samples`` (list of dicts, see :func:`figure_samples`), ``filters``
        ((n_hidden, 768) first-layer weights) and ``runs`` (test runs to draw, from
        :func:`tinyplaces.experiments.runs.pick_report_runs`: their path and timeline,
        :mod:`tinyplaces.experiments.run_figures`, listed in ``results["run_figures"]``);
        any may be missing.
    out_dir : str or Path

    Returns
    -------
    dict mapping each written file's role to its path.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    results = attach_paper(results)
    thr = _threshold(results)
    cells = results["table1"]
    # role -> (file name, how to draw it); None: the figure's data are missing
    figures = {
        "fig1": ("fig1_samples.png", artifacts.get("samples") and (
            lambda p: plot_samples(artifacts["samples"], p))),
        "fig2": ("fig2_filters.png", artifacts.get("filters") is not None and (
            lambda p: plot_filters(artifacts["filters"], p))),
        "fig2_recommended": ("fig2_filters_recommended.png",
                             artifacts.get("filters_recommended") is not None and (
            lambda p: plot_filters(artifacts["filters_recommended"], p,
                                   which="the recommended settings"))),
        "fig3": ("fig3_accuracy.png", lambda p: plot_bars(
            cells, p, "no_threshold",
            "Figure 3. Accuracy without threshold (%), per lab and training illumination")),
        "fig4": ("fig4_threshold.png", lambda p: plot_bars(
            cells, p, "threshold",
            f"Figure 4. Accuracy on the frames accepted at threshold {thr:g} (%)")),
        "coverage": ("coverage.png", lambda p: plot_coverage(results["coverage"], p, thr)),
        "confusion": ("confusion.png", lambda p: plot_confusions(cells, p)),
    }
    figures = {k: v for k, v in figures.items() if v[1]}
    files = {"results": out / "results.json", "report": out / "report.md"}
    if artifacts.get("runs"):   # drawn first: the report lists them
        from tinyplaces.experiments.run_figures import plot_runs

        drawn, _ = plot_runs(artifacts["runs"], out, max_runs=len(artifacts["runs"]))
        results["run_figures"] = []
        for run, entry in zip(artifacts["runs"], drawn, strict=True):
            for role in ("path", "timeline"):
                if entry[role]:
                    files[f"{role}:{run['run']}"] = Path(entry[role])
            results["run_figures"].append({
                "run": run["run"], "model": run.get("model", ""),
                "accuracy": run["accuracy"],
                **{role: entry[role] and Path(entry[role]).name
                   for role in ("path", "timeline")}})
    stage, total = "writing the report", len(figures) + 1
    report(stage, 0, total)
    write_results(results, files["results"])
    files["report"].write_text(render_markdown(results))
    report(stage, 1, total)
    for i, (role, (name, draw)) in enumerate(figures.items()):
        files[role] = out / name
        draw(files[role])
        report(stage, i + 2, total)
    return {k: str(v) for k, v in files.items()}
