"""Does learning from mirror images pay? (``PlaceRecognizer(augment="flip")``, issue 10)

On the two development data sets, never on the default seed-0 world the README reports:

- ``photos``: ``../shared/data/places365-rooms``, everything learned on ``train/`` (9,000
  photographs), accuracy on ``eval/`` (600, 6 rooms);
- ``sim``: the simulated world of seed 1, the paper's 9 cells: the alphabet learned once
  on (at most 10,000 of) the cells' training frames, one softmax per cell on its training
  run, the mean accuracy over the cells' test runs (no threshold, no filter).

For the recommended settings (``PlaceRecognizer()``'s whitening and DBN), four
combinations: the whitening and the DBN learned on the frames alone or on the frames and
their mirror images (left to right), and the softmax likewise; and the same softmax on
whitened pixels with and without the mirror images. On the photographs also the
mirror-averaged prediction (the mean of the probabilities of a frame and of its mirror
image; not what ``augment`` does: it costs a second pass per frame). The DBN's
``random_state`` is ``--seed``: run several to see the spread.

    python benchmarks/study_flip.py --data photos --seed 0 [--out benchmarks/results]

Run with one BLAS thread on a shared machine (``OMP_NUM_THREADS=1`` and the like).
Writes ``study_flip_<data>_seed<seed>.json``.
"""

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))


def _flat(a):
    return np.ascontiguousarray(a.reshape(len(a), -1))


def _accuracies(F, Fm, y, cells, fitted_on):
    """Mean test accuracy over the cells of a softmax trained on each cell's frames
    (``plain``) or its frames and their mirror images (``head_flip``), and the
    mirror-averaged predictions (``*_mirror_avg``). The features are standardised as the
    recognizer's pipeline does, once, on the features ``fitted_on`` of the frames the
    alphabet learned (the protocol's cells share that scaling)."""
    from sklearn.preprocessing import StandardScaler

    from tinyplaces.recognition.recognizer import make_head

    sc = StandardScaler().fit(fitted_on)
    A, Am = sc.transform(F), sc.transform(Fm)
    out = {"plain": [], "head_flip": [], "plain_mirror_avg": [], "head_flip_mirror_avg": []}
    for cell in cells:
        tr = cell["train"]
        te = np.concatenate([rows for _, _, rows in cell["tests"]])
        for name, (X, Y) in {"plain": (A[tr], y[tr]),
                             "head_flip": (np.concatenate([A[tr], Am[tr]]),
                                           np.tile(y[tr], 2))}.items():
            h = make_head("softmax", C=None, max_iter=1000).fit(X, Y)
            p = h.predict_proba(A[te])
            out[name].append(float(np.mean(h.classes_[p.argmax(1)] == y[te])))
            p = (p + h.predict_proba(Am[te])) / 2
            out[name + "_mirror_avg"].append(float(np.mean(h.classes_[p.argmax(1)] == y[te])))
    return {k: float(np.mean(v)) for k, v in out.items()} | {"per_cell": out}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", choices=["photos", "sim"], default="photos")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--backend", default="torch")
    ap.add_argument("--out", default="benchmarks/results")
    args = ap.parse_args(argv)

    from study_alphabet import load_flat, write_study

    from tinyplaces.preprocessing import ZCAWhitening, mirror_images
    from tinyplaces.recognition.recognizer import DEFAULT_WHITENING, PlaceRecognizer

    tiny, y, cells, rows = load_flat(args.data)
    mirrored = mirror_images(tiny)
    results = {"data": args.data, "seed": args.seed, "n_alphabet_frames": int(len(rows))}
    for aug in (False, True):
        A = np.concatenate([tiny[rows], mirrored[rows]]) if aug else tiny[rows]
        zca = ZCAWhitening(**DEFAULT_WHITENING).fit(A)
        t0 = time.perf_counter()
        dbn = PlaceRecognizer(backend=args.backend, random_state=args.seed)._make_dbn().fit(
            zca.transform(A))
        fit_s = time.perf_counter() - t0
        F, Fm = dbn.transform(zca.transform(tiny)), dbn.transform(zca.transform(mirrored))
        key = "dbn_flip" if aug else "dbn_plain"
        fitted_on = np.concatenate([F[rows], Fm[rows]]) if aug else F[rows]
        results[key] = {**_accuracies(F, Fm, y, cells, fitted_on), "dbn_fit_s": fit_s}
        print(f"{args.data} seed {args.seed} alphabet {'with' if aug else 'without'} "
              f"mirror images: softmax {100 * results[key]['plain']:.1f} %, with mirror "
              f"images {100 * results[key]['head_flip']:.1f} % (DBN {fit_s:.0f} s)",
              flush=True)
    zca = ZCAWhitening(**DEFAULT_WHITENING).fit(tiny[rows])
    P = zca.transform(tiny)
    results["pixels"] = _accuracies(P, zca.transform(mirrored), y, cells, P[rows])
    print(f"pixels: softmax {100 * results['pixels']['plain']:.1f} %, with mirror images "
          f"{100 * results['pixels']['head_flip']:.1f} %")
    write_study(results, args.out, f"study_flip_{args.data}_seed{args.seed}")


if __name__ == "__main__":
    main()
