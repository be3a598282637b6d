"""Calibration, false-novel rate, fault suite and open set on the protocol's small world:
every rate recomputed from its definition."""

import json

import numpy as np
import pytest
from protocol_world import FAST_DBN, ROOMS
from scipy.special import logsumexp, softmax
from sklearn.metrics import roc_auc_score

from tinyplaces.datasets import run_lengths
from tinyplaces.experiments import cold_cells
from tinyplaces.experiments.faults import FAULTS
from tinyplaces.experiments.novelty_study import run_novelty
from tinyplaces.experiments.openset import run_openset
from tinyplaces.recognition import PlaceRecognizer
from tinyplaces.recognition.calibration import (
    expected_calibration_error,
    fit_with_temperature,
    head_logits,
)
from tinyplaces.recognition.recognizer import make_head


@pytest.fixture(scope="module")
def study(protocol_run):
    idx, tiny, _, artifacts, _ = protocol_run
    rec = artifacts["recognizer"]
    cells = cold_cells(idx)
    other = np.random.default_rng(9).random((60, 24, 32), dtype=np.float32)
    results, scores = run_novelty(rec, tiny, idx["category"], cells,
                                  sequence_ids=idx["sequence_id"],
                                  conditions=idx["condition"], other=other, C=0.1)
    return idx, tiny, rec, cells, results, scores


def test_calibration_rates_by_hand(study):
    idx, tiny, rec, cells, results, _ = study
    F, y, seq = rec.transform(tiny.reshape(len(tiny), -1)), idx["category"], idx["sequence_id"]
    confs = {"raw": [], "temperature": []}
    for cell, got in zip(cells, results["calibration"]["cells"], strict=True):
        tr = cell["train"]
        te = np.concatenate([r for _, _, r in cell["tests"]])
        raw = make_head("softmax", C=0.1).fit(F[tr], y[tr])
        cal, t = fit_with_temperature(make_head("softmax", C=0.1), F[tr], y[tr],
                                      run_lengths(seq[tr]))
        assert got["temperature"]["T"] == pytest.approx(t)
        for name, P, cl in (("raw", raw.predict_proba(F[te]), raw.classes_),
                            ("temperature", softmax(head_logits(cal, F[te]) / t, axis=1),
                             cal.classes_)):
            right = cl[P.argmax(1)] == y[te]
            assert got[name]["ece"] == pytest.approx(expected_calibration_error(
                P.max(1), right))
            kept = P.max(1) >= 0.55
            assert got[name]["acceptance"] == pytest.approx(kept.mean())
            assert got[name]["threshold_gain"] == pytest.approx(right[kept].mean()
                                                                 - right.mean())
            confs[name].append((P.max(1), right))
    for name, pairs in confs.items():
        c, r = (np.concatenate(v) for v in zip(*pairs, strict=True))
        assert results["calibration"]["pooled"][name]["pooled_ece"] == pytest.approx(
            expected_calibration_error(c, r))
        assert sum(results["calibration"]["reliability"][name]["count"]) == len(c)


def test_false_novel_per_illumination(study):
    idx, tiny, rec, cells, results, scores = study
    te = np.unique(np.concatenate([r for c in cells for _, _, r in c["tests"]]))
    novel = rec.is_novel(tiny[te])
    conds = np.asarray(idx["condition"])[te]
    fn = results["false_novel"]
    assert fn["all"]["rate"] == pytest.approx(novel.mean())
    for c in ("cloudy", "night", "sunny"):
        assert fn[c]["rate"] == pytest.approx(novel[conds == c].mean())
        assert fn[c]["n_frames"] == (conds == c).sum()
    np.testing.assert_allclose(scores["normal"] * rec.novelty_threshold_,
                               rec.novelty_score(tiny[te]))


def test_fault_suite_counts(study):
    *_, rec, cells, results, scores = study
    faults = results["faults"]
    assert list(faults) == [*FAULTS, "other_dataset"]
    for name, f in faults.items():
        assert max(f["novel"], f["unknown"]) <= f["novel_or_unknown"] <= min(
            1, f["novel"] + f["unknown"]) + 1e-12
        assert len(scores["faults"][name]) == f["n_frames"]
        assert f["novel"] == pytest.approx(np.mean(scores["faults"][name] > 1))
    assert faults["all_black"]["n_frames"] == 200 * len(cells)
    assert faults["other_dataset"]["n_frames"] == 60
    for name in ("all_black", "all_white", "uniform_gray"):   # no contrast: certain
        assert faults[name]["novel"] == 1.0, name
    assert faults["salt_and_pepper"]["novel"] > 0.99   # a 10-epoch DBN on a toy world
    json.dumps(results)


def test_openset_auroc_by_hand(protocol_run):
    idx, tiny, *_ = protocol_run
    labels, cells = np.asarray(idx["category"]), cold_cells(idx)
    results, scores = run_openset(tiny, labels, cells, rooms=["KT"], C=0.1, **FAST_DBN)
    room = results["per_room"]["KT"]
    train = np.unique(np.concatenate([c["train"] for c in cells]))
    rec = PlaceRecognizer(C=0.1, random_state=0, augment="none", **FAST_DBN).fit_features(
        tiny[train[labels[train] != "KT"]])
    T = tiny.reshape(len(tiny), -1)
    F, s = rec.transform(T), rec.novelty_score(T)
    aucs, peers, energies, mahas = [], [], [], []
    for cell in cells:
        tr = cell["train"][labels[cell["train"]] != "KT"]
        te = np.concatenate([r for _, _, r in cell["tests"]])
        head = make_head("softmax", C=0.1).fit(F[tr], labels[tr])
        P = head.predict_proba(F[te])
        aucs.append(roc_auc_score(labels[te] == "KT", s[te]))
        peers.append(roc_auc_score(labels[te] == "KT", 1 - P.max(1)))
        z = head.decision_function(F[te]).reshape(len(te), -1)
        z = np.column_stack([np.zeros(len(z)), z]) if z.shape[1] == 1 else z
        energies.append(roc_auc_score(labels[te] == "KT", -logsumexp(z, axis=1)))
        mus = {c: F[tr][labels[tr] == c].mean(0) for c in np.unique(labels[tr])}
        R = F[tr] - np.stack([mus[c] for c in labels[tr]])
        Sinv = np.linalg.pinv(R.T @ R / len(tr) + 1e-6 * np.eye(F.shape[1]))
        d = np.min([np.einsum("ni,ij,nj->n", F[te] - m, Sinv, F[te] - m)
                    for m in mus.values()], axis=0)
        mahas.append(roc_auc_score(labels[te] == "KT", d))
    assert room["n_cells"] == len(cells)
    assert room["auroc"] == pytest.approx(np.mean(aucs))
    assert room["auroc_max_softmax"] == pytest.approx(np.mean(peers))
    assert room["auroc_energy"] == pytest.approx(np.mean(energies))
    assert room["auroc_mahalanobis"] == pytest.approx(np.mean(mahas), abs=1e-6)
    assert results["mean"]["auroc_gain"] == pytest.approx(np.mean(aucs) - np.mean(peers))
    n_kt = sum((labels[np.concatenate([r for _, _, r in c["tests"]])] == "KT").sum()
               for c in cells)
    assert len(scores["novel"]) == n_kt and set(ROOMS) > {"KT"}
    json.dumps(results)


def test_report_section_and_figures(study, tmp_path):
    from tinyplaces.experiments.novelty_report import (
        figure_novelty,
        figure_reliability,
        novelty_lines,
        render_novelty,
    )

    *_, results, scores = study
    text = "\n".join(novelty_lines(results))
    for fault, v in results["faults"].items():
        assert f"| {fault} | {100 * v['novel_or_unknown']:.1f} % |" in text
    ece = results["calibration"]["pooled"]["temperature"]["pooled_ece"]
    assert f"'pooled ECE <= 0.05 with a temperature': {ece:.3f}" in text
    assert "Open set" not in text                        # not run here
    assert len(figure_novelty(scores).axes) == 2 - 1     # no open-set panel
    assert len(figure_reliability(results["calibration"]).axes[0].lines) == 3
    (tmp_path / "report.md").write_text("# the protocol's report\n")
    files = render_novelty(results, scores, tmp_path)
    md = (tmp_path / "report.md").read_text()
    assert md.startswith("# the protocol's report") and "## Knowing when it does not know" in md
    for key in ("novelty_figure", "reliability_figure"):
        assert open(files[key], "rb").read(8) == b"\x89PNG\r\n\x1a\n"
