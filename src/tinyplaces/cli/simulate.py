"""``tinyplaces simulate OUT``: build a simulated COLD world (:func:`tinyplaces.sim.simulate`)."""

import json
import time
from pathlib import Path
from typing import Annotated

import typer

from tinyplaces._atomic import check_output
from tinyplaces.cli._app import command, showing_progress
from tinyplaces.exceptions import InputError, InputNotFoundError


def _pair(text):
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise InputError(f"--image-size must look like 640x480; got {text!r}.") from None
    return (w, h)


@command("simulate")
def simulate_command(
    out: Annotated[Path, typer.Argument(help="Folder of the world (created).")],
    quick: Annotated[bool, typer.Option(
        "--quick", help="One lab, five rooms, 160x120 (seconds, not minutes).")] = False,
    seed: Annotated[int, typer.Option("--seed", help="Seed of the whole world.")] = 0,
    labs: Annotated[list[str] | None, typer.Option(
        "--lab", help="Lab (repeat): freiburg, ljubljana, saarbruecken.")] = None,
    sequences: Annotated[list[str] | None, typer.Option(
        "--sequence", help="Sequence (repeat), e.g. seq1_night2.")] = None,
    conditions: Annotated[list[str] | None, typer.Option(
        "--condition", help="Keep only cloudy / night / sunny.")] = None,
    image_size: Annotated[str | None, typer.Option(
        "--image-size", help="WIDTHxHEIGHT, e.g. 640x480.")] = None,
    max_frames: Annotated[int | None, typer.Option(
        "--max-frames", help="Truncate each sequence.")] = None,
    n_jobs: Annotated[int, typer.Option("--n-jobs", help="Processes (-1: all CPUs).")] = -1,
    compare_to: Annotated[Path | None, typer.Option(
        "--compare-to", help="Folder of real COLD places.lst files: calibration report.")
    ] = None,
    difficulty: Annotated[bool, typer.Option(
        "--difficulty", help="Also report the softmax difficulty (reads every frame).")
    ] = False,
    report: Annotated[Path | None, typer.Option(
        "--report", help="Write the reports as JSON here.")] = None,
    force: Annotated[bool, typer.Option("--force", help="Rebuild even if complete.")] = False,
    bags: Annotated[list[str] | None, typer.Option(
        "--bag", help="Also write each run as a ROS bag: ros1 (.bag) or ros2 (.mcap); "
                      "repeatable.")] = None,
):
    """Render a simulated COLD world: labelled robot image sequences, three illuminations."""
    from tinyplaces import sim
    from tinyplaces.sim import bags as sim_bags

    for kind in bags or ():
        sim_bags.check_kind(kind)
    # before the world is built: what is read and written after it
    if compare_to is not None and not Path(compare_to).expanduser().is_dir():
        raise InputNotFoundError(f"--compare-to {compare_to}: no such folder (it holds the "
                                 "real COLD places.lst files).")
    if report is not None:
        check_output(report, "--report", folder=False)
    t0 = time.perf_counter()
    with showing_progress():
        root = sim.simulate(out, quick=quick, labs=labs or None, sequences=sequences or None,
                            conditions=conditions or None,
                            image_size=_pair(image_size) if image_size else None,
                            random_state=seed, n_jobs=n_jobs, max_frames=max_frames,
                            reuse=not force)
    seconds = time.perf_counter() - t0
    man = sim.read_manifest(root)
    n = sum(s["frames"] for s in man["summary"])
    typer.echo(f"simulated world {root}: {len(man['summary'])} sequences, {n} frames "
               f"({seconds:.1f} s; simulated data, not the real COLD database)")
    result = {"simulated": True, "root": str(root), "seconds": seconds, "frames": n,
              "settings": man["settings"]}
    for kind in dict.fromkeys(bags or ()):
        written = sim_bags.write_bags(root, kind)
        typer.echo(f"{kind} bags: {len(written)} in {root / f'bags-{kind}'}")
        result[f"bags_{kind}"] = [str(p) for p in written]
    if compare_to is not None:
        rows, text = sim.compare_to_real(root, compare_to)
        typer.echo(text)
        result["calibration"] = rows
    if difficulty:
        rows, text = sim.difficulty(root)
        typer.echo(text)
        result["difficulty"] = rows
    if report is not None:
        Path(report).write_text(json.dumps(result, indent=1))
