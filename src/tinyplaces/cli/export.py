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
    """Write MODEL as ONNX: tiny images (n, 768) float32 in [0, 1] -> probabilities, and
    the novelty score and decision."""
    from tinyplaces.export import to_onnx
    from tinyplaces.tasks import load_recognizer

    rec = load_recognizer(model)
    onnx_model = to_onnx(rec, out)
    outputs = [o.name for o in onnx_model.graph.output]
    typer.echo(f"{out}: ONNX model, input 'tiny' (n, 768) float32 in [0, 1], output "
               f"'probabilities' (n, {len(rec.classes_)}) for {', '.join(map(str, rec.classes_))}")
    if "novel" in outputs:
        typer.echo(f"and outputs 'novelty' (n,) float64, the novelty score, and 'novel' (n,) "
                   f"bool, score > {rec.novelty_threshold_:.4g} (metadata novelty_threshold)")
    if getattr(rec, "hmm_", None) is not None:
        typer.echo("The HMM filter of the image sequence holds a state from frame to frame, "
                   "which a graph does not: it travels in the metadata 'hmm' (JSON), for "
                   "the few lines of its forward step in the README.")
