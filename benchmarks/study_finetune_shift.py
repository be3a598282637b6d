"""Does fine-tuning gain from shifted training frames? (issue 10, the photographs)

    OMP_NUM_THREADS=1 python benchmarks/study_finetune_shift.py --seed 0 [--shifts 0 1 2]

On the development split of the Places365 photographs' ``train/`` (the last 250 images
of each room held out, as the CNN's settings were chosen; ``eval/`` is not read), fits
the recommended alphabet (``recognizer.RECOMMENDED``, torch backend, one thread) on the
other 1,250 a room, then per variant fits the head: the softmax alone
(``fine_tune=False``), and fine-tuning with each ``max_shift`` (0: the frames and their
mirror images as they are, today's fine-tuning; s > 0: each batch's frames shifted by
up to s pixels each way, drawn anew each epoch, as the CNN trains). Prints one JSON line
per variant: accuracy on the held-out 1,500, the epoch kept, seconds and the load.

``--final`` scores the choice once on ``eval/`` instead: the same variants with the
alphabet and the heads fitted on all 9,000 photographs of ``train/`` (as
``PlaceRecognizer(fine_tune=True).fit`` does, and ``PlaceRecognizer()`` since the sixth
session; the softmax alone is ``PlaceRecognizer(fine_tune=False)``).
"""

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

PHOTOS = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "places365-rooms"


def development_split(labels, n_held=250):
    """Row masks (train, held): the last ``n_held`` rows of each room held out."""
    held = np.zeros(len(labels), bool)
    for room in np.unique(labels):
        held[np.flatnonzero(labels == room)[-n_held:]] = True
    return ~held, held


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--shifts", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--final", action="store_true",
                    help="fit on all of train/ and score eval/ (once, for the choice)")
    args = ap.parse_args()
    import torch
    from threadpoolctl import threadpool_limits

    from tinyplaces import PlaceRecognizer
    from tinyplaces.datasets import load_image_folder
    from tinyplaces.experiments.protocol import _as_tiny
    from tinyplaces.preprocessing.cache import cached_tiny_images
    from tinyplaces.recognition.recognizer import RECOMMENDED

    torch.set_num_threads(1)
    threadpool_limits(1)
    tiny, index = cached_tiny_images(load_image_folder(PHOTOS / "train"))
    tiny, labels = _as_tiny(tiny), np.asarray(index["label"])
    tr, held = development_split(labels)
    if args.final:
        ev_tiny, ev_index = cached_tiny_images(load_image_folder(PHOTOS / "eval"))
        tiny = np.concatenate([tiny, _as_tiny(ev_tiny)])
        labels = np.concatenate([labels, np.asarray(ev_index["label"])])
        tr = np.r_[np.ones(len(tr), bool), np.zeros(len(ev_tiny), bool)]
        held = ~tr
    t0 = time.perf_counter()
    rec = PlaceRecognizer(**RECOMMENDED, backend="torch",
                          random_state=args.seed).fit_features(tiny[tr])
    alphabet_s = time.perf_counter() - t0
    variants = [("softmax", None)] + [(f"fine-tuned, shift {s}", s) for s in args.shifts]
    for name, shift in variants:
        t0 = time.perf_counter()
        rec.set_params(fine_tune=shift is not None,
                       fine_tune_params=None if shift is None else {"max_shift": shift})
        rec.fit_head(tiny[tr], labels[tr])
        acc = rec.score(tiny[held], labels[held])
        history = getattr(rec, "fine_tune_history_", {})
        print(json.dumps({"seed": args.seed, "variant": name, "accuracy": acc,
                          "scored_on": "eval/" if args.final else "development split",
                          "best_epoch": history.get("best_epoch"),
                          "s": time.perf_counter() - t0, "alphabet_s": alphabet_s,
                          "load": os.getloadavg()}), flush=True)


if __name__ == "__main__":
    main()
