"""tinyplaces evaluate MODEL DATA: accuracy, thresholded accuracy and acceptance, HMM."""

import json
from pathlib import Path
from typing import Annotated

import typer

from tinyplaces.cli._app import command


@command()
def evaluate(
    model: Annotated[Path, typer.Argument(help="A model saved by tinyplaces train.")],
    data: Annotated[Path, typer.Argument(help="Labelled COLD tree/tar or image folder.")],
    threshold: Annotated[float | None, typer.Option(
        "--threshold", help="Confidence threshold (default: the model's, 0.55).")] = None,
    lab: Annotated[list[str] | None, typer.Option(
        "--lab", help="Only this COLD lab (repeatable).")] = None,
    part: Annotated[list[str] | None, typer.Option(
        "--part", help="Only this part, A or B (repeatable).")] = None,
    sequence: Annotated[list[str] | None, typer.Option(
        "--sequence", help="Only this run, e.g. seq1_night2 (repeatable).")] = None,
    condition: Annotated[list[str] | None, typer.Option(
        "--condition", help="cloudy, night, sunny (or one run: night2).")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON.")] = False,
):
    """Evaluate MODEL on DATA (its eval/ when it has train/ and eval/).

    Select the COLD runs to test on with --lab/--part/--sequence/--condition, so that the
    runs the model was trained on are left out.
    """
    from tinyplaces.experiments.run import evaluate_model

    seqs = [int(s) if s.isdigit() else s for s in sequence] if sequence else None
    out = evaluate_model(model, data, threshold=threshold, labs=lab or None,
                         parts=part or None, sequences=seqs, conditions=condition or None)
    if as_json:
        typer.echo(json.dumps(out))  # unmeasurable rates are null, never NaN
        return
    for key, value in out.items():
        if isinstance(value, float):
            shown = f"{100 * value:.1f}%"
        elif isinstance(value, list):
            shown = ", ".join(map(str, value)) or "none"
        else:
            shown = "not measured (no frame accepted)" if value is None else value
        typer.echo(f"{key}: {shown}")
