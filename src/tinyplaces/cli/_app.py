"""The one Typer app; each command lives in its own module and only parses options.

Every command body is wrapped by :func:`command`, which turns a user mistake
(``ValueError``, ``FileNotFoundError``, ``NotFittedError``...) into one line on stderr
and exit status 1, never a traceback.
"""

import functools
import sys
import warnings
from pathlib import Path
from typing import Annotated

import typer

app = typer.Typer(
    name="tinyplaces",
    help="Semantic place recognition from tiny images and Deep Belief Networks.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

USER_ERRORS = (ValueError, FileNotFoundError, NotADirectoryError, IsADirectoryError,
               PermissionError, KeyError)


def fail(message: str, code: int = 1):
    """Print ``error: message`` on stderr and exit with ``code``."""
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(code)


# The data a command reads, and the COLD runs it keeps (load_cold's selections): shared
# by train and evaluate.
DataArgument = Annotated[Path, typer.Argument(
    help="COLD tree or tar, image folder with one folder per room (its train/ or eval/ "
         "when it has both), CSV manifest, or tinyfy store.")]
LabOption = Annotated[list[str] | None, typer.Option(
    "--lab", help="Only this COLD lab (repeatable).")]
PartOption = Annotated[list[str] | None, typer.Option(
    "--part", help="Only this part, A or B (repeatable).")]
SequenceOption = Annotated[list[str] | None, typer.Option(
    "--sequence", help="Only this run, e.g. seq1_night2, or path number 1..4 (repeatable).")]
ConditionOption = Annotated[list[str] | None, typer.Option(
    "--condition", help="cloudy, night, sunny, or one run: night2 (repeatable).")]


def cold_selection(lab, part, sequence, condition):
    """The options above as ``load_cold`` keywords (None: no selection)."""
    return {"labs": lab or None, "parts": part or None,
            "sequences": [int(s) if s.isdigit() else s for s in sequence] if sequence
            else None,
            "conditions": condition or None}


def _warn_one_line(message, category, filename, lineno, file=None, line=None):
    """Warnings on the command line: ``warning: message``, one line, no source path."""
    typer.echo(f"warning: {' '.join(str(message).split())}", err=True)


def check_device(device, backend):
    """Fail at once, in one line, on a torch device that cannot be used here."""
    if device == "cpu":
        return
    if backend not in ("torch", "auto"):
        raise ValueError(f"--device {device} needs --backend torch.")
    try:
        import torch
    except ImportError:
        raise ValueError(f"--device {device} needs PyTorch: pip install "
                         "'tinyplaces[torch]'.") from None
    try:
        dev = torch.device(device)
    except RuntimeError as exc:
        raise ValueError(f"--device {device!r} is not a torch device: "
                         f"{' '.join(str(exc).split())}") from None
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"--device {device}: no CUDA device is available on this "
                         "machine.")


def command(*args, **kwargs):
    """Register a command on :data:`app`, translating user errors into one line."""

    def decorate(func):
        @functools.wraps(func)
        def wrapper(*a, **kw):
            from sklearn.exceptions import NotFittedError

            try:
                with warnings.catch_warnings():   # restores showwarning afterwards
                    warnings.showwarning = _warn_one_line
                    return func(*a, **kw)
            except typer.Exit:
                raise
            except (*USER_ERRORS, NotFittedError) as exc:
                message = exc.args[0] if (isinstance(exc, KeyError) and exc.args) else exc
                fail(str(message))
            except KeyboardInterrupt:
                typer.echo("interrupted", err=True)
                raise typer.Exit(130) from None

        return app.command(*args, **kwargs)(wrapper)

    return decorate


def _version_callback(value: bool):
    if value:
        from tinyplaces import __version__

        typer.echo(f"tinyplaces {__version__}")
        raise typer.Exit()


@app.callback()
def _main(
    version: bool = typer.Option(False, "--version", callback=_version_callback,
                                 is_eager=True, help="Print the version and exit."),
):
    """Semantic place recognition from tiny images and Deep Belief Networks."""


def stderr_is_terminal() -> bool:
    return sys.stderr.isatty()
