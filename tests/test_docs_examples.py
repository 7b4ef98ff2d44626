"""The documentation's examples run as written (README.md and docs/**/*.md).

Every ```python block is executed by this interpreter in a fresh temporary
directory that holds the repository's ``scenarios/`` (so the examples' relative
paths work and what they write stays out of the tree). In every ```sh,
```bash or ```console block, each line that starts with ``delaytrack `` (in a
console block: ``$ delaytrack ``) is run through the installed ``delaytrack``
command in such a directory and must exit 0; when a console block shows the
command's output, the output must match it line for line.

A block is left out only when the line before its fence is a marker comment
``<!-- not run: why -->`` (hardware, a network, or a long run).
"""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
FENCE = re.compile(r"^```([A-Za-z]*)\s*$")
NOT_RUN = re.compile(r"^<!--\s*not run\b.*-->\s*$")
SHELLS = {"sh", "bash", "console"}
# Each example must be quick; the slowest documented one takes about 3 s.
TIMEOUT = 120


@dataclass(frozen=True)
class Block:
    page: Path
    line: int  # 1-based line of the opening fence
    lang: str
    text: str
    skipped: bool

    @property
    def id(self) -> str:
        return f"{self.page.relative_to(ROOT)}:{self.line}"


def blocks(page: Path) -> list[Block]:
    """The fenced blocks of a Markdown page, with their skip markers."""
    lines = page.read_text(encoding="utf-8").splitlines()
    out, i = [], 0
    while i < len(lines):
        m = FENCE.match(lines[i])
        if not m:
            i += 1
            continue
        start, lang = i, m.group(1).lower()
        end = start + 1
        while end < len(lines) and lines[end].strip() != "```":
            end += 1
        assert end < len(lines), f"{page}:{start + 1}: unclosed code fence"
        prev = next((ln for ln in reversed(lines[:start]) if ln.strip()), "")
        out.append(Block(page, start + 1, lang, "\n".join(lines[start + 1 : end]) + "\n", bool(NOT_RUN.match(prev.strip()))))
        i = end + 1
    return out


ALL = [b for p in PAGES for b in blocks(p)]
PYTHON = [b for b in ALL if b.lang == "python"]


def commands(block: Block) -> list[tuple[str, list[str]]]:
    """The ``delaytrack`` command lines of a shell block, each with the
    output lines shown after it (console blocks only)."""
    logical: list[str] = []
    for raw in block.text.splitlines():
        if logical and logical[-1].endswith("\\"):
            logical[-1] = logical[-1][:-1] + " " + raw.strip()
        else:
            logical.append(raw)
    found: list[tuple[str, list[str]]] = []
    current: list[str] | None = None
    for line in logical:
        if block.lang == "console":
            if line.startswith("$ "):
                cmd = line[2:].strip()
                current = None
                if cmd.startswith("delaytrack "):
                    current = []
                    found.append((cmd, current))
            elif current is not None:
                current.append(line.rstrip())
        elif line.strip().startswith("delaytrack "):
            found.append((line.strip(), []))
    return found


SHELL = [b for b in ALL if b.lang in SHELLS and commands(b)]


def _delaytrack() -> str:
    """The installed command beside this interpreter (the .venv's)."""
    here = Path(sys.executable).parent / "delaytrack"
    return str(here if here.exists() else ROOT / ".venv" / "bin" / "delaytrack")


@pytest.fixture
def workdir(tmp_path: Path) -> Path:
    (tmp_path / "scenarios").symlink_to(ROOT / "scenarios", target_is_directory=True)
    return tmp_path


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env.setdefault("CYCLONEDDS_URI", (ROOT / "dds" / "loopback.xml").as_uri())
    env["MPLBACKEND"] = "Agg"
    return env


def test_the_pages_have_examples():
    # The parser finds what the pages hold: the README's Python example and
    # its commands, and only the few marked blocks skipped.
    assert any(b.page.name == "README.md" for b in PYTHON)
    assert any(b.page.name == "README.md" for b in SHELL)
    # (Ten: each needs a robot, a network, a node running or a recorded
    # log, or is the paper's 20 s run; the ninth is the Turtlebot3
    # quickstart's node on the robot, the tenth the live view's stream,
    # which holds a port until its run ends; lines that are not delaytrack
    # commands need no marker.)
    skipped = [b.id for b in ALL if b.skipped]
    assert len(skipped) <= 10, skipped


def test_readme_is_short():
    assert len((ROOT / "README.md").read_text(encoding="utf-8").splitlines()) <= 250


def test_readme_links_point_at_files():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    targets = re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", text)
    missing = [t for t in targets if "://" not in t and not (ROOT / t).exists()]
    assert targets and not missing, missing


def test_blocks_not_run_say_why():
    # A block left out of the runs below says why in its marker (hardware,
    # a network, a long run), and the marker is the only way to leave one out.
    for b in ALL:
        if b.skipped:
            marker = b.page.read_text(encoding="utf-8")
            assert re.search(r"<!--\s*not run:\s*\S", marker), b.id


RUN_PYTHON = [b for b in PYTHON if not b.skipped]
RUN_SHELL = [b for b in SHELL if not b.skipped]


@pytest.mark.parametrize("block", RUN_PYTHON, ids=[b.id for b in RUN_PYTHON])
def test_python_example_runs(block: Block, workdir: Path):
    p = subprocess.run([sys.executable, "-c", block.text], cwd=workdir, env=_env(), capture_output=True, text=True, timeout=TIMEOUT)
    assert p.returncode == 0, f"{block.id}\n{p.stdout}\n{p.stderr}"


@pytest.mark.parametrize("block", RUN_SHELL, ids=[b.id for b in RUN_SHELL])
def test_shell_example_runs(block: Block, workdir: Path):
    for cmd, shown in commands(block):
        argv = shlex.split(cmd, comments=True)
        assert argv[-1] != "&", f"{block.id}: a background command; mark the block <!-- not run: ... -->"
        p = subprocess.run([_delaytrack(), *argv[1:]], cwd=workdir, env=_env(), capture_output=True, text=True, timeout=TIMEOUT)
        assert p.returncode == 0, f"{block.id}: {cmd}\n{p.stdout}\n{p.stderr}"
        if shown:
            assert p.stdout.rstrip("\n").splitlines() == shown, f"{block.id}: {cmd}: the output differs from the page"
