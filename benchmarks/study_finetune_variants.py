"""Fine-tuning settings on one fitted recommended alphabet (issue 10, item 4).

    python benchmarks/study_finetune_variants.py dev|photos "learning_rate=1e-3,max_epochs=30" ...

Fits ``recognizer.RECOMMENDED`` once on the data's training frames (as
``protocol.settings_rows`` does; saved to /tmp/ft/alphabet_<data>.tp and reused), then per
variant fine-tunes every cell and prints one JSON line: the mean accuracy over the cells,
per cell, the epochs kept, seconds and the load average. ``dev``: the simulated world of
seed 1; ``photos``: the Places365 train/eval split (see study_finetune.py). Run
single-threaded (OMP_NUM_THREADS=1 ...).
"""

import json
import os
import sys
import time
from pathlib import Path

import numpy as np


def main():
    import torch
    from study_finetune import load

    from tinyplaces import PlaceRecognizer, save
    from tinyplaces import load as load_model
    from tinyplaces.datasets import run_lengths
    from tinyplaces.experiments.protocol import _alphabet_rows, _as_tiny
    from tinyplaces.recognition.recognizer import RECOMMENDED

    torch.set_num_threads(1)
    data, variants = sys.argv[1], sys.argv[2:]
    tiny, labels, cells, seq, temporal = load(data, False)
    tiny = _as_tiny(tiny)
    path = Path(f"/tmp/ft/alphabet_{data}.tp")
    if path.exists():
        rec = load_model(path)
    else:
        rows = _alphabet_rows(cells, 10000)
        rec = PlaceRecognizer(**RECOMMENDED, backend="torch", random_state=0).fit_features(
            tiny[rows])
        path.parent.mkdir(parents=True, exist_ok=True)
        save(rec, path)
    for variant in variants:
        ft = {k: (float(v) if "." in v or "e" in v else int(v))
              for k, v in (kv.split("=") for kv in variant.split(","))}
        accs, epochs, t = [], [], time.perf_counter()
        for c in cells:
            tr, te = c["train"], np.concatenate([r for _, _, r in c["tests"]])
            lengths = run_lengths(seq[tr]) if temporal else np.ones(len(tr), int)
            rec.set_params(fine_tune=True, fine_tune_params=ft).fit_head(
                tiny[tr], labels[tr], lengths)
            accs.append(rec.score(tiny[te], labels[te]))
            epochs.append(rec.fine_tune_history_["best_epoch"])
        print(json.dumps({"variant": ft, "mean": float(np.mean(accs)),
                          "cells": np.round(accs, 4).tolist(), "best_epochs": epochs,
                          "s": time.perf_counter() - t, "load": os.getloadavg()}), flush=True)


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).parent))
    main()
