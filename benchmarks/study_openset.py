"""How should the novelty statistics be combined to rank a room never seen? (issue 11)

On a development world (the simulated world of ``--world-seed``, 1 by default, never the
default seed-0 world the README reports), the open-set protocol of
:mod:`tinyplaces.experiments.openset` (leave one room out; the paper's settings, as
``tinyplaces reproduce`` runs it) is run once per room and everything a score needs is
cached: the ten novelty statistics of every frame and of the novelty model's held-out
frames under that room's alphabet, the top-layer codes of every frame and of the frames
the alphabet learned, and each cell's max-softmax score. Each candidate score is then
cheap:

- ``max``: the present rule, ``max_k z_k`` (:class:`NoveltyDetector`);
- ``neighbour``: the neighbour statistic alone;
- ``gated``: ``max_k z_k`` above the cut ``tau`` (the decision unchanged), and below it the
  neighbour statistic's ``z`` alone, so that the frames accepted as normal are ranked
  by how far their code is from every code learned (``min(z_nb, tau)`` there);
- ``sum``: ``sum_k z_k``, every statistic's evidence at once (each ``z_k >= 0``: 0 at
  the median, 1 at its reference quantile);
- ``gated sum``: ``max_k z_k`` above the cut, and below it ``sum_k z_k`` (squashed
  under the cut by ``t / (t + 1)``: the ranking of ``NoveltyDetector(below_cut="all")``,
  whose squash differs but is monotone too);
- ``gated models``: the same with the sum over the statistics of the models learned
  from the frames' content alone (``MODEL_STATISTICS``; ``below_cut="models"``, the
  default since the fourth session);
- each with banks of 2,000 (the default), 5,000 or all of the alphabet's frames.

Measured per room and mean, as ``run_openset`` measures them: the AUROC of the unseen
room's test frames against the known rooms' (all test frames, and the test runs the
alphabet never saw), against max-softmax's; the decisions at the cut (the share of the
unseen room called novel, of known frames called novel), which ``gated`` leaves as
``max`` has them.

    OMP_NUM_THREADS=1 python benchmarks/study_openset.py [--world-seed 1]
        [--cache DIR] [--out benchmarks/results]

The per-room models cost one alphabet each (about a minute with the torch backend);
cached under ``--cache`` (default ``$TINYPLACES_CACHE/study_openset/seed<N>``).
"""

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))

from study_alphabet import load_sim, write_study  # noqa: E402

BANKS = (2000, 5000, None)


def prepare_room(data, room, cache):
    """The cached arrays of the open set with ``room`` left out (see the docstring)."""
    path = Path(cache) / f"{room}.npz"
    if path.exists():
        return dict(np.load(path))
    from tinyplaces import PlaceRecognizer
    from tinyplaces.experiments.reproduce import FULL
    from tinyplaces.recognition.novelty import top_codes
    from tinyplaces.recognition.recognizer import DEFAULT_C, PAPER, make_head

    tiny, labels, cells = data["tiny"].reshape(-1, 768), data["labels"], data["cells"]
    tiny = tiny.astype(np.float32) / 255 if tiny.dtype == np.uint8 else tiny
    train_all = np.unique(np.concatenate([c["train"] for c in cells]))
    rows = train_all[labels[train_all] != room]
    if len(rows) > FULL["max_dbn_frames"]:
        rows = rows[np.linspace(0, len(rows) - 1, FULL["max_dbn_frames"]).round().astype(int)]
    t0 = time.perf_counter()
    rec = PlaceRecognizer(**PAPER, backend="torch", random_state=0).fit_features(tiny[rows])
    fit_s = time.perf_counter() - t0
    held = rec._novelty_held_out(tiny[rows], tiny[rows])
    S_held = rec._novelty_statistics(tiny[rows][held])
    S_all = rec._novelty_statistics(tiny)
    dbn = rec._novelty_dbn()
    first = dbn.layers_[0]._mean_hiddens(rec._novelty_whiten(tiny).astype(
        dbn.layers_[0].components_.dtype))
    codes = top_codes(dbn, first).astype(np.float32)
    F = rec.transform(tiny)
    for i, cell in enumerate(cells):
        tr = cell["train"][labels[cell["train"]] != room]
        te = np.concatenate([r for _, _, r in cell["tests"]])
        if not (labels[te] == room).any() or len(np.unique(labels[tr])) < 2:
            continue
        head = make_head("softmax", C=DEFAULT_C["softmax"], max_iter=1000).fit(F[tr],
                                                                              labels[tr])
        # a frame is tested in one cell per training illumination: kept per cell below
        msp_cell = 1 - head.predict_proba(F[te]).max(axis=1)
        np.savez(Path(cache) / f"{room}_cell{i}.npz", te=te, msp=msp_cell)
    out = {"S_held": S_held, "S_all": S_all, "codes": codes, "alpha_rows": rows,
           "held": held, "center": rec.novelty_.center_, "hi": rec.novelty_.scale_high_,
           "lo": rec.novelty_.scale_low_, "tau": rec.novelty_threshold_, "fit_s": fit_s}
    np.savez(path, **out)
    return out


def _z(S, P):
    d = S - P["center"]
    return np.maximum(d / P["hi"], -d / P["lo"])


def scores_of(P, bank):
    """Per rule, the score of every frame, and the cut: the detector
    refitted as ``NoveltyDetector.fit`` fits it, with the neighbour column from a bank of
    ``bank`` codes (None: all)."""
    from tinyplaces.recognition.novelty import (
        MODEL_STATISTICS,
        STATISTICS,
        CodeNeighbours,
        NoveltyDetector,
    )

    k = list(STATISTICS).index("neighbour")
    S_all, S_held = P["S_all"].copy(), P["S_held"].copy()
    if bank != 2000:
        alpha = P["alpha_rows"][~P["held"].astype(bool)]
        nb = CodeNeighbours(max_frames=bank or len(alpha)).fit(P["codes"][alpha])
        S_all[:, k] = nb.distance(P["codes"])
        S_held[:, k] = nb.distance(P["codes"][P["alpha_rows"][P["held"].astype(bool)]])
    det = NoveltyDetector().fit(S_held)
    Q = {"center": det.center_, "hi": det.scale_high_, "lo": det.scale_low_}
    Z_all = _z(S_all, Q)
    tau = det.novelty_threshold_
    mx, total = Z_all.max(axis=1), Z_all.sum(axis=1)
    models = Z_all[:, [list(STATISTICS).index(n) for n in MODEL_STATISTICS]].sum(axis=1)
    return {"max": mx, "neighbour": Z_all[:, k],
            "gated": np.where(mx > tau, mx, np.minimum(Z_all[:, k], tau)),
            "sum": total,
            "gated sum": np.where(mx > tau, mx, tau * total / (total + 1)),
            "gated models": np.where(mx > tau, mx, tau * models / (models + 1))}, tau


def main(argv=None):
    from sklearn.metrics import roc_auc_score

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--world-seed", type=int, default=1)
    parser.add_argument("--cache", default=None)
    parser.add_argument("--out", default="benchmarks/results")
    args = parser.parse_args(argv)
    cache = Path(args.cache or Path(os.environ.get("TINYPLACES_CACHE", ".cache"))
                 / "study_openset" / f"seed{args.world_seed}")
    cache.mkdir(parents=True, exist_ok=True)
    data = load_sim(args.world_seed)
    labels, cells = data["labels"], data["cells"]
    train_all = np.unique(np.concatenate([c["train"] for c in cells]))
    rooms = sorted(set(labels[train_all].tolist()))
    results = {}
    for room in rooms:
        P = prepare_room(data, room, cache)
        print(f"{room}: alphabet {float(P['fit_s']):.0f} s", flush=True)
        seen = np.zeros(len(labels), dtype=bool)
        seen[P["alpha_rows"]] = True
        cell_files = sorted(cache.glob(f"{room}_cell*.npz"))
        for bank in BANKS:
            rules, tau = scores_of(P, bank)
            for rule, score in rules.items():
                key = f"{rule}, bank {bank or 'all'}"
                rows = []
                for f in cell_files:
                    c = np.load(f)
                    te, msp = c["te"], c["msp"]
                    nov = labels[te] == room
                    new = ~seen[te]
                    rows.append((roc_auc_score(nov, score[te]), roc_auc_score(nov, msp),
                                 roc_auc_score(nov[new], score[te][new]),
                                 float((score[te][nov] > tau).mean()),
                                 float((score[te][~nov] > tau).mean())))
                results.setdefault(key, {})[room] = np.mean(rows, axis=0).tolist()
    names = ["AUROC", "max-softmax", "AUROC new runs", "unseen called novel",
             "known called novel"]
    lines = [f"Open-set score combinations, development world seed {args.world_seed} "
             f"(mean over rooms {', '.join(rooms)})", "",
             "| score | " + " | ".join(names) + " | per room AUROC |",
             "| --- |" + " --- |" * (len(names) + 1)]
    for key, per_room in results.items():
        m = np.mean(list(per_room.values()), axis=0)
        lines.append(f"| {key} | " + " | ".join(f"{v:.3f}" for v in m) + " | "
                     + ", ".join(f"{r} {v[0]:.3f}" for r, v in per_room.items()) + " |")
    print("\n".join(lines))
    write_study({"world_seed": args.world_seed, "columns": names, "results": results},
                args.out, f"study_openset_seed{args.world_seed}")
    (Path(args.out) / f"study_openset_seed{args.world_seed}.md").write_text(
        "\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
