"""Runnable documentation: every shell block marked `<!-- runnable -->` in docs/*.md and
README.md runs, so the docs cannot silently go stale (docs/contributing.md, "Runnable
examples").

The blocks of one page run in page order in one temporary folder (a block may use what an
earlier block of its page made), with `bash -euo pipefail` and this interpreter's bin folder
first on PATH, so `sapi-sumo` and `python` are the project's. `<!-- runnable: skip REASON -->`
marks a block that needs a cluster, a GPU or the full AV2 data: it is reported as skipped with
that reason.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
PAGES = sorted((REPO / "docs").glob("*.md")) + [REPO / "README.md"]
MARKER = re.compile(r"^<!--\s*runnable(?::\s*skip\s+(?P<reason>.*?))?\s*-->\s*$")
FENCE = re.compile(r"^```(?P<lang>\w*)\s*$")
TIMEOUT_S = 600  # one block, on a loaded machine


@dataclass(frozen=True)
class Block:
    page: Path
    line: int  # 1-based line of the opening fence
    code: str
    skip: str | None  # the reason, for `runnable: skip`

    @property
    def name(self) -> str:
        return f"{self.page.relative_to(REPO)}:{self.line}"


def runnable_blocks(path: Path) -> list[Block]:
    """The marked blocks of one Markdown file. Markers inside another fenced block (an
    example of the marker itself) are text; a marker not followed by a bash fence is an
    error, so that a mistyped marker cannot silently drop a block."""
    lines = path.read_text().splitlines()
    blocks, fence = [], ""  # the backtick run of the fenced block we are in, if any
    for i, text in enumerate(lines):
        ticks = re.match(r"^(`{3,})", text)
        if fence:
            if ticks and text.strip() == ticks[1] and len(ticks[1]) >= len(fence):
                fence = ""
            continue
        if ticks:
            fence = ticks[1]
            continue
        marker = MARKER.match(text)
        if not marker:
            continue
        opening = FENCE.match(lines[i + 1]) if i + 1 < len(lines) else None
        if not opening or opening["lang"] not in ("bash", "sh"):
            raise ValueError(f"{path}:{i + 1}: a runnable marker must precede a ```bash fence")
        end = next(j for j in range(i + 2, len(lines)) if lines[j].startswith("```"))
        blocks.append(Block(path, i + 2, "\n".join(lines[i + 2 : end]) + "\n", marker["reason"]))
    return blocks


BLOCKS = [block for page in PAGES for block in runnable_blocks(page)]


def test_the_markers_are_found(tmp_path):
    page = tmp_path / "page.md"
    page.write_text(
        "text\n<!-- runnable -->\n```bash\necho one\n```\n\n```bash\necho not marked\n```\n"
        "<!-- runnable: skip needs a GPU -->\n```bash\nnvidia-smi\n```\n"
        "````markdown\n<!-- runnable -->\n```bash\necho an example of the marker\n```\n````\n"
    )
    found = runnable_blocks(page)
    assert [(b.line, b.code, b.skip) for b in found] == [
        (3, "echo one\n", None),
        (11, "nvidia-smi\n", "needs a GPU"),
    ]
    page.write_text("<!-- runnable -->\n```toml\nx = 1\n```\n")
    with pytest.raises(ValueError, match="must precede"):
        runnable_blocks(page)
    assert len([b for b in BLOCKS if b.skip is None]) >= 5  # the docs do hold runnable blocks


@pytest.fixture(scope="module")
def page_folders(tmp_path_factory):
    """One working folder per page, shared by that page's blocks."""
    folders: dict[Path, Path] = {}

    def folder(page: Path) -> Path:
        if page not in folders:
            folders[page] = tmp_path_factory.mktemp(page.stem)
        return folders[page]

    return folder


@pytest.mark.parametrize("block", BLOCKS, ids=[b.name for b in BLOCKS])
def test_runnable_block(block, page_folders):
    if block.skip:
        pytest.skip(block.skip)
    env = dict(os.environ)
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    proc = subprocess.run(
        ["bash", "-euo", "pipefail", "-c", block.code],
        cwd=page_folders(block.page),
        env=env,
        capture_output=True,
        text=True,
        timeout=TIMEOUT_S,
    )
    tail = "\n".join((proc.stdout + proc.stderr).splitlines()[-25:])
    assert proc.returncode == 0, f"{block.name} failed (exit {proc.returncode}):\n{tail}"
