"""The report of the Table 1 protocol: the paper's cells beside ours, the text taken from
the run's configuration, the cells a mean leaves out, and figures people can read (axis
titles, values, colour bar, legends, >= 150 dpi)."""

import json

import numpy as np
import pytest
from PIL import Image

from tinyplaces.experiments import render_report
from tinyplaces.experiments import report as R
from tinyplaces.experiments.paper import COMPARED, paper_table1
from tinyplaces.experiments.protocol import summarize

FIGURES = ("fig1_samples.png", "fig2_filters.png", "fig3_accuracy.png",
           "fig4_threshold.png", "coverage.png", "confusion.png")
SIM = {"labA": "sim-saarbruecken", "labB": "sim-freiburg"}


def as_run(results, labs=None, threshold=0.55, kind="simulated"):
    """The protocol's results as reproduce completes them, the labs renamed."""
    table = [dict(c, lab=(labs or {}).get(c["lab"], c["lab"])) for c in results["table1"]]
    return dict(results, table1=table, summary=summarize(table),
                data={"kind": kind, "real": kind != "simulated", "path": "/data",
                      "n_frames": 2400, "fingerprint": "0" * 64},
                config={"quick": True, "threshold": threshold}, seeds={"random_state": 0},
                versions={"tinyplaces": "test"})


def test_report_files_are_written(protocol_run, tmp_path):
    idx, tiny, results, artifacts, _ = protocol_run
    results = as_run(results, SIM)
    labs = np.asarray(idx["lab"])
    samples = [{"lab": SIM[labs[i]], "room": idx["category"][i],
                "condition": idx["condition"][i], "frame": (tiny[i] * 255).astype(np.uint8),
                "tiny": tiny[i]} for i in range(10, len(idx), 120)]
    files = render_report(results, dict(artifacts, samples=samples), tmp_path)
    assert set(files) == {"results", "report", "fig1", "fig2", "fig3", "fig4", "coverage",
                          "confusion"}
    for name in FIGURES:
        with Image.open(tmp_path / name) as im:
            assert im.format == "PNG" and min(im.info["dpi"]) >= 150, name
    text = (tmp_path / "report.md").read_text()
    assert "SIMULATED" in text and "not available" not in text
    loc = results["dbn"]["locality"]
    assert loc["n_filters"] == artifacts["filters"].shape[0]
    assert f"median spread {loc['median_spread']:.1f} px" in text
    back = json.loads((tmp_path / "results.json").read_text())
    paper = paper_table1()
    for cell in back["table1"]:   # the paper's values recorded under each cell
        want = paper[(cell["lab"].removeprefix("sim-"), cell["train_condition"])]
        assert {k: cell["paper"][k] for k in want} == want
        assert cell["paper"]["compared"] == "simulated lab named after it"
    assert back["paper"]["compared"] == COMPARED["simulated lab named after it"]
    assert back["paper"]["n_matched"] == 6


def _row(text, start):
    """The row of the report's Table 1 that starts with ``start``, split into cells."""
    table1 = text[text.index("## Table 1"):text.index("## Per test illumination")]
    (line,) = [line for line in table1.splitlines() if line.startswith(start)]
    return [v.strip() for v in line.strip("|").split("|")]


def test_table1_sets_each_cell_beside_the_papers(protocol_run):
    *_, results, _, _ = protocol_run
    results = as_run(results, SIM)
    text = R.render_markdown(results)
    paper = paper_table1()
    for cell in results["table1"]:
        real = cell["lab"].removeprefix("sim-")
        p, ours = paper[(real, cell["train_condition"])], cell["per_test_condition_mean"]
        row = _row(text, f"| {cell['lab']} (paper: {real}) | {cell['train_condition']} |")
        assert row[2:] == [f"{100 * v:.1f}" for v in (
            p["ullah2008"], ours["no_threshold"], p["no_threshold"], ours["svm"], p["svm"],
            ours["threshold"], p["threshold"], ours["acceptance"])]
    # means: ours over the 6 cells, the paper's over the same 6 cells and over its 9
    mine = results["summary"]["per_test_condition_mean"]
    row = _row(text, "| **mean, ours** (6 cells)")
    assert row[3] == f"**{100 * mine['no_threshold']:.1f}**"
    same = [v for (lab, _), v in paper.items() if lab in ("saarbruecken", "freiburg")]
    row = _row(text, "| **mean, paper** (the same cells: 6)")
    assert row[2] == f"{100 * np.mean([v['ullah2008'] for v in same]):.1f}" == "81.9"
    assert row[6] == f"{100 * np.mean([v['svm'] for v in same]):.1f}"
    assert row[8] == f"{100 * np.mean([v['threshold'] for v in same]):.1f}"
    row = _row(text, "| **mean, paper** (all its cells: 9)")
    assert row[2] == "83.2" and row[4] == "71.1" and row[8] == "86.2"
    assert COMPARED["simulated lab named after it"] in text


def test_what_is_compared_is_said_for_real_cold_and_other_data(protocol_run):
    *_, results, _, _ = protocol_run
    real = R.render_markdown(as_run(results, {"labA": "saarbruecken", "labB": "freiburg"},
                                    kind="cold"))
    assert COMPARED["same lab"] in real and "(paper:" not in real
    assert _row(real, "| saarbruecken | night |")[2] == "86.5"   # Ullah et al.
    other = R.render_markdown(as_run(results, kind="folder"))    # labs labA, labB
    assert COMPARED[None] in other
    row = _row(other, "| labA | cloudy |")
    assert row[2] == row[4] == row[6] == row[8] == "–"           # no paper cell
    assert _row(other, "| **mean, paper** (all its cells: 9)")[2] == "83.2"
    assert "the same cells" not in other


def test_threshold_text_comes_from_the_configuration(protocol_run, monkeypatch, tmp_path):
    *_, results, artifacts, _ = protocol_run
    results = as_run(results, SIM, threshold=0.6)
    text = R.render_markdown(results)
    assert "threshold 0.6 " in text and "softmax, thr 0.6 |" in text
    for line in text.splitlines():     # 0.55 is only ever the paper's threshold
        if "0.55" in line:
            assert "paper" in line.lower() or line.startswith("| paper"), line
    seen = {}
    monkeypatch.setattr(R, "plot_bars", lambda cells, path, metric, title:
                        seen.setdefault(metric, title))
    monkeypatch.setattr(R, "plot_coverage", lambda curve, path, threshold:
                        seen.setdefault("coverage", threshold))
    monkeypatch.setattr(R, "plot_confusions", lambda cells, path: None)
    R.render_report(results, {"filters": None}, tmp_path)
    assert "threshold 0.6 " in seen["threshold"] and seen["coverage"] == 0.6


def test_a_dropped_cell_is_said_in_the_report(protocol_run):
    *_, results, _, _ = protocol_run
    table = [dict(c) for c in results["table1"]]
    table[1]["threshold"] = float("nan")          # as when threshold accepts nothing
    run = as_run(dict(results, table1=table))
    text = R.render_markdown(run)
    assert "- The mean of 'softmax, thr 0.55' is over 5 of 6 cells: it is undefined in " \
           "labA trained on night, where threshold 0.55 accepted no frame." in text
    assert f"**{100 * run['summary']['threshold']:.1f}** (5 of 6 cells)" in text


def test_confusion_figure_has_axis_titles_colour_bar_and_numbers(protocol_run):
    *_, results, _, _ = protocol_run
    cells = results["table1"]
    fig = R.figure_confusions(cells)
    matrices = [ax for ax in fig.axes if ax.images and ax.get_xlabel()]
    assert len(matrices) == len(cells)
    for ax, cell in zip(matrices, cells, strict=True):
        assert ax.get_xlabel() == "predicted room" and ax.get_ylabel() == "true room"
        M = np.asarray(cell["confusion"]["matrix"], float)
        M /= M.sum(axis=1, keepdims=True)
        shown = {(round(t.get_position()[1]), round(t.get_position()[0])):
                 float(t.get_text()) for t in ax.texts}
        want = {(i, j): v for (i, j), v in np.ndenumerate(M) if v >= 0.005}
        assert shown.keys() == want.keys()
        for ij, v in want.items():
            assert shown[ij] == pytest.approx(v, abs=0.0051)  # 2 decimals
    (bar,) = [ax for ax in fig.axes if ax.get_ylabel() == "fraction of the true room's frames"]
    assert "rows sum to 1" in fig.get_suptitle()
    assert "1PO one-person office" in fig.get_supxlabel()


def test_bar_figures_have_a_tested_on_axis_and_their_values(protocol_run):
    *_, results, _, _ = protocol_run
    cells = as_run(results, SIM)["table1"]
    cells = R.attach_paper({"table1": cells})["table1"]
    fig = R.figure_bars(cells, "threshold", "Figure 4")
    axes = [ax for ax in fig.axes if ax.patches]
    assert len(axes) == len(cells)
    for ax, cell in zip(axes, cells, strict=True):
        assert ax.get_xlabel() == "tested on"
        assert [t.get_text() for t in ax.get_xticklabels()] == ["cloudy", "night", "sunny"]
        per = cell["per_test_condition"]
        want = [f"{100 * per[c][k]:.0f}" for k in ("threshold", "acceptance")
                for c in ("cloudy", "night", "sunny")]
        assert [t.get_text() for t in ax.texts] == want
        (line,) = ax.lines        # the paper's cell
        assert line.get_ydata()[0] == pytest.approx(100 * cell["paper"]["threshold"])
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert labels[:2] == ["accuracy on the accepted frames", "frames accepted"]


def test_samples_figure_names_the_lab_of_each_row_and_the_rooms():
    rng = np.random.default_rng(0)
    samples = [{"lab": lab, "room": room, "condition": cond,
                "frame": rng.integers(0, 256, (48, 64), dtype=np.uint8),
                "tiny": rng.random((24, 32))}
               for lab in ("freiburg", "saarbruecken") for room in ("CR", "2PO")
               for cond in ("cloudy", "night")]
    fig = R.figure_samples(samples)
    rows = [ax.get_ylabel() for ax in fig.axes if ax.get_ylabel()]
    assert rows == ["CR\nfreiburg", "2PO\nfreiburg", "CR\nsaarbruecken", "2PO\nsaarbruecken"]
    assert [ax.get_title() for ax in fig.axes[:4]] == [
        "cloudy: frame", "cloudy: 32x24", "night: frame", "night: 32x24"]
    assert fig.get_supxlabel() == "Rooms: CR corridor   2PO two-person office"


def test_report_compares_within_a_point_as_level():
    assert R._compare(0.002) == R._compare(-0.009) == "is level with"
    assert R._compare(0.015) == "beats" and R._compare(-0.02) == "does not beat"
    assert R._compare(None) == "cannot be compared with"


def test_report_reads_the_curve_at_the_papers_acceptance_rates():
    # 4 frames, confidences 0.9 > 0.8 > 0.5 > 0.3, the third one wrong
    curve = {"coverage": [0.25, 0.5, 0.75, 1.0], "accuracy": [1.0, 1.0, 2 / 3, 0.75],
             "thresholds": [0.9, 0.8, 0.5, 0.3]}
    (line,) = R._coverage_lines(curve)
    assert "66.7 % on 75 % of the frames (threshold 0.50)" in line
    assert "75.0 % on 100 % of the frames (threshold 0.30)" in line  # 80 %: next point
    assert line.endswith("all frames: 75.0 %.")
    assert R._coverage_lines(None) == [] and R._coverage_lines({"coverage": []}) == []


def test_settings_rows_are_a_table_with_the_comparisons_said():
    """The paper's, recommended and fine-tuned rows per cell, their means, the training
    times, and each comparison said plainly whichever way it goes."""
    def row(acc, thr=None):
        return {"no_threshold": acc, "threshold": thr, "acceptance": 0.5 if thr else None,
                "per_test_condition_mean": acc}

    cells = [{"lab": "labA", "train_condition": "cloudy", "paper": row(0.70, 0.8),
              "recommended": row(0.74, 0.85), "fine_tuned": {**row(0.72), "best_epoch": 3,
                                                             "train_s": 1.25},
              "pixels": row(0.73), "paper_pixels": row(0.69)}]
    summary = {k: v for k, v in cells[0].items() if isinstance(v, dict)}
    results = {"settings_rows": {"cells": cells, "summary": {**summary, "n_cells": 1},
                                 "timings": {"recommended_dbn_fit_s": 12.0,
                                             "recommended_cells_s": 0.5,
                                             "fine_tune_cells_s": 1.3}},
               "timings": {"dbn_fit_s": 8.0}}
    text = "\n".join(R._settings_lines(results, 0.55))
    assert "| labA | cloudy | 70.0 | 74.0 | 72.0 | 73.0 | 69.0 | 3, 1.2 |" in text
    assert "| **mean** (1 cells) | | **70.0** | **74.0** | **72.0** |" in text
    assert "paper's alphabet 8 s, the recommended 12 s" in text
    # the recommended row is the fine-tuned one (PlaceRecognizer()'s default)
    assert "Recommended (fine-tuned) vs the paper's settings: +2.0 points — the " \
           "recommended row beats the paper's row here; the softmax alone on the " \
           "recommended alphabet +4.0." in text
    assert "Fine-tuned vs the softmax alone: -2.0 points — fine-tuning does not beat" in text
    assert "pixels by >= 3 points': -1.0 points — not met (the softmax alone on the " \
           "alphabet: +1.0)." in text
    cells[0]["fine_tuned"]["no_threshold"] = summary["fine_tuned"]["no_threshold"] = 0.77
    assert "pixels by >= 3 points': +4.0 points — met (the softmax alone" in "\n".join(
        R._settings_lines(results, 0.55))
    cells[0]["fine_tuned"]["no_threshold"] = summary["fine_tuned"]["no_threshold"] = 0.72
    assert "fig2_filters_recommended" not in text                 # no locality, no figure
    results["settings_rows"]["dbn"] = {"locality": {
        "median_spread": 2.0, "random_median_spread": 11.5, "ratio_to_random": 0.17}}
    text = "\n".join(R._settings_lines(results, 0.55))
    assert "- The recommended alphabet's first-layer features (the generative DBN, before " \
           "fine-tuning): median spread 2.0 px against 11.5 px" in text
    assert "target <= 0.5: localized" in text
    assert "first layers fine-tuned" not in text                  # none recorded
    results["settings_rows"]["dbn"]["fine_tuned_median_spread"] = 2.3
    text = "\n".join(R._settings_lines(results, 0.55))
    assert "- Its first layers fine-tuned on each cell: median spread 2.3 px (the median " \
           "over the cells; ratio 0.20 to random filters')." in text
    assert "![Figure 2 of the recommended settings](fig2_filters_recommended.png)" in text
    assert R._settings_lines({}, 0.55) == []
    # what fine-tuning trained on, as the run recorded it (none recorded: as they are)
    assert "training run only, on its frames as they are, stopped early" in text
    results["settings_rows"]["settings"] = {"fine_tune_params": {"max_shift": 2}}
    text = "\n".join(R._settings_lines(results, 0.55))
    assert "on its frames shifted by up to 2 pixels (drawn anew each epoch)" in text
    results["settings_rows"]["settings"] = {"fine_tune_params": {"max_shift": 0}}
    assert "on its frames as they are" in "\n".join(R._settings_lines(results, 0.55))
