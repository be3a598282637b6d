"""``tinyplaces reproduce``: the paper's experiments end to end, as a library function.

    data (the simulated world, COLD, or an image folder) -> tiny images (cached)
      -> the protocol of Table 1 (:mod:`tinyplaces.experiments.protocol`)
      -> the report (:mod:`tinyplaces.experiments.report`)

Reference: A. Hasasneh, E. Frenoux, P. Tarroux, ICINCO 2012.
"""

import io
import time
from pathlib import Path

import numpy as np

from tinyplaces._atomic import check_output
from tinyplaces._progress import report
from tinyplaces.exceptions import InputError, InputNotFoundError
from tinyplaces.preprocessing._provenance import fingerprint, versions
from tinyplaces.preprocessing.cache import cache_dir, cached_tiny_images
from tinyplaces.recognition.decision import DEFAULT_THRESHOLD
from tinyplaces.recognition.recognizer import DEFAULT_C, PAPER, RECOMMENDED

__all__ = ["FULL", "QUICK", "check_sources", "reproduce", "simulated_world"]

# Settings of the two reproduce modes. "full" is the paper's DBN training (100 epochs per
# layer, batch 100, every training frame up to 10,000); "quick" trades epochs and frames
# for time. The paper's row (the protocol's main run) trains ``recognizer.PAPER`` for
# these epochs; the recommended and fine-tuned rows ``recognizer.RECOMMENDED`` for the
# same epochs, fine-tuned with ``fine_tune`` (None: ``finetune.DEFAULT_FINE_TUNE``; quick:
# at most 10 epochs at 3e-4: on the 10-epoch alphabet of a probe of the development
# world 1e-3 over-fitted the training illumination on some cells within 3-5 epochs, 3e-4
# gained +3.3 points keeping epochs 0-10).
FULL = {"n_iter": 100, "max_dbn_frames": 10000, "hidden_layer_sizes": (256, 128),
        "fine_tune": None, "sim": {"quick": False}, "baselines": {"quick": False}}


QUICK = {"n_iter": 10, "max_dbn_frames": 3000, "hidden_layer_sizes": (256, 128),
         "fine_tune": {"learning_rate": 3e-4, "max_epochs": 10}, "sim": {"quick": True},
         "baselines": {"quick": True}}


def simulated_world(quick=False, random_state=0, cache=None):
    """The default simulated COLD world: built on first use into the cache, then reused
    (``tinyplaces.sim.simulate`` returns at once when the world there is complete).

    Returns the root folder of a COLD-layout tree (readable by ``load_cold``).
    """
    from tinyplaces.sim import simulate

    settings = (QUICK if quick else FULL)["sim"]
    cache = Path(cache) if cache is not None else cache_dir()
    # simulate() rebuilds the world when its settings differ from the cached one's
    root = cache / f"sim-world-{'quick' if quick else 'full'}-seed{random_state}"
    return Path(simulate(root, random_state=random_state, **settings))


def _read_frame(source, member):
    from PIL import Image

    from tinyplaces.datasets._sources import read_frame_bytes

    with Image.open(io.BytesIO(read_frame_bytes(source, member))) as im:
        im.thumbnail((320, 240))
        return np.asarray(im.convert("L"))


def _samples(index, tiny, labels):
    """Figure 1: per room, the middle frame of each illumination in one lab (the lab that
    has the room under the most illuminations, the first by name on a tie), with its
    tiny image and its lab."""
    labs, conds = np.asarray(index["lab"]), np.asarray(index["condition"])
    out = []
    for room in sorted(set(labels.tolist())):
        here = labels == room
        lab = max(sorted(set(labs[here].tolist())),
                  key=lambda name: len(set(conds[here & (labs == name)].tolist())))
        for cond in sorted(set(conds[here & (labs == lab)].tolist())):
            rows = np.flatnonzero(here & (labs == lab) & (conds == cond))
            i = rows[len(rows) // 2]
            try:
                frame = _read_frame(index["source"][i], index["member"][i])
            except (OSError, ValueError):
                continue
            out.append({"lab": lab, "room": room, "condition": cond, "frame": frame,
                        "tiny": tiny[i]})
    return out[:48]


def check_sources(cold=None, folder=None, out=None):
    """Fail early, with one clear message, on a data or report path that cannot work."""
    if out is not None:
        check_output(out, "--out", folder=True, needs="the report needs")
    if cold is not None and folder is not None:
        raise InputError("give either --cold or --folder, not both.")
    if cold is not None and not Path(cold).expanduser().exists():
        raise InputNotFoundError(f"No COLD data at {cold}: the path does not exist.")
    if folder is not None:
        from tinyplaces.datasets.folders import split_folders

        folder = Path(folder).expanduser()
        if split_folders(folder) is None:
            missing = ("train/" if not (folder / "train").is_dir()
                       else "eval/ (or test/, val/, validation/)")
            raise InputNotFoundError(f"{folder} must hold train/<room>/ and eval/<room>/ "
                                     "image folders (or test/, val/ or validation/ instead "
                                     f"of eval/); its {missing} is missing.")


def dbn_backend(backend, device):
    """The DBN backend ``reproduce`` trains on: ``backend``, or for ``"auto"`` NumPy on
    the CPU and torch for another device (NumPy is as fast as torch's CPU build or faster
    on this project's machines: see ``reproduce``'s ``backend``)."""
    if backend == "auto":
        return "numpy" if device == "cpu" else "torch"
    return backend


def reproduce(*, cold=None, folder=None, out="report", quick=False, random_state=0,
              backend="auto", device="cpu", cache=None, baselines=True, other=None,
              novelty=True, openset=True, recommended=True):
    """The paper's experiments end to end: data -> tiny images -> protocol -> report.

    Progress is reported through :func:`tinyplaces._progress.report`, stage by stage:
    the simulated world (its frames rendered), indexing, decoding the tiny images,
    the alphabet (the DBN's epochs), the cells, the report's files.

    Parameters
    ----------
    cold : path or None
        The real COLD database (folders or tars). None (and no ``folder``): the simulated
        world, built into the cache on first use.
    folder : path or None
        An image folder with ``train/<room>/`` and ``eval/<room>/`` (or ``test/``,
        ``val/``, ``validation/`` instead of ``eval/``: one cell, no illuminations, no time
        order: the HMM filter is not run).
    out : path, default="report"
    quick : bool, default=False
        Fewer DBN epochs and frames (and a smaller simulated world).
    random_state : int, default=0
    backend : {"auto", "numpy", "torch"}, default="auto"
        DBN backend; "auto" takes NumPy on the CPU and torch for another ``device``. (It
        took torch whenever installed until 2026-12-25; on this project's machines
        NumPy has been as fast as torch's CPU build or faster since its backend was
        tuned: the paper's DBN here 0.28-0.32 s an epoch against 0.43-0.78 s, 2 threads.)
    device : str, default="cpu"
        torch device of the DBN (e.g. ``"cuda"``); needs the torch backend.
    other : path or None
        Another data set (anything ``tinyplaces train`` reads), whose frames are the
        camera-fault suite's "frame from another data set" (e.g. the Places365
        photographs for the simulated world, and the other way round); None: that fault
        is not run.
    novelty : bool, default=True
        Calibration, the novelty model's false-novel rate and the camera-fault suite
        (:mod:`tinyplaces.experiments.novelty_study`), in the report's own section.
    openset : bool, default=True
        With ``novelty``, on COLD-like data, the leave-one-room-out protocol
        (:mod:`tinyplaces.experiments.openset`): one more alphabet per room.
    recommended : bool, default=True
        Beside the paper's settings (the protocol's rows), the recommended settings
        (``recognizer.RECOMMENDED``, PlaceRecognizer's defaults: the alphabet, then its
        DBN fine-tuned with the softmax on each cell's training run) and that
        alphabet's softmax alone (:func:`~tinyplaces.experiments.protocol.settings_rows`):
        ``results["settings_rows"]`` and a table of the report.
    baselines : bool, default=True
        Also run the baselines of :mod:`tinyplaces.experiments.baselines` (HOG, GIST,
        PCA + RBF SVM, scikit-learn's RBM, the CNN, ...) on the same tiny images and
        cells: ``results["baselines"]`` and a table of the report.

    Returns
    -------
    results : dict (also written to ``out/results.json``)
    files : dict of the files written
    """
    from tinyplaces.experiments.protocol import cold_cells, folder_cells, run_protocol
    from tinyplaces.experiments.report import render_report
    from tinyplaces.experiments.runs import pick_report_runs

    check_sources(cold, folder, out)
    if other is not None and novelty:   # read (not decoded) now: a wrong one fails here
        _check_other(other)
    mode = QUICK if quick else FULL
    backend = dbn_backend(backend, device)
    if device != "cpu" and backend != "torch":
        raise InputError(f"device {device!r} needs the torch backend; got {backend!r}.")
    t_start = time.perf_counter()
    timings = {}
    if folder is not None:
        from tinyplaces.datasets import concat_indexes, load_image_folder
        from tinyplaces.datasets.folders import split_folders

        folder = Path(folder).expanduser()
        report(f"indexing {folder}")
        tr_dir, ev_dir = split_folders(folder)
        tr_idx, ev_idx = load_image_folder(tr_dir), load_image_folder(ev_dir)
        kind, real, data_path = "folder", True, folder
        report("decoding the tiny images (once: cached)")
        t0 = time.perf_counter()
        tr_tiny, tr_idx = cached_tiny_images(tr_idx, cache)
        ev_tiny, ev_idx = cached_tiny_images(ev_idx, cache)
        timings["tinyfy_s"] = time.perf_counter() - t0
        index = concat_indexes([tr_idx, ev_idx])
        tiny = np.concatenate([tr_tiny, ev_tiny])
        cells = folder_cells(len(tr_idx), len(ev_idx), name=folder.name, held=ev_dir.name)
        temporal = False
    else:
        if cold is None:
            report("the simulated world (built on first use, then cached)")
            t0 = time.perf_counter()
            data_path = simulated_world(quick=quick, random_state=random_state, cache=cache)
            timings["simulate_s"] = time.perf_counter() - t0
            kind, real = "simulated", False
        else:
            data_path, kind, real = Path(cold).expanduser(), "cold", True
        from tinyplaces.datasets import load_cold

        report(f"indexing {data_path}")
        index = load_cold(data_path)
        report("decoding the tiny images (once: cached)")
        t0 = time.perf_counter()
        tiny, index = cached_tiny_images(index, cache)
        timings["tinyfy_s"] = time.perf_counter() - t0
        cells = cold_cells(index)
        temporal = True
    labels = np.asarray(index["category"])
    if not (labels != "").all():
        labels = np.where(labels == "", np.asarray(index["label"]), labels)

    # every setting of the run, passed to the protocol and recorded as such in the results
    settings = {"threshold": DEFAULT_THRESHOLD, "batch_size": PAPER["batch_size"],
                "C": DEFAULT_C["softmax"], "svm_C": DEFAULT_C["svm"],
                "whitening_params": dict(PAPER["whitening_params"]),
                "smoothing": 1.0}
    on_device = {} if device == "cpu" else {"device": device}
    paper_dbn = {**PAPER["dbn_params"], **on_device}
    t0 = time.perf_counter()
    results, artifacts = run_protocol(
        tiny, labels, cells, sequence_ids=np.asarray(index["sequence_id"]),
        temporal=temporal, n_iter=mode["n_iter"], max_dbn_frames=mode["max_dbn_frames"],
        hidden_layer_sizes=mode["hidden_layer_sizes"],
        backend=backend, random_state=random_state, dbn_params=paper_dbn, **settings)
    timings["protocol_s"] = time.perf_counter() - t0
    if recommended:
        from tinyplaces.experiments.protocol import settings_rows

        t0 = time.perf_counter()
        results["settings_rows"], rows_artifacts = settings_rows(
            tiny, labels, cells, {**RECOMMENDED, "n_iter": mode["n_iter"],
                                  "dbn_params": {**RECOMMENDED["dbn_params"], **on_device}},
            sequence_ids=np.asarray(index["sequence_id"]), paper=results,
            C=settings["C"], threshold=settings["threshold"],
            max_dbn_frames=mode["max_dbn_frames"], backend=backend,
            fine_tune_params=mode["fine_tune"], random_state=random_state)
        timings["settings_rows_s"] = time.perf_counter() - t0
    if baselines:
        from tinyplaces.experiments.baselines import run_baselines

        report("the baselines on the same cells")
        t0 = time.perf_counter()
        results["baselines"] = run_baselines(
            tiny, labels, cells, sequence_ids=np.asarray(index["sequence_id"]),
            random_state=random_state, **mode["baselines"])
        timings["baselines_s"] = time.perf_counter() - t0
    results["timings"] = {**timings, **results["timings"]}
    results = {
        "data": {"kind": kind, "real": real, "path": str(data_path),
                 "fingerprint": fingerprint(index, portable=True), "n_frames": int(len(index)),
                 "n_skipped": len(index.skipped),
                 "labs": sorted(set(np.asarray(index["lab"]).tolist())),
                 "conditions": sorted(set(np.asarray(index["condition"]).tolist())),
                 "rooms": sorted(set(labels.tolist()))},
        "config": {"quick": bool(quick), "threshold": settings["threshold"],
                   "n_iter": mode["n_iter"], "max_dbn_frames": mode["max_dbn_frames"],
                   "hidden_layer_sizes": list(mode["hidden_layer_sizes"]),
                   "batch_size": settings["batch_size"], "backend": backend,
                   "device": device,
                   "head_C": settings["C"], "svm_C": settings["svm_C"],
                   "whitening_epsilon": settings["whitening_params"]["epsilon"],
                   "whitening_unit_variance": settings["whitening_params"]["unit_variance"],
                   "hmm_smoothing": settings["smoothing"], "label": "category",
                   "temporal": temporal, "baselines": bool(baselines),
                   "dbn_params": paper_dbn, "recommended": bool(recommended),
                   "fine_tune": mode["fine_tune"]},
        "seeds": {"random_state": int(random_state)},
        "versions": versions(),
        **results,
    }
    novelty_scores = None
    if novelty:
        t0 = time.perf_counter()
        results["novelty"], novelty_scores = _novelty(
            artifacts["recognizer"], tiny, labels, cells, index, other, cache,
            openset=None if not (openset and temporal) else {
                "n_iter": mode["n_iter"], "max_dbn_frames": mode["max_dbn_frames"],
                "hidden_layer_sizes": mode["hidden_layer_sizes"], "backend": backend,
                "batch_size": settings["batch_size"],
                "whitening_params": settings["whitening_params"],
                "dbn_params": paper_dbn},
            C=settings["C"], threshold=settings["threshold"], random_state=random_state)
        results["timings"]["novelty_s"] = time.perf_counter() - t0
    report("Figure 1's sample frames")
    if recommended:
        artifacts["filters_recommended"] = rows_artifacts["filters"]
    artifacts["samples"] = _samples(index, tiny, labels)
    # one test run per lab for the figures on the robot (none without time order)
    artifacts["runs"] = pick_report_runs(results["table1"], artifacts["predictions"], index,
                                         labels, threshold=settings["threshold"])
    results["timings"]["total_s"] = time.perf_counter() - t_start
    files = render_report(results, artifacts, out)
    if novelty:
        from tinyplaces.experiments.novelty_report import render_novelty

        files.update(render_novelty(results["novelty"], novelty_scores, out))
    return results, files


def _check_other(other):
    """The frames of ``other`` indexed, not decoded (a tiny-image store opened), so that
    a path that holds none fails before the protocol, not after it."""
    from tinyplaces.datasets.inputs import load_data
    from tinyplaces.preprocessing.store import open_store

    path = Path(other).expanduser()
    if (path / "provenance.json").is_file():
        open_store(path)
        return
    try:
        load_data(path)
    except InputError as exc:
        raise InputError(f"--other {other}: {exc}") from None


def _novelty(recognizer, tiny, labels, cells, index, other, cache, **kw):
    """:func:`~tinyplaces.experiments.novelty_study.run_novelty` on the protocol's data,
    with the frames of ``other`` (a data set path) as the other-data-set fault."""
    from tinyplaces.experiments.novelty_study import run_novelty
    from tinyplaces.preprocessing.cache import load_tiny

    other_tiny = None
    if other is not None:
        report(f"decoding {other} for the camera-fault suite")
        other_tiny, _, _ = load_tiny(other, cache=cache)
    seen = np.zeros(len(tiny), dtype=bool)
    seen[np.concatenate([c["train"] for c in cells])] = True
    conditions = np.asarray(index["condition"])
    return run_novelty(recognizer, tiny, labels, cells,
                       sequence_ids=np.asarray(index["sequence_id"]),
                       conditions=conditions if (conditions != "").any() else None,
                       seen=seen, other=other_tiny, **kw)

