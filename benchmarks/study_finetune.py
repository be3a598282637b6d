"""Paper vs recommended vs fine-tuned vs pixels on the development data (issue 10, item 4).

    python benchmarks/study_finetune.py --data dev [--quick] [--ft lr=0.001,max_epochs=30]
    python benchmarks/study_finetune.py --data photos

``dev``: the simulated world of seed 1 (never the default seed-0 world), its 9 cells;
``photos``: the Places365 photographs' train/eval split (one cell). Prints one JSON line
with the summary, the timings and the load average. Run single-threaded
(OMP_NUM_THREADS=1 ...).
"""

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

PHOTOS = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "places365-rooms"


def load(data, quick):
    from tinyplaces.datasets import concat_indexes, load_cold, load_image_folder
    from tinyplaces.experiments.protocol import cold_cells, folder_cells
    from tinyplaces.experiments.reproduce import simulated_world
    from tinyplaces.preprocessing.cache import cached_tiny_images

    if data == "dev":
        index = load_cold(simulated_world(quick=quick, random_state=1))
        tiny, index = cached_tiny_images(index)
        cells, temporal = cold_cells(index), True
    else:
        tr, ev = load_image_folder(PHOTOS / "train"), load_image_folder(PHOTOS / "eval")
        tr_tiny, tr = cached_tiny_images(tr)
        ev_tiny, ev = cached_tiny_images(ev)
        index, tiny = concat_indexes([tr, ev]), np.concatenate([tr_tiny, ev_tiny])
        cells, temporal = folder_cells(len(tr), len(ev), name="places365"), False
    labels = np.asarray(index["category"])
    if not (labels != "").all():
        labels = np.where(labels == "", np.asarray(index["label"]), labels)
    return tiny, labels, cells, np.asarray(index["sequence_id"]), temporal


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", choices=["dev", "photos"], default="dev")
    ap.add_argument("--quick", action="store_true", help="reproduce's QUICK epochs/frames")
    ap.add_argument("--ft", default="", help="fine_tune_params, k=v,k=v")
    ap.add_argument("--no-paper", action="store_true")
    ap.add_argument("--backend", choices=["numpy", "torch"], default="torch",
                    help="DBN backend (torch: one thread)")
    args = ap.parse_args()
    if args.backend == "torch":
        import torch

        torch.set_num_threads(1)
    from tinyplaces.experiments.protocol import run_protocol, settings_rows
    from tinyplaces.experiments.reproduce import FULL, QUICK
    from tinyplaces.recognition.recognizer import PAPER, RECOMMENDED

    mode = QUICK if args.quick else FULL
    ft = {k: (float(v) if "." in v or "e" in v else int(v))
          for k, v in (kv.split("=") for kv in args.ft.split(",") if kv)} or None
    tiny, labels, cells, seq, temporal = load(args.data, args.quick)
    t0 = time.perf_counter()
    paper = None
    if not args.no_paper:
        paper, _ = run_protocol(tiny, labels, cells, sequence_ids=seq, temporal=temporal,
                                backend=args.backend, max_dbn_frames=mode["max_dbn_frames"],
                                **{**PAPER, "n_iter": mode["n_iter"]})
    t_paper = time.perf_counter() - t0
    rows, _ = settings_rows(tiny, labels, cells, {**RECOMMENDED, "n_iter": mode["n_iter"]},
                         sequence_ids=seq, paper=paper, max_dbn_frames=mode["max_dbn_frames"],
                         fine_tune_params=ft, backend=args.backend)
    print(json.dumps({"data": args.data, "quick": args.quick, "ft": ft,
                      "summary": rows["summary"], "timings": rows["timings"],
                      "paper_s": t_paper, "backend": args.backend,
                      "paper_summary": None if paper is None else {
                          k: paper["summary"][k] for k in ("no_threshold", "pixels_softmax")},
                      "paper_dbn_fit_s": None if paper is None
                      else paper["timings"]["dbn_fit_s"],
                      "best_epochs": [c["fine_tuned"]["best_epoch"] for c in rows["cells"]],
                      "cells": [{k: (v["no_threshold"] if isinstance(v, dict) else v)
                                 for k, v in c.items()} for c in rows["cells"]],
                      "loadavg": os.getloadavg()}))


if __name__ == "__main__":
    main()
