"""tinyplaces train DATA -o MODEL: fit a PlaceRecognizer and save it (no pickle)."""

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
    check_device,
    cold_selection,
    command,
)
from tinyplaces.exceptions import InputError


@command()
def train(
    data: DataArgument,
    output: Annotated[Path, typer.Option("--output", "-o", help="Where to save the model.")],
    lab: LabOption = None,
    part: PartOption = None,
    sequence: SequenceOption = None,
    condition: ConditionOption = None,
    topic: TopicOption = None,
    labels: LabelsOption = None,
    features: Annotated[str, typer.Option(
        "--features", help="dbn (the paper's), pixels (whitened pixels), or cnn (a small "
                           "convolutional network; needs PyTorch).")] = "dbn",
    head: Annotated[str, typer.Option("--head", help="softmax or svm.")] = "softmax",
    hidden: Annotated[str, typer.Option(
        "--hidden", help="DBN layer sizes (the paper's: 256,128).")] = "512,128",
    n_iter: Annotated[int, typer.Option("--n-iter", help="DBN epochs per layer.")] = 100,
    c: Annotated[float | None, typer.Option(
        "--C", help="Inverse L2 penalty of the classifier (default: 0.01 for softmax, "
                    "0.001 for svm).")] = None,
    epochs: Annotated[int | None, typer.Option(
        "--epochs", help="Most training epochs of the CNN (default 30).")] = None,
    max_frames: Annotated[int | None, typer.Option(
        "--max-frames", help="Use at most this many frames (evenly spaced).")] = None,
    backend: Annotated[str, typer.Option("--backend", help="numpy or torch.")] = "numpy",
    device: Annotated[str, typer.Option(
        "--device", help="torch device of the DBN (needs --backend torch) or of the CNN, "
                         "e.g. cuda.")
    ] = "cpu",
    calibration: Annotated[str, typer.Option(
        "--calibration", help="none or temperature (one temperature fitted on blocks of "
                              "the training runs held out from the classifier).")] = "none",
    fine_tune: Annotated[bool | None, typer.Option(
        "--fine-tune/--no-fine-tune", help="Fine-tune the DBN and the softmax together "
        "by back-propagation, stopping early on blocks of the training runs held out of "
        "training (features dbn, head softmax). Default: where it applies, from 1,000 "
        "training frames.", show_default=False)] = None,
    augment: Annotated[str, typer.Option(
        "--augment", help="flip: the whitening, the DBN and the classifier learn from "
                          "each frame and its mirror image (the default); none: the "
                          "frames as they are (the paper's).")] = "flip",
    seed: Annotated[int, typer.Option("--seed", help="Random seed.")] = 0,
):
    """Train a place recognizer on DATA and save it to MODEL."""
    from tinyplaces.tasks import train_model

    if calibration not in ("none", "temperature"):
        raise InputError(f"--calibration must be none or temperature; got {calibration!r}.")
    if augment not in ("flip", "none"):
        raise InputError(f"--augment must be flip or none; got {augment!r}.")
    if backend not in ("numpy", "torch"):
        raise InputError(f"--backend must be numpy or torch; got {backend!r}.")
    if features not in ("dbn", "pixels", "cnn"):
        raise InputError(f"--features must be dbn, pixels or cnn; got {features!r}.")
    if features == "cnn" and head != "softmax":
        raise InputError("--features cnn needs --head softmax (the network ends in its own "
                         "softmax).")
    if epochs is not None and (features != "cnn" or epochs < 1):
        raise InputError(f"--epochs sets the CNN's epochs: it needs --features cnn and a "
                         f"positive number; got --epochs {epochs} with --features {features}.")
    if fine_tune and (features != "dbn" or head != "softmax"):
        raise InputError(f"--fine-tune needs --features dbn and --head softmax; got "
                         f"--features {features} --head {head}.")
    # the CNN's own check (the recognizer's) says that the CNN needs PyTorch
    check_device(device, "torch" if features == "cnn" and device != "cpu" else backend)
    if max_frames is not None and max_frames < 2:
        raise InputError(f"--max-frames must be at least 2; got {max_frames}.")
    try:
        sizes = tuple(int(h) for h in hidden.split(","))
    except ValueError:
        raise InputError(f"--hidden must be comma-separated integers like 256,128; got "
                         f"{hidden!r}.") from None
    info = train_model(data, output, **cold_selection(lab, part, sequence, condition),
                       features=features, head=head, hidden_layer_sizes=sizes,
                       cnn_params=None if epochs is None else {"n_epochs": epochs},
                       n_iter=n_iter, C=c, max_frames=max_frames, backend=backend,
                       device=device, calibration=calibration,
                       fine_tune="auto" if fine_tune is None else fine_tune,
                       augment=augment, random_state=seed,
                       topic=topic, labels=labels)
    how = ("" if features != "dbn" or head != "softmax" else
           ", DBN and softmax fine-tuned" if info["fine_tuned"] else
           ", softmax alone (no fine-tuning)")
    typer.echo(f"saved {info['model']}: {info['n_frames']} frames{how}, rooms "
               f"{', '.join(map(str, info['rooms']))}, training accuracy "
               f"{100 * info['train_accuracy']:.1f}% ({info['seconds']:.1f} s)")
