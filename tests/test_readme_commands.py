"""Every command in the README's fenced blocks runs as written, up to what a user must supply.

A `python launch.py GRAPH ...` command is run with `--check` added (its graph, node types and
`--set` overrides checked without starting anything; `--only` names checked against the graph);
a `python -m tools.X [SUB] ...` or `python -m nodes.X ...` command with `--help` (the tool and its
subcommand exist). Files the user supplies (videos, calibrations, recordings) are never opened.
`pip install` lines and the test runner itself are skipped. A command of any other form fails:
the test would not know how to check it.
"""
from __future__ import annotations

import contextlib
import io
import re
import runpy
import shlex
import sys
import warnings

import pytest

from tests.conftest import ROOT

README = ROOT / "README.md"
SHELL_FENCES = ("", "sh", "bash", "shell", "console")


def readme_commands(text: str) -> list[str]:
    """The shell commands of the README's fenced blocks (no language, or a shell's), one per entry:
    continuation lines joined, `a && b` split, comments and a trailing `&` dropped."""
    commands = []
    for lang, body in re.findall(r"^```(\w*)\n(.*?)^```", text, re.M | re.S):
        if lang not in SHELL_FENCES:
            continue
        joined = re.sub(r"\\\n\s*", " ", body)
        for line in joined.splitlines():
            words = shlex.split(line, comments=True)
            while words and words[-1] == "&":
                words.pop()
            command = []
            for w in words + ["&&"]:
                if w == "&&":
                    if command:
                        commands.append(shlex.join(command))
                    command = []
                else:
                    command.append(w)
    return commands


def _run(argv: list[str], module: str | None = None, path: str | None = None) -> tuple[int, str]:
    """Run a module or script in this process as `python -m module` / `python path` would; (exit code, output)."""
    out = io.StringIO()
    old = sys.argv
    sys.argv = [path or module] + argv
    code = 0
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(out), warnings.catch_warnings():
            # runpy warns when the module was imported before (by an earlier command's graph check).
            warnings.simplefilter("ignore", RuntimeWarning)
            try:
                if module:
                    runpy.run_module(module, run_name="__main__", alter_sys=True)
                else:
                    runpy.run_path(path, run_name="__main__")
            except SystemExit as e:
                code = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
    finally:
        sys.argv = old
    return code, out.getvalue()


def _option_value(words: list[str], option: str) -> str | None:
    for i, w in enumerate(words):
        if w == option and i + 1 < len(words):
            return words[i + 1]
        if w.startswith(option + "="):
            return w.split("=", 1)[1]
    return None


def check_command(command: str) -> None:
    words = shlex.split(command)
    if words[0] == "pip" or words[:3] == ["python", "-m", "pytest"]:
        return
    if words[:2] == ["python", "launch.py"]:
        args = words[2:]
        code, out = _run(args + ["--check"], path=str(ROOT / "launch.py"))
        assert code == 0, f"README command {command!r}: launch.py --check exit {code}:\n{out}"
        only = _option_value(args, "--only")
        if only:
            from bus.graph import load_graph

            graph = args[0] if args and not args[0].startswith("-") else str(ROOT / "graph.yaml")
            nodes = load_graph(str(ROOT / graph) if not graph.startswith("/") else graph, []).nodes
            unknown = [n for n in only.split(",") if n and n not in nodes]
            assert not unknown, f"README command {command!r}: --only names no node {unknown} of {graph}"
        return
    if words[:2] == ["python", "-m"] and words[2].split(".")[0] in ("tools", "nodes"):
        module, rest = words[2], words[3:]
        # A subcommand: the first word if it is a bare name (not an option, a file or a value).
        sub = [rest[0]] if module.startswith("tools.") and rest and re.fullmatch(r"[a-z]+", rest[0]) else []
        code, out = _run(sub + ["--help"], module=module)
        assert code == 0 and "usage:" in out, f"README command {command!r}: {module} {' '.join(sub)} --help " \
                                              f"exit {code}:\n{out}"
        return
    raise AssertionError(f"README command {command!r} is of no form this test knows how to check")


COMMANDS = readme_commands(README.read_text())


def test_the_readme_has_commands_and_stays_short():
    text = README.read_text()
    assert len(text.splitlines()) < 220, "README.md is a user's guide: under 220 lines"
    assert any(c.startswith("python launch.py") for c in COMMANDS)
    assert any(c.startswith("python -m tools.") for c in COMMANDS)


@pytest.mark.parametrize("command", COMMANDS)
def test_readme_command_runs_as_written(command):
    check_command(command)


def test_the_checker_fails_on_a_wrong_command():
    with pytest.raises(AssertionError, match="--check exit 2"):
        check_command("python launch.py graphs/video.yaml --set triangulate.no_such_param=1")
    with pytest.raises(AssertionError, match="--only names no node"):
        check_command("python launch.py graphs/positions.yaml --only nope --replay run.mcap")
    with pytest.raises(AssertionError, match="--help"):
        check_command("python -m tools.bag nosuchcommand run.mcap")
    with pytest.raises(AssertionError, match="no form"):
        check_command("python other.py")
    assert readme_commands("```\npython a.py \\\n  --x 1  # note\npip install . && python b.py &\n```\n"
                           "```yaml\nnot: a command\n```\n") == ["python a.py --x 1", "pip install .", "python b.py"]
