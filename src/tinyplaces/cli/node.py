"""tinyplaces node MODEL --topic T: the live ROS 1 node (:func:`tinyplaces.ros.node.run_node`)."""

import json
from pathlib import Path
from typing import Annotated

import typer

from tinyplaces.cli._app import command
from tinyplaces.exceptions import InputError


@command()
def node(
    model: Annotated[Path, typer.Argument(help="A model saved by tinyplaces train.")],
    topic: Annotated[str, typer.Option("--topic", help="The camera topic, e.g. "
                                       "/camera/image_raw.")],
    compressed: Annotated[bool | None, typer.Option(
        "--compressed/--raw", help="sensor_msgs/CompressedImage or sensor_msgs/Image "
        "(default: compressed when the topic ends in /compressed).")] = None,
    threshold: Annotated[float | None, typer.Option(
        "--threshold", help="Confidence threshold (default: ~threshold, else the "
                            "model's, 0.55).")] = None,
    temporal: Annotated[bool | None, typer.Option(
        "--temporal/--no-temporal", help="HMM filter over the run (default: ~temporal, "
                                         "else on).")] = None,
    max_gap: Annotated[float | None, typer.Option(
        "--max-gap", help="Seconds between stamps that start a new run (default: "
                          "~max_gap, else none).")] = None,
    engine: Annotated[str | None, typer.Option(
        "--engine", help="tinyplaces, or onnxruntime: the model's ONNX graph computes each "
                         "frame, 2.5-3x faster (needs tinyplaces[onnx]; default: ~engine, "
                         "else tinyplaces).")] = None,
    name: Annotated[str, typer.Option("--name", help="The node's name.")] = "tinyplaces",
    stats: Annotated[Path | None, typer.Option(
        "--stats", help="Write frames received, processed, dropped and latencies as "
                        "JSON here on exit.")] = None,
):
    """Recognize the place of every camera frame live: publish ~place and ~posterior."""
    from tinyplaces.recognition.online import ENGINES
    from tinyplaces.ros.node import run_node

    if threshold is not None and not 0 <= threshold <= 1:
        raise InputError(f"--threshold must be in [0, 1]; got {threshold}.")
    if not model.is_file():
        raise InputError(f"No model at {model}: give a file saved by tinyplaces train.")
    if engine is not None and engine not in ENGINES:   # said before ROS is reached
        raise InputError(f"--engine must be {' or '.join(ENGINES)}; got {engine!r}.")
    result = run_node(model, topic, compressed=compressed, threshold=threshold,
                      temporal=temporal, max_gap=max_gap, engine=engine, name=name,
                      stats_path=stats)
    typer.echo(json.dumps(result))
