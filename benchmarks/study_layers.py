"""Which DBN codes should the softmax read? (the DBN's ``output``, issue 10)

On the two development data sets, never on the default seed-0 world the README reports
(``photos``: ``../shared/data/places365-rooms``, learned on ``train/``, accuracy on
``eval/``; ``sim``: the simulated world of seed 1, the mean over the paper's 9 cells; see
``study_flip.py``). The recommended alphabet (whitening and DBN learned on at most
10,000 training frames and their mirror images) is learned once; then per cell a softmax
on the frames and their mirror images reads

- ``top``: the top layer's probabilities (128, the paper's features);
- ``first``: the first layer's (512);
- ``both``: both side by side (640, ``DBN(output="all")``);

each standardised on the alphabet's frames, at each inverse penalty C of ``--C``. No
threshold, no filter. The DBN's ``random_state`` is ``--seed``: run several.

    python benchmarks/study_layers.py --data photos --seed 0 [--out benchmarks/results]

Run with one BLAS thread on a shared machine (``OMP_NUM_THREADS=1`` and the like).
Writes ``study_layers_<data>_seed<seed>.json``.
"""

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", choices=["photos", "sim"], default="photos")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--C", default="0.001,0.003,0.01,0.03,0.1")
    ap.add_argument("--backend", default="torch")
    ap.add_argument("--out", default="benchmarks/results")
    args = ap.parse_args(argv)

    from sklearn.preprocessing import StandardScaler
    from study_alphabet import recommended_alphabet, write_study

    from tinyplaces.recognition.recognizer import make_head

    a = recommended_alphabet(args.data, args.seed, args.backend)
    tiny, y, cells, rows, mirrored, zca, fit_s = (
        a[k] for k in ("tiny", "y", "cells", "rows", "mirrored", "zca", "fit_s"))
    first, top = a["dbn"].layers_

    def codes(T):
        h1 = first.transform(zca.transform(T).astype(np.float32))
        return h1, top.transform(h1)

    (H1, H2), (M1, M2) = codes(tiny), codes(mirrored)
    results = {"data": args.data, "seed": args.seed, "dbn_fit_s": fit_s,
               "n_alphabet_frames": int(len(rows)), "accuracy": {}}
    for name, (F, Fm) in {"top": (H2, M2), "first": (H1, M1),
                          "both": (np.hstack([H1, H2]), np.hstack([M1, M2]))}.items():
        sc = StandardScaler().fit(np.concatenate([F[rows], Fm[rows]]))
        S, Sm = sc.transform(F), sc.transform(Fm)
        for C in (float(c) for c in args.C.split(",")):
            accs = []
            for cell in cells:
                tr = cell["train"]
                te = np.concatenate([r for _, _, r in cell["tests"]])
                h = make_head("softmax", C=C, max_iter=1000).fit(
                    np.concatenate([S[tr], Sm[tr]]), np.tile(y[tr], 2))
                accs.append(float(np.mean(h.predict(S[te]) == y[te])))
            results["accuracy"][f"{name} C={C:g}"] = float(np.mean(accs))
            print(f"{args.data} seed {args.seed}: {name}, C={C:g}: "
                  f"{100 * np.mean(accs):.1f} %", flush=True)
    write_study(results, args.out, f"study_layers_{args.data}_seed{args.seed}")


if __name__ == "__main__":
    main()
