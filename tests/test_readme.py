"""The README's shell examples, in order, as a user in a fresh clone types them.

The default suite parses every command with the real parser and checks the
order: each path a command reads is made by an earlier command or ships
with the repository (or is the optional real KITTI data beside a checkout),
and no command writes where an earlier one did without ``--force``.
``--full`` runs them all in a temporary directory (the repository's
``tests`` and ``.venv`` linked in, ``../shared`` beside it when present).
"""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from scenarios.cli import build_parser

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
EXTERNAL = "../shared/"
"""Paths under here are data a clone does not have (the README says where it comes from)."""

NOT_RUN = {
    "adathresh golden --update": "rewrites the shipped golden file (the test must not)",
}
"""Commands the ``--full`` run leaves out, and why."""

_PATH_LIKE = re.compile(r"(/|\.(json|toml|png|html|txt)$)")


def readme_commands(text: str) -> list[tuple[int, str]]:
    """Every command of the README's ``sh`` blocks: (line number, command), in order,
    continuation lines joined and comments dropped."""
    out, block, start, pending = [], False, 0, ""
    for number, line in enumerate(text.splitlines(), 1):
        if line.startswith("```"):
            block = line.strip() == "```sh"
            continue
        if not block:
            continue
        code = line.split(" #", 1)[0].rstrip() if not line.lstrip().startswith("#") else ""
        if not code and not pending:
            continue
        if not pending:
            start = number
        pending += code.rstrip("\\").strip() + " "
        if not code.endswith("\\"):
            out.append((start, pending.strip()))
            pending = ""
    return out


def _words(command: str) -> list[str]:
    return shlex.split(command)


def _output(words: list[str]) -> str | None:
    """What a command writes: its ``-o``, or the catalogue ``scenarios --add`` appends to."""
    flags = ("--catalog",) if "--add" in words else ("-o", "--output")
    for flag in flags:
        if flag in words:
            return words[words.index(flag) + 1]
    return None


def _inputs(words: list[str]) -> list[str]:
    """The path-like arguments a command reads (everything path-like but its ``-o``)."""
    out = _output(words)
    return [w for w in words[1:] if _PATH_LIKE.search(w) and not w.startswith("-") and w != out]


def _shipped(path: str) -> bool:
    """Whether the repository holds ``path`` (tracked by git: a local ``out/`` does not count)."""
    listed = subprocess.run(["git", "ls-files", "--", path], cwd=ROOT, capture_output=True,
                            text=True, check=True)  # fmt: skip
    return bool(listed.stdout.strip())


def _made_by(path: str, outputs: list[str]) -> bool:
    return any(path == o or path.startswith(o.rstrip("/") + "/") for o in outputs)


COMMANDS = readme_commands(README.read_text())


def test_the_readme_has_its_examples():
    # the quick start's demo and at least one example of every part
    names = {_words(c)[1] for _, c in COMMANDS if _words(c)[0] == "adathresh"}
    assert {"kitti-demo", "fit", "apply", "eval", "scan", "run", "matrix", "sweep"} <= names
    assert len(COMMANDS) > 30


@pytest.mark.parametrize(("line", "command"), COMMANDS, ids=[f"line{n}" for n, _ in COMMANDS])
def test_every_readme_command_parses(line, command, capsys):
    words = _words(command)
    if words[0] != "adathresh":
        assert words[:3] == [".venv/bin/python", "-m", "pytest"], command
        return
    try:
        build_parser([words[1]]).parse_args(words[1:])
    except SystemExit as exc:
        # an input an earlier command makes is not there yet: the order test covers it
        error = capsys.readouterr().err
        missing = "no such" in error and any(path in error for path in _inputs(words))
        if not missing:
            pytest.fail(
                f"README line {line}: `{command}` does not parse (exit {exc.code}): {error}"
            )


def order_problems(commands: list[tuple[int, str]]) -> list[str]:
    """Reads of paths that no earlier command writes and the repository does not hold, and
    writes where an earlier command wrote (without ``--force`` or ``--resume``)."""
    outputs: list[str] = []
    problems = []
    for line, command in commands:
        words = _words(command)
        for path in _inputs(words):
            if not (path.startswith(EXTERNAL) or _shipped(path) or _made_by(path, outputs)):
                problems.append(f"line {line}: reads {path}, which no earlier command writes")
        out = _output(words)
        if out is None:
            continue
        if out in outputs and not {"--force", "--resume"} & set(words):
            problems.append(f"line {line}: writes {out} again (an earlier command did)")
        outputs.append(out)
    return problems


def test_readme_commands_read_only_what_earlier_ones_wrote_and_never_overwrite():
    problems = order_problems(COMMANDS)
    assert problems == [], "\n".join(problems)


def test_the_order_check_catches_a_command_moved_before_its_input_and_a_second_write():
    text = (
        "```sh\nadathresh fit --det out/a/det -o out/p.json   # a comment\n"
        "adathresh kitti-demo \\\n    -o out/a\nadathresh scan -o out/a\n"
        "adathresh eval --det out/ab/det --gt out/a/label_2\n```\n"
    )
    commands = readme_commands(text)
    assert commands[:2] == [(2, "adathresh fit --det out/a/det -o out/p.json"),
                            (3, "adathresh kitti-demo -o out/a")]  # fmt: skip
    assert order_problems(commands) == [
        "line 2: reads out/a/det, which no earlier command writes",
        "line 5: writes out/a again (an earlier command did)",
        "line 6: reads out/ab/det, which no earlier command writes",
    ]


@pytest.mark.slow
def test_readme_commands_run_in_order_in_a_fresh_directory(tmp_path):
    """Every command, as written, in order (tens of minutes: the calibration, the sweep
    and the search run at the README's sizes)."""
    work = tmp_path / "clone"
    work.mkdir()
    for name in ("tests", ".venv", "pyproject.toml"):
        (work / name).symlink_to(ROOT / name)
    shared = ROOT.parent / "shared"
    if shared.is_dir():
        (tmp_path / "shared").symlink_to(shared)
    bin_dir = str(Path(sys.executable).parent)
    env = {**os.environ, "PATH": bin_dir + os.pathsep + os.environ.get("PATH", "")}
    for line, command in COMMANDS:
        if command in NOT_RUN or (EXTERNAL in command and not shared.is_dir()):
            continue
        done = subprocess.run(command, shell=True, cwd=work, env=env, capture_output=True,
                              text=True)  # fmt: skip
        # a matrix that finds a filter unsafe exits 1: a finding, not a broken command
        allowed = (0, 1) if "matrix" in command else (0,)
        assert done.returncode in allowed, (
            f"README line {line}: `{command}` exited {done.returncode}: {done.stderr[-2000:]}"
        )
