"""tinyplaces reproduce: the paper's Table 1 and Figures 1-4 (plus the HMM filter) in one go."""

import functools
from pathlib import Path
from typing import Annotated

import typer

from tinyplaces._format import pct
from tinyplaces.cli._app import check_device, command, showing_progress
from tinyplaces.exceptions import InputError

_pct = functools.partial(pct, unit="%", missing="n/a")


@command()
def reproduce(
    cold: Annotated[Path | None, typer.Option(
        "--cold", help="The real COLD database (folders or sequence tars).")] = None,
    folder: Annotated[Path | None, typer.Option(
        "--folder", help="Image folders train/<room>/ and eval/<room>/ (or test/, val/; one "
                          "cell).")] = None,
    out: Annotated[Path, typer.Option("--out", "-o", help="Report folder.")] = Path("report"),
    quick: Annotated[bool, typer.Option("--quick", help="Fewer DBN epochs and frames.")] = False,
    seed: Annotated[int, typer.Option("--seed", help="Random seed of everything.")] = 0,
    backend: Annotated[str, typer.Option(
        "--backend", help="DBN backend: auto (numpy on the CPU, torch for --device), "
                     "numpy or torch.")] = "auto",
    device: Annotated[str, typer.Option(
        "--device", help="torch device of the DBN, e.g. cuda (torch backend).")] = "cpu",
    other: Annotated[Path | None, typer.Option(
        "--other", help="Another data set, for the camera-fault suite's 'frame from "
                        "another data set' (e.g. photographs for the simulated world).")
    ] = None,
    openset: Annotated[bool, typer.Option(
        "--openset/--no-openset",
        help="Leave-one-room-out novelty (one more DBN per room).")] = True,
    baselines: Annotated[bool, typer.Option(
        "--baselines/--no-baselines", help="Also run the baselines (HOG, GIST, PCA + RBF "
                                           "SVM, scikit-learn's RBM, the CNN) on the same "
                                           "cells.")] = True,
    recommended: Annotated[bool, typer.Option(
        "--recommended/--no-recommended",
        help="Beside the paper's settings, the recommended settings (their DBN "
             "fine-tuned with the softmax) and that alphabet's softmax alone (one more "
             "alphabet).")] = True,
):
    """Run the paper's experiments; default data: the simulated world (built once, cached)."""
    from tinyplaces.experiments.reproduce import check_sources
    from tinyplaces.experiments.reproduce import reproduce as run

    if backend not in ("auto", "numpy", "torch"):
        raise InputError(f"--backend must be auto, numpy or torch; got {backend!r}.")
    check_device(device, backend)
    check_sources(cold, folder, out)  # a wrong path fails before any progress is shown
    if other is not None and not other.expanduser().exists():
        raise InputError(f"--other {other}: the path does not exist.")
    # on a terminal a bar per stage; in a log one line per stage with its time
    with showing_progress():
        results, files = run(cold=cold, folder=folder, out=out, quick=quick,
                             random_state=seed, backend=backend, device=device,
                             baselines=baselines, other=other, openset=openset,
                             recommended=recommended)
    s, d = results["summary"], results["data"]
    typer.echo(f"data: {d['kind']} ({'real' if d['real'] else 'simulated'}), "
               f"{d['n_frames']} frames, {len(results['table1'])} cells")
    typer.echo(f"softmax {_pct(s['no_threshold'])} | SVM {_pct(s['svm'])} | threshold "
               f"{_pct(s['threshold'])} on {_pct(s['acceptance'])} accepted | HMM "
               f"{_pct(s['temporal'])} | pixels {_pct(s['pixels_softmax'])}")
    rows = results.get("settings_rows")
    if rows:
        r = rows["summary"]
        typer.echo(f"paper's settings {_pct(r['paper']['no_threshold'])} | recommended "
                   f"(fine-tuned) {_pct(r['fine_tuned']['no_threshold'])} | its softmax "
                   f"alone {_pct(r['recommended']['no_threshold'])} | pixels (recommended "
                   f"whitening) {_pct(r['pixels']['no_threshold'])}")
    nv = results.get("novelty")
    if nv:
        worst = min(nv["faults"].items(), key=lambda kv: kv[1]["novel_or_unknown"])
        line = (f"novelty: {_pct(nv['false_novel']['all']['rate'])} of normal test frames "
                f"called novel | faults answered novel or unknown >= "
                f"{_pct(worst[1]['novel_or_unknown'])} ({worst[0]}) | ECE "
                f"{nv['calibration']['pooled']['raw']['pooled_ece']:.3f} raw, "
                f"{nv['calibration']['pooled']['temperature']['pooled_ece']:.3f} "
                "with a temperature")
        if nv["openset"]:
            m = nv["openset"]["mean"]
            line += f" | open-set AUROC {m['auroc']:.3f} (max-softmax " \
                    f"{m['auroc_max_softmax']:.3f})"
        typer.echo(line)
    typer.echo(f"report: {files['report']}")
