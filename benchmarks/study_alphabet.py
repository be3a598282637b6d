"""Which training makes the DBN's alphabet localized, and does it pay? (issue 10, item 3)

For each setting of each ingredient, the DBN alphabet is learned and measured on the two
development data sets, never on the default seed-0 world the README reports:

- ``sim``: the simulated world of seed 1, the paper's protocol
  (:func:`tinyplaces.experiments.protocol.run_protocol`, 9 cells): mean softmax accuracy
  over the cells on DBN features and, with the same softmax, on the whitened pixels;
- ``photos``: ``../shared/data/places365-rooms``, softmax trained on ``train/``,
  accuracy on ``eval/`` (6 rooms, chance 16.7 %), DBN features vs whitened pixels.

Each row gives the median spread of the first-layer filters
(:func:`tinyplaces.experiments.filter_spread`; Gaussian random filters: 11.52 px), its
ratio to the random reference (target <= 0.5), the two accuracies and the DBN's training
time. One setting changes one ingredient of the base settings: ``--base paper``, the
paper's; ``--base recipe``, the localizing ingredients on the paper's layer sizes
(unit-variance ZCA, first-layer learning rate 0.01, sparsity 0.05, L1 decay 0.005), where
each row takes one ingredient back or changes it further (the ablations, and the
combinations); ``--base recommended``, ``recognizer.RECOMMENDED`` itself.

    python benchmarks/study_alphabet.py [--ingredients whitening,lr,...] [--mode quick|full]
        [--data sim,photos] [--base paper|recipe|recommended] [--settings NAME,...]
        [--out benchmarks/results] [--force]
    python benchmarks/study_alphabet.py --list

``quick`` (screening) trains at most 30 epochs per layer; ``full`` trains the epochs the
setting says (100 by default). Both learn the alphabet on at most 10,000 frames (the
reproduce command's full mode: all 9,000 of the photographs' train/) unless the setting
says otherwise. Rows already in the JSON are kept (the study resumes where it stopped)
unless ``--force``; several studies may run at once. Writes ``study_alphabet_<mode>.json``
and ``.md`` into ``--out``, and each setting's first-layer filters into ``--out/filters/``.
Run with one BLAS thread on a shared machine::

    OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 python benchmarks/...
"""

import argparse
import copy
import json
import os
import platform
import time
from pathlib import Path

import numpy as np

# -- the settings ------------------------------------------------------------------------
# A setting is a dict of overrides of the base: "whitening" (ZCAWhitening keywords),
# "layer0" / "layer1" (GaussianBernoulliRBM / BernoulliRBM keywords), "hidden" (layer
# sizes; one size: the first layer alone), "n_iter" (epochs per layer), "frames" (most DBN
# training frames; None: all), "seed" (the DBN's random_state).

PAPER = {"whitening": {"epsilon": 0.01}, "layer0": {}, "layer1": {},
         "hidden": (256, 128), "n_iter": 100, "frames": 10000, "seed": 0}

# The localizing ingredients found by the study on the paper's layer sizes (256-128) and
# ZCA epsilon: the base of the ablations ("--base recipe").
RECIPE = {"whitening": {"epsilon": 0.01, "unit_variance": True},
          "layer0": {"learning_rate": 0.01, "sparsity_target": 0.05, "sparsity_cost": 0.5,
                     "weight_decay_l1": 0.005},
          "layer1": {},
          "hidden": (256, 128), "n_iter": 100, "frames": 10000, "seed": 0}


def recommended():
    """``recognizer.RECOMMENDED`` (what PlaceRecognizer(**RECOMMENDED) trains) as study
    settings: the base "--base recommended"."""
    from tinyplaces.recognition.recognizer import RECOMMENDED

    layer0, layer1 = RECOMMENDED["dbn_params"]["layer_params"]
    return {"whitening": dict(RECOMMENDED["whitening_params"]), "layer0": dict(layer0),
            "layer1": dict(layer1), "hidden": tuple(RECOMMENDED["hidden_layer_sizes"]),
            "n_iter": RECOMMENDED["n_iter"], "frames": 10000, "seed": 0}


_UV3 = {"epsilon": 0.001, "unit_variance": True}

# One ingredient changed at a time, from either base. Settings equal to the base are
# skipped (the "base" row is it).
INGREDIENTS = {
    "base": [("as is", {})],
    "whitening": [
        ("epsilon 0.01", {"whitening": {"epsilon": 0.01}}),
        ("epsilon 0.01, unit variance", {"whitening": {"epsilon": 0.01, "unit_variance": True}}),
        ("epsilon 0.001, unit variance", {"whitening": {"epsilon": 0.001,
                                                        "unit_variance": True}}),
        ("epsilon 0.1, unit variance", {"whitening": {"epsilon": 0.1, "unit_variance": True}})],
    "lr": [("lr 0.002", {"layer0": {"learning_rate": 0.002}}),
           ("lr 0.01", {"layer0": {"learning_rate": 0.01}}),
           ("lr 0.03", {"layer0": {"learning_rate": 0.03}})],
    "schedule": [("linear decay", {"layer0": {"learning_rate_schedule": "linear"}})],
    "epochs": [("30 epochs", {"n_iter": 30}), ("100 epochs", {"n_iter": 100}),
               ("300 epochs", {"n_iter": 300})],
    "frames": [("3,000 frames", {"frames": 3000}), ("10,000 frames", {"frames": 10000}),
               ("all frames", {"frames": None})],
    "l2": [("L2 0", {"layer0": {"weight_decay": 0.0}}),
           ("L2 0.0002", {"layer0": {"weight_decay": 0.0002}}),
           ("L2 0.01", {"layer0": {"weight_decay": 0.01}})],
    "l1": [("L1 0", {"layer0": {"weight_decay_l1": 0.0}}),
           ("L1 0.001", {"layer0": {"weight_decay_l1": 0.001}}),
           ("L1 0.002", {"layer0": {"weight_decay_l1": 0.002}}),
           ("L1 0.005", {"layer0": {"weight_decay_l1": 0.005}}),
           ("L1 0.01", {"layer0": {"weight_decay_l1": 0.01}})],
    "sparsity": [("none", {"layer0": {"sparsity_target": None}}),
                 ("target 0.1, cost 0.5", {"layer0": {"sparsity_target": 0.1,
                                                      "sparsity_cost": 0.5}}),
                 ("target 0.05, cost 0.5", {"layer0": {"sparsity_target": 0.05,
                                                       "sparsity_cost": 0.5}}),
                 ("target 0.02, cost 3", {"layer0": {"sparsity_target": 0.02,
                                                     "sparsity_cost": 3.0}})],
    "seed": [("seed 1", {"seed": 1}), ("seed 2", {"seed": 2})],
    "hidden": [("256-128", {"hidden": (256, 128)}), ("512-128", {"hidden": (512, 128)}),
               ("256 (one layer)", {"hidden": (256,)}),
               ("512-256", {"hidden": (512, 256)}), ("1024-256", {"hidden": (1024, 256)})],
    "combos": [
        ("512-128, seed 1", {"hidden": (512, 128), "seed": 1}),
        ("512-128, seed 2", {"hidden": (512, 128), "seed": 2}),
        ("512-128, epsilon 0.001", {"hidden": (512, 128), "whitening": _UV3}),
        ("512-128, epsilon 0.001, seed 1", {"hidden": (512, 128), "whitening": _UV3,
                                            "seed": 1}),
        ("512-128, epsilon 0.001, seed 2", {"hidden": (512, 128), "whitening": _UV3,
                                            "seed": 2}),
        ("epsilon 0.001, seed 1", {"whitening": _UV3, "seed": 1}),
        ("epsilon 0.001, seed 2", {"whitening": _UV3, "seed": 2}),
        ("1024-128, lr 0.005", {"hidden": (1024, 128), "layer0": {"learning_rate": 0.005}}),
        ("1024-128, lr 0.005, seed 1", {"hidden": (1024, 128), "seed": 1,
                                        "layer0": {"learning_rate": 0.005}}),
        ("1024-128, lr 0.005, seed 2", {"hidden": (1024, 128), "seed": 2,
                                        "layer0": {"learning_rate": 0.005}}),
        ("1024-128, lr 0.005, epsilon 0.001", {"hidden": (1024, 128), "whitening": _UV3,
                                               "layer0": {"learning_rate": 0.005}}),
        ("1024-256, lr 0.005", {"hidden": (1024, 256), "layer0": {"learning_rate": 0.005}}),
        ("768-128, lr 0.005", {"hidden": (768, 128), "layer0": {"learning_rate": 0.005}}),
        ("768-128, lr 0.005, seed 1", {"hidden": (768, 128), "seed": 1,
                                       "layer0": {"learning_rate": 0.005}}),
        ("768-128, lr 0.005, seed 2", {"hidden": (768, 128), "seed": 2,
                                       "layer0": {"learning_rate": 0.005}}),
        ("768-128, lr 0.005, epsilon 0.001", {"hidden": (768, 128), "whitening": _UV3,
                                              "layer0": {"learning_rate": 0.005}}),
        ("512-128, all frames", {"hidden": (512, 128), "frames": None}),
        ("512-128, target 0.1", {"hidden": (512, 128),
                                 "layer0": {"sparsity_target": 0.1}}),
        ("512-128, target 0.1, seed 1", {"hidden": (512, 128), "seed": 1,
                                         "layer0": {"sparsity_target": 0.1}}),
        ("512-128, target 0.1, seed 2", {"hidden": (512, 128), "seed": 2,
                                         "layer0": {"sparsity_target": 0.1}})],
    "cd": [("PCD", {"layer0": {"persistent": True}}),
           ("CD-5", {"layer0": {"n_gibbs_steps": 5}})],
    "reconstruction": [("sampled", {"layer0": {"visible_reconstruction": "sample"}})],
    "sigma": [("learned sigma", {"layer0": {"learn_sigma": True}})],
}

MODES = {"quick": {"n_iter": 30}, "full": {}}


def settings_of(base, overrides, mode):
    """The base settings with one setting's overrides and the mode's caps applied."""
    s = copy.deepcopy(base)
    for key, value in overrides.items():
        if key in ("whitening", "layer0", "layer1"):
            s[key] = {**s[key], **value} if key != "whitening" else dict(value)
        else:
            s[key] = value
    cap = MODES[mode]
    if "n_iter" in cap:
        s["n_iter"] = min(s["n_iter"], cap["n_iter"])
    return s


# -- the data ----------------------------------------------------------------------------

def load_sim(seed=1):
    """Tiny images, labels, cells and sequence ids of a development world (the simulated
    world of ``seed``: 1, or another one; never 0, the default world the README reports)."""
    from tinyplaces.datasets import load_cold
    from tinyplaces.experiments.protocol import cold_cells
    from tinyplaces.experiments.reproduce import simulated_world
    from tinyplaces.preprocessing.cache import cached_tiny_images

    if seed == 0:
        raise SystemExit("seed 0 is the default world the README reports: choose settings "
                         "on the development worlds (seed 1, 2, ...)")
    index = load_cold(simulated_world(random_state=seed))
    tiny, index = cached_tiny_images(index)
    return {"tiny": tiny, "labels": np.asarray(index["category"]), "cells": cold_cells(index),
            "sequence_ids": np.asarray(index["sequence_id"])}


def load_photos(root="../shared/data/places365-rooms"):
    """Tiny images, labels and the one cell (train/ -> eval/) of the photographs."""
    from tinyplaces.datasets import load_image_folder
    from tinyplaces.experiments.protocol import folder_cells
    from tinyplaces.preprocessing.cache import cached_tiny_images

    tr, tr_idx = cached_tiny_images(load_image_folder(Path(root) / "train"))
    ev, ev_idx = cached_tiny_images(load_image_folder(Path(root) / "eval"))
    labels = np.concatenate([np.asarray(tr_idx["category"]), np.asarray(ev_idx["category"])])
    return {"tiny": np.concatenate([tr, ev]), "labels": labels,
            "cells": folder_cells(len(tr), len(ev), name="places365-rooms"),
            "sequence_ids": None}


LOADERS = {"sim": load_sim, "photos": load_photos}


def write_study(results, out, name):
    """Write ``results`` as ``<out>/<name>.json`` (the folder made if missing) and say
    where."""
    path = Path(out) / f"{name}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(results, indent=1))
    print(f"wrote {path}")


def load_flat(name):
    """``LOADERS[name]``'s data as (tiny (n, 768) float32 in [0, 1], labels, cells, the
    rows the alphabet learns from: at most 10,000 of the cells' training frames)."""
    from tinyplaces.experiments.protocol import _alphabet_rows

    d = LOADERS[name]()
    tiny = d["tiny"].reshape(len(d["tiny"]), -1)
    tiny = tiny.astype(np.float32) / 255 if tiny.dtype == np.uint8 else tiny.astype(
        np.float32)
    return tiny, np.asarray(d["labels"]), d["cells"], _alphabet_rows(d["cells"], 10000)


def recommended_alphabet(name, seed, backend="torch"):
    """The recommended alphabet (``PlaceRecognizer()``'s whitening and DBN, learned on the
    alphabet's frames and their mirror images, as ``augment="flip"`` does) of the data
    ``name``, DBN ``random_state=seed``: a dict of ``tiny``, ``y``, ``cells``, ``rows``
    (as :func:`load_flat`), ``mirrored`` (every frame's mirror image), ``zca``, ``dbn``
    and ``fit_s`` (the DBN's training time)."""
    from tinyplaces.preprocessing import ZCAWhitening, mirror_images
    from tinyplaces.recognition.recognizer import DEFAULT_WHITENING, PlaceRecognizer

    tiny, y, cells, rows = load_flat(name)
    mirrored = mirror_images(tiny)
    A = np.concatenate([tiny[rows], mirrored[rows]])
    zca = ZCAWhitening(**DEFAULT_WHITENING).fit(A)
    t0 = time.perf_counter()
    dbn = PlaceRecognizer(backend=backend, random_state=seed)._make_dbn()
    dbn.fit(zca.transform(A))
    return {"tiny": tiny, "y": y, "cells": cells, "rows": rows, "mirrored": mirrored,
            "zca": zca, "dbn": dbn, "fit_s": time.perf_counter() - t0}


# -- one measurement -------------------------------------------------------------------

def measure(data, s, filters_path=None):
    """Train the alphabet with settings ``s`` on ``data``, run the protocol, measure;
    the first-layer filters are saved to ``filters_path`` (.npy) when given."""
    from tinyplaces.experiments import locality_summary
    from tinyplaces.experiments.protocol import run_protocol

    layer_params = [dict(s["layer0"]), dict(s["layer1"])][:len(s["hidden"])]
    results, artifacts = run_protocol(
        data["tiny"], data["labels"], data["cells"], sequence_ids=data["sequence_ids"],
        temporal=False, hidden_layer_sizes=tuple(s["hidden"]), n_iter=s["n_iter"],
        batch_size=100, backend="torch", whitening_params=s["whitening"],
        dbn_params={"layer_params": layer_params},
        max_dbn_frames=s["frames"], random_state=s.get("seed", 0))
    if filters_path is not None:
        np.save(filters_path, artifacts["filters"])
    loc = locality_summary(artifacts["filters"])
    summ = results["summary"]
    return {"median_spread": loc["median_spread"], "ratio_to_random": loc["ratio_to_random"],
            "spread_quartiles": loc["quartiles"],
            "dbn_accuracy": summ["no_threshold"], "pixels_accuracy": summ["pixels_softmax"],
            "dbn_minus_pixels": summ["dbn_minus_pixels"], "svm_accuracy": summ["svm"],
            "dbn_fit_s": results["timings"]["dbn_fit_s"],
            "n_training_frames": results["dbn"]["n_training_frames"]}


# -- the table -----------------------------------------------------------------------------

def render(rows, mode):
    """Markdown: one line per (ingredient, setting), both data sets side by side."""
    by = {}
    for r in rows:
        by.setdefault((r["ingredient"], r["setting"]), {})[r["data"]] = r
    head = ("| ingredient | setting | spread sim (px) | spread photos (px) | sim DBN / pixels "
            "| photos DBN / pixels | DBN training s (sim / photos) |")
    out = [f"Study of the alphabet, mode {mode} (random filters: 11.52 px; target <= 5.76)",
           "", head, "| --- " * 7 + "|"]

    def pct(r, k):
        return "-" if r is None or r.get(k) is None else f"{100 * r[k]:.1f}"

    for (ing, setting), d in by.items():
        sim, pho = d.get("sim"), d.get("photos")
        sp = [("-" if r is None else "diverged" if r.get("diverged")
               else f"{r['median_spread']:.1f}") for r in (sim, pho)]
        acc = [("-" if r is None else f"{pct(r, 'dbn_accuracy')} / {pct(r, 'pixels_accuracy')}")
               for r in (sim, pho)]
        ts = " / ".join("-" if r is None or r.get("dbn_fit_s") is None
                        else f"{r['dbn_fit_s']:.0f}" for r in (sim, pho))
        out.append(f"| {ing} | {setting} | {sp[0]} | {sp[1]} | {acc[0]} | {acc[1]} | {ts} |")
    return "\n".join(out) + "\n"


def _save_row(path, row, key, mode):
    """Add ``row`` to the JSON at ``path`` (replacing one of the same ``key``), re-reading
    the file under a lock so that several studies may run at once. Returns the rows."""
    import fcntl

    with open(path.with_suffix(".lock"), "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        doc = json.loads(path.read_text()) if path.exists() else {"rows": []}
        rows = [r for r in doc["rows"] if (r["ingredient"], r["setting"], r["data"]) != key]
        rows.append(row)
        doc.update({"rows": rows, "mode": mode, "machine": platform.node(),
                    "threads": os.environ.get("OMP_NUM_THREADS"),
                    "python": platform.python_version()})
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(doc, indent=1))
        tmp.replace(path)
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--ingredients", default="base,whitening,lr,l1,sparsity")
    ap.add_argument("--mode", choices=sorted(MODES), default="quick")
    ap.add_argument("--data", default="photos,sim")
    ap.add_argument("--base", choices=["paper", "recipe", "recommended"], default="paper")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results"))
    ap.add_argument("--settings", default=None,
                    help="only the settings whose names contain one of these "
                         "comma-separated strings")
    ap.add_argument("--force", action="store_true")
    ap.add_argument("--list", action="store_true", help="list the settings and exit")
    args = ap.parse_args(argv)
    if args.list:
        for ing, settings in INGREDIENTS.items():
            for name, ov in settings:
                print(f"{ing:15s} {name:35s} {json.dumps(ov)}")
        return
    import torch

    from tinyplaces.rbm import TrainingDivergedError

    torch.set_num_threads(1)
    base = {"paper": PAPER, "recipe": RECIPE}.get(args.base) or recommended()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"study_alphabet_{args.mode}.json"
    datasets = [d for d in args.data.split(",") if d]
    for ing in [i for i in args.ingredients.split(",") if i]:
        if ing not in INGREDIENTS:
            raise SystemExit(f"unknown ingredient {ing!r}; known: {', '.join(INGREDIENTS)}")
    cache = {}
    for name in datasets:
        for ing in args.ingredients.split(","):
            for setting, ov in INGREDIENTS[ing]:
                if args.settings and not any(p in setting for p in args.settings.split(",")):
                    continue
                label = setting if args.base == "paper" else f"{setting} (on the {args.base})"
                key = (ing, label, name)
                rows = json.loads(path.read_text())["rows"] if path.exists() else []
                done = [r for r in rows if (r["ingredient"], r["setting"], r["data"]) == key]
                if done and not args.force:
                    continue
                if name not in cache:
                    cache[name] = LOADERS[name]()
                s = settings_of(base, ov, args.mode)
                if ing != "base" and s == settings_of(base, {}, args.mode):
                    continue                      # the base row already measures it
                t0 = time.perf_counter()
                slug = "".join(ch if ch.isalnum() else "_" for ch in f"{ing}_{label}_{name}")
                (out / "filters").mkdir(exist_ok=True)
                try:
                    m = measure(cache[name], s, filters_path=out / "filters" / f"{slug}.npy")
                except TrainingDivergedError as exc:   # a finding, not a crash
                    m = {"diverged": str(exc), "median_spread": None, "dbn_accuracy": None,
                         "pixels_accuracy": None, "dbn_fit_s": None}
                row = {"ingredient": ing, "setting": label, "data": name,
                       "settings": {**s, "hidden": list(s["hidden"])}, **m,
                       "total_s": time.perf_counter() - t0}
                rows = _save_row(path, row, key, args.mode)
                (out / f"study_alphabet_{args.mode}.md").write_text(render(rows, args.mode))
                if "diverged" in m:
                    print(f"{ing:12s} {label:34s} {name:6s} {m['diverged']}", flush=True)
                    continue
                print(f"{ing:12s} {label:34s} {name:6s} spread {m['median_spread']:5.2f} px  "
                      f"DBN {100 * m['dbn_accuracy']:.1f} %  pixels "
                      f"{100 * m['pixels_accuracy']:.1f} %  {m['dbn_fit_s']:.0f} s", flush=True)


if __name__ == "__main__":
    main()
