"""tinyplaces evaluate MODEL DATA: accuracy, thresholded accuracy and acceptance, HMM."""

import json
from pathlib import Path
from typing import Annotated

import typer

from tinyplaces.cli._app import (
    ConditionOption,
    DataArgument,
    LabelsOption,
    LabOption,
    PartOption,
    SequenceOption,
    TopicOption,
    cold_selection,
    command,
    showing_progress,
)


@command()
def evaluate(
    model: Annotated[Path, typer.Argument(help="A model saved by tinyplaces train.")],
    data: DataArgument,
    threshold: Annotated[float | None, typer.Option(
        "--threshold", help="Confidence threshold (default: the model's, 0.55).")] = None,
    lab: LabOption = None,
    part: PartOption = None,
    sequence: SequenceOption = None,
    condition: ConditionOption = None,
    topic: TopicOption = None,
    labels: LabelsOption = None,
    plots: Annotated[Path | None, typer.Option(
        "--plots", help="Write each run's figures here: its path on the floor coloured by "
                        "the predicted room (frames with poses), its room probabilities "
                        "over time.")] = None,
    max_runs: Annotated[int, typer.Option(
        "--max-runs", min=1, help="Draw at most this many runs with --plots.")] = 12,
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON.")] = False,
):
    """Evaluate MODEL on DATA (its eval/ when it has train/ and eval/; test/ or val/ too).

    Select the COLD runs to test on with --lab/--part/--sequence/--condition, so that the
    runs the model was trained on are left out. With --plots DIR, the figures of each
    test run are written to DIR (path_<run>.png, timeline_<run>.png).
    """
    from tinyplaces.tasks import evaluate_model

    with showing_progress(enabled=plots is not None):  # drawing takes seconds a run
        out = evaluate_model(model, data, threshold=threshold, topic=topic, labels=labels,
                             plots=plots, max_runs=max_runs,
                             **cold_selection(lab, part, sequence, condition))
    if as_json:
        typer.echo(json.dumps(out))  # unmeasurable rates are null, never NaN
        return
    for key, value in out.items():
        if isinstance(value, float):
            shown = f"{100 * value:.1f}%"
        elif isinstance(value, list):
            shown = ("; " if key == "plots_notes" else ", ").join(map(str, value)) or "none"
        else:
            shown = f"not measured ({_UNMEASURED.get(key, 'no frame accepted')})" \
                if value is None else value
        typer.echo(f"{key}: {shown}")


# why a rate is None, where it is not that the threshold accepted no frame
_UNMEASURED = {"novel_unknown_rooms": "no frame of a room the model does not know",
               "false_novel": "no frame of a room the model knows"}
