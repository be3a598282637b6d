"""The Table 1 protocol on a small COLD-like world (tests/experiments/protocol_world.py) on
which the recognizer is far above chance: rates checked against the per-frame outputs,
the relations the paper states checked with margins measured on that world, and no
label of a test frame reaching any classifier."""

import json
from pathlib import Path

import numpy as np
import pytest
from protocol_world import CHANCE, CONDS, ROOMS, run_world

from tinyplaces.datasets import FrameIndex
from tinyplaces.experiments import cold_cells, folder_cells, render_report, run_protocol
from tinyplaces.experiments.protocol import GAINS, RATES, cell_name, summarize, visit_vote
from tinyplaces.recognition import threshold_scores


def test_cold_cells_follow_the_protocol():
    idx = FrameIndex({
        "lab": ["a"] * 6 + ["b"] * 3,
        "part": ["A", "A", "A", "A", "B", "B", "", "", ""],
        "condition": ["cloudy", "cloudy", "night", "sunny", "cloudy", "night", "night",
                      "night", "sunny"],
        "sequence_id": ["a/s1c1", "a/s1c2", "a/s1n1", "a/s1s1", "a/s3c1", "a/s3n1", "b/n1",
                        "b/n2", "b/s1"],
    })
    cells = cold_cells(idx)
    got = [(c["lab"], c["train_condition"], c["train_sequence"], [t[0] for t in c["tests"]])
           for c in cells]
    assert got == [
        ("a", "cloudy", "a/s1c1", ["a/s1c2", "a/s1n1", "a/s1s1"]),   # part B not tested
        ("a", "night", "a/s1n1", ["a/s1c1", "a/s1c2", "a/s1s1"]),
        ("a", "sunny", "a/s1s1", ["a/s1c1", "a/s1c2", "a/s1n1"]),
        ("b", "night", "b/n1", ["b/n2", "b/s1"]),
        ("b", "sunny", "b/s1", ["b/n1", "b/n2"]),
    ]
    assert cells[0]["train"].tolist() == [0]


def test_folder_cells_is_one_cell():
    (cell,) = folder_cells(3, 2)
    assert cell["train"].tolist() == [0, 1, 2] and cell["tests"][0][2].tolist() == [3, 4]


def test_every_rate_is_the_one_of_the_per_frame_outputs(protocol_run):
    """Oracle: each rate of each cell (pooled and per test illumination) recomputed here
    from the frames' probabilities and decisions, and the confusion matrix counted."""
    idx, _, results, artifacts, _ = protocol_run
    labels, conds = np.asarray(idx["category"]), np.asarray(idx["condition"])
    thr = 0.55
    assert len(results["table1"]) == len(artifacts["predictions"]) == 6
    for cell, out in zip(results["table1"], artifacts["predictions"], strict=True):
        y, P, classes = labels[out["rows"]], out["proba"], out["classes"]
        assert set(idx["sequence_id"][out["rows"]]) == set(cell["test_sequences"])
        top, conf = classes[P.argmax(axis=1)], P.max(axis=1)
        H = out["temporal"]
        for where, m in [("all", np.ones(len(y), bool))] + [
                (c, conds[out["rows"]] == c) for c in CONDS]:
            got = cell if where == "all" else cell["per_test_condition"][where]
            kept = m & (conf >= thr)
            want = {"n_frames": m.sum(), "no_threshold": np.mean(top[m] == y[m]),
                    "svm": np.mean(out["svm"][m] == y[m]),
                    "pixels_softmax": np.mean(out["pixels"][m] == y[m]),
                    "acceptance": kept.sum() / m.sum(),
                    "threshold": np.mean(top[kept] == y[kept]),
                    "temporal": np.mean(classes[H[m].argmax(axis=1)] == y[m]),
                    "visit_vote_oracle": np.mean(out["visit_vote"][m] == y[m])}
            for k, v in want.items():
                assert got[k] == pytest.approx(v, abs=1e-12), (cell_name(cell), where, k)
        M = np.zeros((len(ROOMS), len(ROOMS)), int)
        names = cell["confusion"]["labels"]
        for t, p in zip(y, top, strict=True):
            M[names.index(t), names.index(p)] += 1
        assert cell["confusion"]["matrix"] == M.tolist()
    json.dumps(results)  # JSON-able as is


def test_summary_means_say_over_how_many_cells(protocol_run):
    *_, results, _, _ = protocol_run
    table, s = results["table1"], results["summary"]
    for k in RATES:
        assert s[k] == pytest.approx(np.mean([c[k] for c in table]))
        assert s["n_cells"][k] == 6
    for k, (a, b) in GAINS.items():
        assert s[k] == pytest.approx(np.mean([c[a] - c[b] for c in table]))
    assert s["n_cells_total"] == 6 and s["dropped_cells"] == {}
    # the paper's statistic: per cell the mean over its 3 test illuminations
    for c in table:
        assert c["per_test_condition_mean"]["no_threshold"] == pytest.approx(
            np.mean([p["no_threshold"] for p in c["per_test_condition"].values()]))
    assert s["per_test_condition_mean"]["threshold"] == pytest.approx(
        np.mean([c["per_test_condition_mean"]["threshold"] for c in table]))


def test_a_cell_where_nothing_is_accepted_is_left_out_and_named():
    nan = float("nan")
    table = [{"lab": "a", "train_condition": "cloudy", "no_threshold": 0.6, "svm": 0.6,
              "threshold": 0.8, "acceptance": 0.5, "temporal": None,
              "per_test_condition_mean": {"threshold": 0.8}},
             {"lab": "a", "train_condition": "night", "no_threshold": 0.3, "svm": 0.3,
              "threshold": nan, "acceptance": 0.0, "temporal": None,
              "per_test_condition_mean": {"threshold": nan}},
             {"lab": "b", "train_condition": "", "no_threshold": 0.7, "svm": 0.6,
              "threshold": 0.9, "acceptance": 0.8, "temporal": None,
              "per_test_condition_mean": {"threshold": 0.9}}]
    s = summarize(table)
    assert s["threshold"] == pytest.approx(0.85) and s["n_cells"]["threshold"] == 2
    assert s["no_threshold"] == pytest.approx(1.6 / 3) and s["n_cells"]["no_threshold"] == 3
    # the gain compares the same cells: (0.8 - 0.6 + 0.9 - 0.7) / 2, not 0.85 - 0.533
    assert s["threshold_gain"] == pytest.approx(0.2) and s["n_cells"]["threshold_gain"] == 2
    assert s["dropped_cells"] == {"threshold": ["a trained on night"],
                                  "threshold_gain": ["a trained on night"]}
    assert s["temporal"] is None and s["n_cells"]["temporal"] == 0  # not run: not dropped
    assert s["per_test_condition_mean"]["dropped_cells"] == {
        "threshold": ["a trained on night"]}


def test_the_recognizer_is_far_above_chance_and_the_papers_relations_hold(protocol_run):
    """Margins measured on this world (seed 0; in brackets the extremes over world and
    run seeds 0-5): every cell's softmax accuracy 71.0-73.3 % (>= 68.6 %) against 20 %
    chance; mean 71.9 % (70.3-73.4); threshold 0.55: 80.9 % on 71.8 % of the frames,
    +9.0 points (+8.6..+10.9), at least +5.3 in every cell (+5.3); HMM filter 90.8 %,
    +18.9 (+15.1..+19.9), at least +16.1 in every cell (+13.5); SVM - softmax +0.3
    (-1.2..+0.5); DBN - pixels +8.3 (+5.9..+9.4)."""
    *_, results, _, _ = protocol_run
    table, s = results["table1"], results["summary"]
    for c in table:
        assert c["no_threshold"] >= 2 * CHANCE + 0.15, cell_name(c)        # >= 55 %
        assert c["threshold"] - c["no_threshold"] >= 0.02, cell_name(c)
        assert c["temporal"] - c["no_threshold"] >= 0.08, cell_name(c)
    assert s["no_threshold"] >= 0.60
    assert s["threshold_gain"] >= 0.05 and 0.5 <= s["acceptance"] <= 0.95
    assert s["temporal_gain"] >= 0.10
    assert abs(s["svm_minus_softmax"]) <= 0.03
    assert s["dbn_minus_pixels"] >= 0.03
    assert s["visit_vote_gain"] >= 0.10


def test_no_label_of_a_test_frame_reaches_a_classifier(protocol_run):
    """Leakage: permuting the labels of the frames that only serve as tests (the second
    run of each illumination) changes no probability or decision of any cell. Fails if
    a classifier or filter is fitted on test rows (e.g. ``F[te], labels[te]``)."""
    idx, tiny, results, artifacts, _ = protocol_run
    labels = np.asarray(idx["category"]).copy()
    train = np.unique(np.concatenate([c["train"] for c in cold_cells(idx)]))
    test_only = np.setdiff1d(np.arange(len(labels)), train)
    assert len(test_only) == len(labels) // 2
    labels[test_only] = np.random.default_rng(1).permutation(labels[test_only])
    again, art = run_world(idx, tiny, labels=labels)
    for before, after in zip(artifacts["predictions"], art["predictions"], strict=True):
        np.testing.assert_array_equal(before["rows"], after["rows"])
        # (visit_vote is left out: it is cut by the true visits, by design an oracle)
        for k in ("proba", "svm", "pixels", "temporal", "temporal_scaled"):
            np.testing.assert_array_equal(before[k], after[k], err_msg=k)
    # the labels did move: the accuracies they give are near chance now
    assert again["summary"]["no_threshold"] < results["summary"]["no_threshold"] - 0.2


def test_progress_counts_the_cells(protocol_run):
    *_, seen = protocol_run
    cells = [(d, t) for stage, d, t in seen if stage.startswith("classifiers of the")]
    assert cells == [(i, 6) for i in range(7)]
    features = [(d, t) for stage, d, t in seen if stage.startswith("features of all")]
    assert features == [(0, 1), (1, 1)]


def test_visit_vote_against_enumeration():
    """Per true visit, the vote is the room that agrees with the most single-frame
    decisions; checked by counting the agreement of every room on every visit."""
    rng = np.random.default_rng(3)
    rooms = np.array(["CR", "KT", "PA", "TL"])
    y = np.repeat(rng.choice(rooms, 12), rng.integers(1, 9, 12))
    pred = np.where(rng.random(len(y)) < 0.55, y, rng.choice(rooms, len(y)))
    lengths = np.array([len(y) // 3, len(y) - len(y) // 3])
    vote = visit_vote(y, pred, lengths)
    t = 0
    for n in lengths:
        ys = y[t:t + n]
        cut = np.r_[0, np.flatnonzero(ys[1:] != ys[:-1]) + 1, n] + t
        for a, b in zip(cut[:-1], cut[1:], strict=True):
            assert len(set(vote[a:b])) == 1  # one room per visit
            assert np.sum(pred[a:b] == vote[a]) == max(np.sum(pred[a:b] == r) for r in rooms)
        t += n
    # a run of one label across the sequence boundary is two visits
    assert visit_vote(["CR"] * 4, ["CR", "CR", "KT", "KT"], [2, 2]).tolist() == \
        ["CR", "CR", "KT", "KT"]
    assert visit_vote(["CR"] * 4, ["CR", "CR", "KT", "KT"]).tolist() == ["CR"] * 4


def test_visit_vote_ties_inputs_and_no_bound():
    # ties go to the label sorted first
    assert visit_vote(["A"] * 4, ["KT", "CR", "KT", "CR"]).tolist() == ["CR"] * 4
    # not an upper bound: a wrong majority scores 0 where single frames had 40 %
    assert visit_vote(["A"] * 5, ["A", "A", "B", "B", "B"]).tolist() == ["B"] * 5
    assert visit_vote([], []).shape == (0,)
    with pytest.raises(ValueError, match="same 1-D shape"):
        visit_vote(["A"] * 4, ["A"] * 3)
    with pytest.raises(ValueError, match="sum to"):
        visit_vote(["A"] * 4, ["A"] * 4, [2, 1])


def test_folder_mode_has_no_temporal_rows(tmp_path):
    rng = np.random.default_rng(0)
    n_tr, n_ev = 60, 30
    y = np.array(["CR", "KT", "PA"] * ((n_tr + n_ev) // 3))
    tiny = rng.random((n_tr + n_ev, 24, 32), dtype=np.float32)
    for k, room in enumerate(["CR", "KT", "PA"]):
        tiny[y == room, :, 10 * k:10 * k + 10] += 0.5
    tiny = np.clip(tiny, 0, 1)
    results, artifacts = run_protocol(tiny, y, folder_cells(n_tr, n_ev), temporal=False,
                                      hidden_layer_sizes=(16, 8), n_iter=2, random_state=0)
    (cell,) = results["table1"]
    assert "visit_vote_oracle" not in cell and cell["temporal"] is None
    s = results["summary"]
    assert s["visit_vote_gain"] is None and s["temporal_gain"] is None
    results.update(data={"kind": "folder", "real": True, "n_frames": n_tr + n_ev},
                   config={"quick": True, "threshold": 0.55}, seeds={"random_state": 0},
                   versions={"tinyplaces": "test"})
    artifacts["samples"] = None
    text = Path(render_report(results, artifacts, tmp_path)["report"]).read_text()
    assert "Visit majority vote" not in text and "not measured" in text


def test_curve_consistent_with_threshold_scores(protocol_run):
    *_, results, _, _ = protocol_run
    c = results["coverage"]
    assert c["coverage"][-1] == pytest.approx(1.0)
    assert np.all(np.diff(c["coverage"]) > 0)
    # at full coverage the curve's accuracy is the pooled no-threshold accuracy
    n = sum(cell["n_frames"] for cell in results["table1"])
    pooled = sum(cell["no_threshold"] * cell["n_frames"] for cell in results["table1"]) / n
    assert c["accuracy"][-1] == pytest.approx(pooled)
    assert threshold_scores(["a"], [[1.0, 0.0]], ["a", "b"]) == (1.0, 1.0)


def test_settings_rows_recommended_and_fine_tuned_see_no_test_label(protocol_run):
    """The recommended and fine-tuned rows (and their pixels) beside the paper's: each
    cell's classifiers and fine-tuning see its training run only, so permuting the labels
    of the frames that only serve as tests moves no probability; fine-tuning keeps an
    epoch per cell and the paper's row is the protocol's."""
    from protocol_world import FAST_DBN

    from tinyplaces.experiments.protocol import settings_rows

    idx, tiny, results, _, _ = protocol_run
    labels = np.asarray(idx["category"]).copy()
    kw = {"sequence_ids": np.asarray(idx["sequence_id"]), "C": 0.1, "random_state": 0,
          "fine_tune_params": {"max_epochs": 4, "learning_rate": 1e-3}}
    settings = FAST_DBN   # this small world's settings, not the recommended ones
    rows, art = settings_rows(tiny, labels, cold_cells(idx), settings, paper=results, **kw)
    assert rows["summary"]["paper"]["no_threshold"] == results["summary"]["no_threshold"]
    for name in ("recommended", "fine_tuned", "pixels"):
        assert 0.5 < rows["summary"][name]["no_threshold"] <= 1
    assert all(0 <= c["fine_tuned"]["best_epoch"] <= 4 for c in rows["cells"])
    # Figure 2 and the locality are the alphabet's own (the generative DBN, as
    # fit_features leaves it), not a cell's fine-tuned copy; each cell's is recorded
    from tinyplaces import PlaceRecognizer
    from tinyplaces.experiments.alphabet import locality_summary
    from tinyplaces.experiments.protocol import _alphabet_rows

    alphabet = PlaceRecognizer(**settings, C=0.1, threshold=0.55, random_state=0,
                               fine_tune_params=kw["fine_tune_params"]).fit_features(
        tiny[_alphabet_rows(cold_cells(idx), None)])
    np.testing.assert_array_equal(
        art["filters"], alphabet.pipeline_.named_steps["dbn"].layers_[0].components_)
    assert rows["dbn"]["locality"] == locality_summary(art["filters"])
    spreads = [c["fine_tuned"]["first_layer_median_spread"] for c in rows["cells"]]
    assert rows["dbn"]["fine_tuned_median_spread"] == np.median(spreads)
    assert any(s != rows["dbn"]["locality"]["median_spread"] for s in spreads)
    train = np.unique(np.concatenate([c["train"] for c in cold_cells(idx)]))
    test_only = np.setdiff1d(np.arange(len(labels)), train)
    labels[test_only] = np.random.default_rng(1).permutation(labels[test_only])
    _, again = settings_rows(tiny, labels, cold_cells(idx), settings, **kw)
    for before, after in zip(art["proba"], again["proba"], strict=True):
        for name in ("recommended", "fine_tuned", "pixels"):
            np.testing.assert_array_equal(before[name], after[name], err_msg=name)
