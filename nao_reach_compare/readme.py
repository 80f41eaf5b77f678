"""The README's results table, generated from ``comparison.json`` (``scripts/results_table.py``).

The README holds the table between two marker lines, :data:`START_MARKER` and :data:`END_MARKER`;
:func:`replace_block` swaps what lies between them for :func:`readme_table` of a comparison.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Any, Mapping, Optional

from .report import SCHEMA, table_rows

__all__ = ["START_MARKER", "END_MARKER", "DEFAULT_JSON", "DEFAULT_README", "readme_table", "replace_block",
           "main"]

START_MARKER = "<!-- results-table:start -->"
END_MARKER = "<!-- results-table:end -->"
DEFAULT_JSON = "results/comparison/comparison.json"
DEFAULT_README = "README.md"


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def machine_description(run: Mapping[str, Any]) -> Optional[str]:
    """The machine a comparison ran on, from its JSON's ``run.machine`` (None when not recorded)."""
    m = run.get("machine") or {}
    parts = []
    if m.get("cpu_model"):
        parts.append(str(m["cpu_model"]))
    if m.get("cpus"):
        parts.append(f"{m['cpus']} CPUs")
    if m.get("cluster_cpus"):
        parts.append(f"a Ray cluster of {m['cluster_cpus']} CPUs")
    if m.get("python"):
        parts.append(f"Python {m['python']}")
    if m.get("platform"):
        parts.append(str(m["platform"]))
    return ", ".join(parts) or None


def readme_table(comparison: Mapping[str, Any]) -> str:
    """A Markdown table of every policy of ``comparison`` (the content of ``comparison.json``), the
    columns of ``comparison.md`` (:func:`.report.table_rows`: rates with 95 % Wilson intervals,
    means with bootstrap intervals, decision times, training cost); then a line giving the
    scenarios, the command, the machine and the wall time. ValueError naming the field when
    ``comparison`` lacks one."""
    for key in ("env_id", "episodes", "policies"):
        if key not in comparison:
            raise ValueError(f"the comparison lacks the field {key!r}")
    if comparison.get("schema") not in (None, SCHEMA):
        raise ValueError(f"schema={comparison.get('schema')!r} is not {SCHEMA!r}")
    policies = comparison["policies"]
    if not isinstance(policies, dict) or not policies:
        raise ValueError("policies: the comparison has no policies")
    try:
        header, rows = table_rows(comparison)
    except (KeyError, TypeError, ValueError) as err:
        raise ValueError(f"policies: a policy lacks the field {err} or has a malformed one") from None
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(_cell(c) for c in row) + " |" for row in rows]
    run = comparison.get("run") or {}
    seeds = comparison.get("seeds") or []
    about = [f"{comparison['episodes']} scenarios of {comparison['env_id']}"
             + (f" (seeds {seeds[0]}-{seeds[-1]})" if seeds else "")]
    if run.get("command"):
        about.append(f"`{run['command']}`")
    machine = machine_description(run)
    if machine:
        about.append(f"on {machine}")
    wall = run.get("wall_time_s")
    if isinstance(wall, (int, float)) and math.isfinite(wall):
        workers = run.get("workers")
        about.append(f"{wall:.0f} s of episodes ({run.get('backend', '?')} backend"
                     + (f", {workers} worker{'s' if workers != 1 else ''})" if workers else ")"))
    lines += ["", "In brackets: 95 % intervals (Wilson for rates, bootstrap for means). "
              + "; ".join(about) + "."]
    return "\n".join(lines) + "\n"


def replace_block(text: str, block: str) -> str:
    """``text`` with the lines between the marker lines replaced by ``block``; ValueError when the
    markers are missing, repeated or out of order."""
    lines = text.splitlines(keepends=True)
    starts = [i for i, ln in enumerate(lines) if ln.strip() == START_MARKER]
    ends = [i for i, ln in enumerate(lines) if ln.strip() == END_MARKER]
    if len(starts) != 1 or len(ends) != 1:
        raise ValueError(f"need exactly one line {START_MARKER!r} and one line {END_MARKER!r}; found "
                         f"{len(starts)} and {len(ends)}")
    (start,), (end,) = starts, ends
    if end < start:
        raise ValueError(f"{END_MARKER!r} (line {end + 1}) comes before {START_MARKER!r} (line {start + 1})")
    body = block if block.endswith("\n") else block + "\n"
    return "".join(lines[:start + 1]) + body + "".join(lines[end:])


def main(argv: Optional[list[str]] = None) -> int:
    """``scripts/results_table.py``: 0 when the README's block is rewritten, 2 (one line) on a bad input."""
    from nao_reach_env.cli import add_out, add_quiet, make_parser
    from nao_reach_env.fileio import atomic_write_text

    parser = make_parser(f"Rewrite the README's block between the lines {START_MARKER} and {END_MARKER} "
                         "with the table of the comparison's JSON.")
    parser.prog = "results_table.py"
    parser.add_argument("--json", type=Path, default=Path(DEFAULT_JSON),
                        help="the comparison's JSON (scripts/compare.py writes it as DIR/comparison.json)")
    add_out(parser, DEFAULT_README, "the README to rewrite in place")
    add_quiet(parser)
    args = parser.parse_args(argv)

    def fail(message: str) -> int:
        print(f"{parser.prog}: error: {message}", file=sys.stderr)
        return 2

    try:
        comparison = json.loads(args.json.read_text())
    except FileNotFoundError:
        return fail(f"--json={str(args.json)!r} does not exist (run scripts/compare.py first)")
    except (OSError, UnicodeDecodeError) as err:
        return fail(f"--json={str(args.json)!r} cannot be read: {err}")
    except json.JSONDecodeError as err:
        return fail(f"--json={str(args.json)!r} is not valid JSON: {err}")
    if not isinstance(comparison, dict):
        return fail(f"--json={str(args.json)!r} holds a {type(comparison).__name__}, not an object")
    try:
        block = readme_table(comparison)
    except ValueError as err:
        return fail(f"--json={str(args.json)!r}: {err}")
    try:
        text = args.out.read_text()
    except OSError as err:
        return fail(f"--out={str(args.out)!r} cannot be read: {err.strerror}")
    try:
        new = replace_block(text, block)
    except ValueError as err:
        return fail(f"--out={str(args.out)!r}: {err}")
    if new != text:
        atomic_write_text(args.out, new)
    if not args.quiet:
        print(f"{'rewrote' if new != text else 'unchanged:'} the results table in {args.out} "
              f"({len(comparison['policies'])} policies)")
    return 0
