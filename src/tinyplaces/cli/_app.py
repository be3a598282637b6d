"""The one Typer app; each command lives in its own module and only parses options.

What reaches the user when something goes wrong:

- a user mistake (:class:`tinyplaces.exceptions.InputError`, a parameter outside its
  range, a model that is not fitted): one line ``error: ...`` on stderr, exit status 1;
- a usage error (unknown option, ``--threshold abc``): one line ``error: ...`` naming
  the option and where to read the usage, exit status 2 (Click's code for usage errors);
- a system error on a file (disk full, permission denied, ``> /dev/full``): one line
  naming the file and the reason, exit status 1;
- a closed output pipe (``predict ... | head``): nothing, exit status 141 (128 + SIGPIPE,
  as a Unix tool killed by the signal);
- Ctrl-C: ``interrupted``, exit status 130;
- anything else is a bug: its traceback, and a request to report it, exit status 1.
"""

import contextlib
import errno
import functools
import os
import sys
import time
import traceback
import warnings
from pathlib import Path
from typing import Annotated

import typer
from typer.core import TyperGroup

from tinyplaces.exceptions import InputError

BUG_REPORT = ("This is a bug in tinyplaces, not a mistake of yours: please report it with "
              "the command line and the traceback above.")


# Click's exceptions, from wherever this Typer takes Click (its own copy since 0.22)
_click_errors = sys.modules[typer.BadParameter.__module__]
_NoArgsIsHelp = getattr(_click_errors, "NoArgsIsHelpError", ())


def _one_line(text):
    return " ".join(str(text).split())


class _OneLineErrors(TyperGroup):
    """The app's group: usage errors in one line instead of Click's usage box."""

    def main(self, *args, standalone_mode=True, **kwargs):
        try:
            rv = super().main(*args, standalone_mode=False, **kwargs)
            code = rv if isinstance(rv, int) else 0   # an int: the code of a typer.Exit
        except _NoArgsIsHelp as exc:   # bare `tinyplaces`
            typer.echo(exc.ctx.get_help())
            code = 0
        except _click_errors.UsageError as exc:
            where = f"{exc.ctx.command_path} --help" if exc.ctx is not None else "--help"
            typer.echo(f"error: {_one_line(exc.format_message())} (usage: {where})",
                       err=True)
            code = exc.exit_code
        except _click_errors.ClickException as exc:
            typer.echo(f"error: {_one_line(exc.format_message())}", err=True)
            code = exc.exit_code
        except typer.Abort:
            typer.echo("interrupted", err=True)
            code = 130
        if not standalone_mode:
            return code
        sys.exit(code)


app = typer.Typer(
    name="tinyplaces",
    help="Semantic place recognition from tiny images and Deep Belief Networks.",
    cls=_OneLineErrors,
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _user_errors():
    """Exception types that are the user's mistake, not a bug."""
    from sklearn.exceptions import NotFittedError
    from sklearn.utils._param_validation import InvalidParameterError

    return (InputError, InvalidParameterError, NotFittedError)


def fail(message: str, code: int = 1):
    """Print ``error: message`` on stderr and exit with ``code``."""
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(code)


# The data a command reads, and the COLD runs it keeps (load_cold's selections): shared
# by train and evaluate.
DataArgument = Annotated[Path, typer.Argument(
    help="COLD tree or tar, image folder with one folder per room (its train/ or eval/ "
         "when it has both; test/, val/ instead of eval/ too), CSV manifest, tinyfy "
         "store, ROS bag (.bag, .db3, .mcap, ROS 2 bag folder) or folder of bags.")]
TopicOption = Annotated[str | None, typer.Option(
    "--topic", help="ROS bags: the camera topic (needed when a bag has several).")]
LabelsOption = Annotated[str | None, typer.Option(
    "--labels", help="ROS bags: a CSV of start,end,label intervals (seconds) or a "
                     "std_msgs/String topic of rooms (default: /place when present).")]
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
    """Fail at once, in one line, on a backend or torch device that cannot be used here
    (not after the frames are decoded): ``--backend torch`` and a device other than the
    CPU need PyTorch, and such a device needs the torch backend."""
    if device == "cpu" and backend != "torch":
        return
    if device != "cpu" and backend not in ("torch", "auto"):
        raise InputError(f"--device {device} needs --backend torch.")
    try:
        import torch
    except ImportError:
        what = "--backend torch" if device == "cpu" else f"--device {device}"
        raise InputError(f"{what} needs PyTorch: pip install 'tinyplaces[torch]'."
                         ) from None
    if device == "cpu":
        return
    try:
        dev = torch.device(device)
    except RuntimeError as exc:
        raise InputError(f"--device {device!r} is not a torch device: "
                         f"{' '.join(str(exc).split())}") from None
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise InputError(f"--device {device}: no CUDA device is available on this "
                         "machine.")
    try:   # any other kind (mps, xpu, a CUDA index beyond the cards): one tensor there
        torch.empty(1, device=dev)
    except Exception as exc:  # noqa: BLE001 (torch raises RuntimeError, AssertionError...)
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        first = first[:157] + "..." if len(first) > 160 else first   # torch's run long
        raise InputError(f"--device {device} cannot be used on this machine: {first}"
                         ) from None


def _quiet_stdout():
    """Point stdout at /dev/null, so that the interpreter's final flush of a closed pipe
    or a full disk raises nothing more."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError, AttributeError):   # stdout is no real file (a test runner)
        pass


def _system_error(exc):
    """One line for an OSError: what failed, on which file, and why."""
    if exc.strerror is None:          # raised with a message of its own
        return _one_line(exc)
    where = exc.filename if exc.filename is not None else "the output"
    if exc.filename2 is not None:
        where = f"{exc.filename} -> {exc.filename2}"
    reason = exc.strerror or _one_line(exc)
    return f"{where}: {reason}"


def command(*args, **kwargs):
    """Register a command on :data:`app`, translating what goes wrong as the module
    docstring says."""

    def decorate(func):
        @functools.wraps(func)
        def wrapper(*a, **kw):
            try:
                with warnings.catch_warnings():   # restores showwarning afterwards
                    warnings.showwarning = _warn_one_line
                    result = func(*a, **kw)
                    sys.stdout.flush()   # a full disk or closed pipe shows here, not at exit
                    return result
            except typer.Exit:
                raise
            except _user_errors() as exc:
                fail(_one_line(exc))
            except KeyboardInterrupt:
                typer.echo("interrupted", err=True)
                raise typer.Exit(130) from None
            except OSError as exc:
                if exc.errno == errno.EPIPE:       # `tinyplaces predict ... | head`
                    _quiet_stdout()
                    raise typer.Exit(141) from None
                if exc.errno == errno.ENOSPC and exc.filename is None:
                    _quiet_stdout()                # `> /dev/full`: the output is lost
                    fail("cannot write the output: no space left on device")
                fail(_system_error(exc))
            except Exception:
                traceback.print_exc()
                typer.echo(f"error: {BUG_REPORT}", err=True)
                raise typer.Exit(1) from None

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


class _StageLog:
    """Progress for a log (stderr is not a terminal): one line per stage when it ends,
    ``<stage>: <done>/<total> in <seconds> s``, so that a log shows where the time went."""

    def __init__(self):
        self.stage, self.start, self.done, self.total = None, 0.0, None, None

    def __call__(self, stage, done, total):
        if stage != self.stage:
            self.close()
            self.stage, self.start = stage, time.perf_counter()
        self.done, self.total = done, total
        if total is not None and done is not None and done >= total:
            self.close()

    def close(self):
        if self.stage is None:
            return
        count = "" if self.done is None else (
            f" {self.done}" if self.total is None else f" {self.done}/{self.total}")
        typer.echo(f"{self.stage}:{count} in {time.perf_counter() - self.start:.1f} s",
                   err=True)
        self.stage = None


@contextlib.contextmanager
def showing_progress(enabled=True):
    """Show the library's progress reports (:mod:`tinyplaces._progress`) on stderr while
    the block runs: on a terminal, a bar per stage with its count and time; otherwise one
    line per stage when it ends. ``enabled=False`` shows nothing."""
    from tinyplaces._progress import listening

    if not enabled:
        yield
        return
    if not stderr_is_terminal():
        log = _StageLog()
        try:
            with listening(log):
                yield
        finally:
            log.close()
        return
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    tasks = {}
    with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                  TimeElapsedColumn(), console=Console(stderr=True)) as bar:
        def show(stage, done, total):
            if stage not in tasks:
                for other in tasks.values():      # a new stage: the earlier ones are over
                    bar.stop_task(other)
                tasks[stage] = bar.add_task(stage, total=total)
            bar.update(tasks[stage], completed=done or 0, total=total)

        with listening(show):
            yield
