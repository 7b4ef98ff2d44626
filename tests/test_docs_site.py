"""The documentation site builds with warnings as errors, and renders as a
reader sees it (``make docs`` builds the same site in ``make test``)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_the_site_builds_strict_and_shows_docstring_examples_as_code(tmp_path: Path):
    site = tmp_path / "site"
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}
    build = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(site)],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert build.returncode == 0, build.stderr[-2000:]
    api = (site / "api" / "index.html").read_text(encoding="utf-8")
    # The package docstring's `>>>` lines are a highlighted code block, not
    # a nested quote (numpy style: they sit under an "Examples" heading).
    prompts = api.count("&gt;&gt;&gt;")
    assert prompts >= 3
    in_code = len(re.findall(r'<span class="gp">&gt;&gt;&gt; </span>', api))
    assert in_code == prompts
    assert "<blockquote>\n<blockquote>" not in api
