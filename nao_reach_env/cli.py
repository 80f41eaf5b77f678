"""What every script shares: the parser's conventions, checks made before any work, progress output.

Every script takes ``--out`` for its outputs and ``--quiet`` to silence itself, shows its defaults
in ``--help``, and exits with status 2 and one line naming the argument when an argument is bad,
before any work is done and before any file is touched (`check_output_path`). `make_parser`'s
parser prints every error as that one line (``prog: error: ...``); the argument types here
(`positive_int`, `non_negative_int`, `positive_float`, `non_negative_float`, `env_id`,
`existing_file`, `existing_dir`) name the argument and the value in it. Results go to stdout
(`echo`, silent under ``--quiet``), everything else to stderr. Long jobs report progress
(`progress`): a live bar on a terminal, a line every ``interval_s`` seconds otherwise.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, NoReturn, TypeVar

__all__ = ["Parser", "DefaultsHelpFormatter", "make_parser", "add_out", "add_quiet", "check_output_path",
           "positive_int", "non_negative_int", "positive_float", "non_negative_float", "env_id", "project_env_ids",
           "existing_file", "existing_dir", "load_dataset_arg", "echo", "progress"]

T = TypeVar("T")
_PACKAGE = __name__.split(".")[0]  # the package whose envs `env_id` takes


class DefaultsHelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Shows each argument's default in ``--help``, except where there is none (``None``) and for on/off flags."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        if action.default is None or (action.nargs == 0 and action.default is False):
            return action.help
        return super()._get_help_string(action)


class Parser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line on stderr (``prog: error: ...``) and exit status 2."""

    def error(self, message: str) -> NoReturn:  # type: ignore[override]
        """Print ``message`` as one line and exit with status 2 (no usage block)."""
        self.exit(2, f"{self.prog}: error: {' '.join(str(message).split())}\n")


def make_parser(description: str, prog: str | None = None) -> Parser:
    """An argument parser that shows every default in ``--help`` and reports a bad argument in one line.

    ``prog``: the name errors start with (a script passes ``Path(__file__).name``, so that its
    ``main(argv)`` called from elsewhere still names itself).
    """
    return Parser(prog=prog, description=description, formatter_class=DefaultsHelpFormatter)


def add_out(parser: argparse.ArgumentParser, default: str | None, help: str, required: bool = False) -> None:
    """``--out PATH``: where the script writes its outputs (``required``: no default)."""
    if required:
        parser.add_argument("--out", type=Path, required=True, help=help)
    else:
        parser.add_argument("--out", type=Path, default=None if default is None else Path(default), help=help)


def add_quiet(parser: argparse.ArgumentParser) -> None:
    """``--quiet``: print nothing but errors."""
    parser.add_argument("--quiet", action="store_true", help="print nothing but errors")


def positive_int(text: str) -> int:
    """An argparse type: an integer of at least 1."""
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value} is not a positive integer")
    return value


def non_negative_int(text: str) -> int:
    """An argparse type: an integer of at least 0 (seeds, offsets)."""
    value = int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"{value} is negative")
    return value


def non_negative_float(text: str) -> float:
    """An argparse type: a finite number of at least 0."""
    value = float(text)
    if not (0.0 <= value < float("inf")):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite non-negative number")
    return value


def positive_float(text: str) -> float:
    """An argparse type: a finite number above 0."""
    value = float(text)
    if not (0.0 < value < float("inf")):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite positive number")
    return value


def project_env_ids() -> list[str]:
    """The env ids this project registers (``import nao_reach_env``), sorted: the ids `env_id` takes."""
    import gymnasium as gym

    return sorted(k for k, spec in gym.registry.items()
                  if isinstance(spec.entry_point, str) and spec.entry_point.split(":")[0].split(".")[0] == _PACKAGE)


def env_id(text: str) -> str:
    """An argparse type: one of this project's registered env ids (`project_env_ids`), optionally as
    ``nao_reach_env:ID``; any other id (another package's env, such as ``CartPole-v1``) is refused."""
    module, _, name = text.rpartition(":")
    valid = project_env_ids()
    if module not in ("", _PACKAGE) or name not in valid:
        raise argparse.ArgumentTypeError(f"{text!r} is not one of this project's env ids ({', '.join(valid)})")
    return text


def existing_file(text: str) -> Path:
    """An argparse type: the path of an existing file."""
    path = Path(text)
    if not path.is_file():
        raise argparse.ArgumentTypeError(f"{text!r} is not an existing file")
    return path


def existing_dir(text: str) -> Path:
    """An argparse type: the path of an existing directory."""
    path = Path(text)
    if not path.is_dir():
        raise argparse.ArgumentTypeError(f"{text!r} is not an existing directory")
    return path


def load_dataset_arg(parser: argparse.ArgumentParser, path: Path | str, arg: str) -> Any:
    """``nao_reach_env.dataset.load_dataset(path)``; exit with status 2 naming ``arg`` if it cannot be read."""
    from .dataset import load_dataset

    try:
        return load_dataset(path)
    except ValueError as err:
        parser.error(f"{arg}={path}: {err}")


def echo(quiet: bool) -> Callable[..., None]:
    """``print`` (to stdout, flushed) unless ``quiet``; a no-op then. Errors go to stderr regardless."""
    if quiet:
        return lambda *args, **kwargs: None
    return lambda *args, **kwargs: print(*args, **{"flush": True, **kwargs})


def check_output_path(parser: argparse.ArgumentParser, path: Path | str | None, arg: str = "--out",
                      directory: bool = False) -> None:
    """Exit with status 2 unless ``path`` (a file, or a directory if ``directory``) can be written.

    Checks by creating and removing a temporary file where the output will go; the directory
    itself is not created, so a rejected run leaves nothing behind.
    """
    if path is None:
        return
    path = Path(path)
    if directory:
        if path.exists() and not path.is_dir():
            parser.error(f"{arg}={path} exists and is not a directory")
        parent = path
    else:
        if path.is_dir():
            parser.error(f"{arg}={path} is a directory; expected a file path")
        parent = path.parent
    # The deepest existing ancestor must be a writable directory.
    probe = parent
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    if not probe.is_dir():
        parser.error(f"{arg}={path}: {probe} is not a directory")
    try:
        fd, tmp = tempfile.mkstemp(dir=probe, prefix=".write-check.")
        os.close(fd)
        os.remove(tmp)
    except OSError as err:
        parser.error(f"{arg}={path} is not writable ({err.strerror})")


def progress(items: Iterable[T], total: int | None = None, desc: str = "", quiet: bool = False,
             interval_s: float = 30.0, final_line: bool = True) -> Iterator[T]:
    """Yield ``items``, reporting progress on stderr: a bar on a terminal, else a line per ``interval_s``.

    Off a terminal a last line reports the total time, unless ``final_line`` is False (for a job
    whose inputs are still checked after the loop, so that an error stays the only line).
    """
    if total is None and hasattr(items, "__len__"):
        total = len(items)  # type: ignore[arg-type]
    if quiet:
        yield from items
        return
    if sys.stderr.isatty():
        from tqdm import tqdm

        yield from tqdm(items, total=total, desc=desc, file=sys.stderr, dynamic_ncols=True)
        return
    start = last = time.perf_counter()
    n = 0
    for item in items:
        yield item
        n += 1
        now = time.perf_counter()
        if now - last >= interval_s or (final_line and total is not None and n == total):
            last = now
            elapsed = now - start
            of = f"/{total}" if total else ""
            eta = f", about {elapsed / n * (total - n):.0f} s left" if total and n < total else ""
            print(f"{desc}: {n}{of} done in {elapsed:.0f} s{eta}", file=sys.stderr, flush=True)
