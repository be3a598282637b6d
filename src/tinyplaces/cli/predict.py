"""tinyplaces predict MODEL INPUT...: one line a frame, CSV or JSON lines."""

import csv
import json
import sys
from pathlib import Path
from typing import Annotated

import typer

from tinyplaces.cli._app import TopicOption, command
from tinyplaces.exceptions import InputError


@command()
def predict(
    model: Annotated[Path, typer.Argument(help="A model saved by tinyplaces train.")],
    inputs: Annotated[list[Path], typer.Argument(
        help="Image files, image folders, COLD sequence folders or tars, ROS bags.")],
    threshold: Annotated[float | None, typer.Option(
        "--threshold", help="Confidence threshold (default: the model's, 0.55).")] = None,
    temporal: Annotated[bool, typer.Option(
        "--temporal", help="Filter over each input sequence (HMM).")] = False,
    fmt: Annotated[str, typer.Option("--format", help="csv or jsonl.")] = "csv",
    novelty: Annotated[bool, typer.Option(
        "--novelty/--no-novelty",
        help="Answer 'novel' for frames unlike the training frames (a covered or failed "
             "camera, a room of a kind never seen).")] = True,
    topic: TopicOption = None,
    max_gap: Annotated[float | None, typer.Option(
        "--max-gap", help="With --temporal: seconds between the stamps of two frames "
                          "(ROS bags, COLD/IDOL names) that start a new run of the filter, "
                          "as the node's --max-gap (default: none).")] = None,
):
    """Print frame, probabilities, novelty score, decision and accepted for every frame.

    The decision is a room, 'unknown' (the classifier is unsure: top probability below
    the threshold), 'novel' (the frame is unlike every training frame) or 'skipped'.
    """
    from tinyplaces.tasks import predict_frames

    if fmt not in ("csv", "jsonl"):
        raise InputError(f"--format must be csv or jsonl; got {fmt!r}.")
    writer = None
    for row in predict_frames(model, inputs, threshold=threshold, temporal=temporal,
                              novelty=novelty, topic=topic, max_gap=max_gap):
        if fmt == "jsonl":
            typer.echo(json.dumps(row))
            continue
        if writer is None:
            writer = csv.writer(sys.stdout, lineterminator="\n")
            writer.writerow(["frame", *[f"p_{c}" for c in row["probabilities"]], "novelty",
                             "decision", "accepted"])
        writer.writerow([row["frame"], *["" if p is None else f"{p:.4f}"
                                         for p in row["probabilities"].values()],
                         "" if row["novelty"] is None else f"{row['novelty']:.3f}",
                         row["decision"], int(row["accepted"])])
