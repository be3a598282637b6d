"""tinyplaces export MODEL -o model.onnx: the recognizer as an ONNX graph."""

from pathlib import Path
from typing import Annotated

import typer

from tinyplaces.cli._app import command


@command()
def export(
    model: Annotated[Path, typer.Argument(help="A model saved by tinyplaces train.")],
    out: Annotated[Path, typer.Option("--out", "-o", help="The ONNX file to write.")],
):
    """Write MODEL as ONNX: tiny images (n, 768) float32 in [0, 1] -> probabilities."""
    from tinyplaces.export import to_onnx
    from tinyplaces.tasks import load_recognizer

    rec = load_recognizer(model)
    to_onnx(rec, out)
    typer.echo(f"{out}: ONNX model, input 'tiny' (n, 768) float32 in [0, 1], output "
               f"'probabilities' (n, {len(rec.classes_)}) for {', '.join(map(str, rec.classes_))}")
    left = [what for what, attr in (("the novelty model (a frame unlike the training "
                                     "frames gets a room, never 'novel')", "novelty_"),
                                    ("the HMM filter (each frame alone)", "hmm_"))
            if getattr(rec, attr, None) is not None]
    if left:
        typer.echo(f"Not in the graph: {' and '.join(left)}; tinyplaces predict and the node "
                   "have them.")
