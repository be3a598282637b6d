"""Does the softmax gain from shifted copies of the training frames? (issue 10, photographs)

On the two development data sets (``photos``: ``../shared/data/places365-rooms``, learned
on ``train/``, scored on ``eval/``; ``sim``: the simulated world of seed 1, the mean of
the paper's 9 cells), never on the default seed-0 world the README reports. The
recommended alphabet (``PlaceRecognizer()``'s whitening and DBN, learned on the frames and
their mirror images as ``augment="flip"`` does) is learned once per ``--seed``; the
softmax (C = 0.01, both layers' codes) then learns from each training frame and its
mirror image (what ``augment="flip"`` does today), and in addition from copies shifted by
``s`` pixels left, right, up and down (``s`` = 1 or 2 tiny-image pixels: 20 or 40 pixels
of a 640x480 frame; the border row or column repeated), a translation the robot's pose
and a photographer's framing make. Accuracy without threshold, against the same softmax
without the shifted copies.

    OMP_NUM_THREADS=1 python benchmarks/study_shift.py --data photos --seed 0

Writes ``study_shift_<data>_seed<seed>.json``.
"""

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))


def shifted(tiny, dx, dy):
    """Flat tiny images (n, 768) moved by ``dx`` pixels right and ``dy`` down, the border
    repeated, (n, 768) float32."""
    T = np.asarray(tiny, dtype=np.float32).reshape(len(tiny), 24, 32)
    T = np.pad(T, ((0, 0), (abs(dy), abs(dy)), (abs(dx), abs(dx))), mode="edge")
    T = T[:, abs(dy) - dy:abs(dy) - dy + 24, abs(dx) - dx:abs(dx) - dx + 32]
    return np.ascontiguousarray(T).reshape(len(tiny), 768)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", choices=["photos", "sim"], default="photos")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="benchmarks/results")
    args = ap.parse_args(argv)

    from sklearn.preprocessing import StandardScaler
    from study_alphabet import recommended_alphabet, write_study

    from tinyplaces.recognition.recognizer import make_head

    a = recommended_alphabet(args.data, args.seed)
    tiny, y, cells, rows, mirrored, zca, dbn, fit_s = (
        a[k] for k in ("tiny", "y", "cells", "rows", "mirrored", "zca", "dbn", "fit_s"))

    def features(T):
        return dbn.transform(zca.transform(T))

    F, Fm = features(tiny), features(mirrored)
    sc = StandardScaler().fit(np.concatenate([F[rows], Fm[rows]]))
    results = {"data": args.data, "seed": args.seed, "dbn_fit_s": fit_s}
    for s in (0, 1, 2):
        accs = []
        for cell in cells:
            tr = cell["train"]
            te = np.concatenate([r for _, _, r in cell["tests"]])
            parts = [F[tr], Fm[tr]]
            if s:
                for dx, dy in ((s, 0), (-s, 0), (0, s), (0, -s)):
                    parts += [features(shifted(tiny[tr], dx, dy)),
                              features(shifted(mirrored[tr], dx, dy))]
            X = sc.transform(np.concatenate(parts))
            t1 = time.perf_counter()
            head = make_head("softmax", C=None, max_iter=1000).fit(X, np.tile(y[tr],
                                                                             len(parts)))
            p = head.predict_proba(sc.transform(F[te]))
            accs.append(float(np.mean(head.classes_[p.argmax(1)] == y[te])))
        key = f"shift {s}" if s else "mirror images only"
        results[key] = {"accuracy": float(np.mean(accs)), "per_cell": accs,
                        "head_fit_s": time.perf_counter() - t1}
        print(f"{args.data} seed {args.seed}, {key}: {100 * np.mean(accs):.1f} %", flush=True)
    write_study(results, args.out, f"study_shift_{args.data}_seed{args.seed}")


if __name__ == "__main__":
    main()
