"""The README's shell commands run as written.

A fenced ```bash block in README.md that follows an HTML comment line ``<!-- test: fast -->`` (blank
lines between them are allowed) is run by this test: as one ``bash -eo pipefail`` script in the
repository root, with a timeout (300 s, or ``<!-- test: fast timeout=600 -->``), and must exit 0.
Unmarked blocks are documentation only (long trainings, robot launches). With no marked block the
execution test is skipped, not failed; a marker that is not followed by a bash block is an error.

Blocks run in the repository root rather than a temporary copy because set-up commands such as
``pip install -e .`` must not point the environment's editable install at a folder that is deleted
afterwards; outputs go where the README says (``runs/`` and ``results/`` are git-ignored).
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
from dataclasses import dataclass
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
README = REPO / "README.md"
DEFAULT_TIMEOUT_S = 300

_MARKER = re.compile(r"^\s*<!--\s*test:\s*fast(?:\s+timeout\s*=\s*(\d+))?\s*-->\s*$")
_FENCE = re.compile(r"^\s*(```+|~~~+)\s*([\w+-]*)\s*$")


@dataclass(frozen=True)
class Block:
    line: int  # 1-based line of the opening fence in the README
    script: str
    timeout_s: int

    @property
    def id(self) -> str:
        first = next(
            (s for s in self.script.splitlines() if s.strip() and not s.lstrip().startswith("#")), ""
        )
        return f"L{self.line}:{first[:40]}"


def fast_blocks(text: str) -> list[Block]:
    """The bash blocks marked ``<!-- test: fast -->`` in Markdown ``text``.

    Raises:
        ValueError: a marker is not followed (after blank lines) by a ```bash fence, or a marked
            fence is never closed.
    """
    lines = text.splitlines()
    blocks: list[Block] = []
    i = 0
    while i < len(lines):
        marker = _MARKER.match(lines[i])
        if not marker:
            i += 1
            continue
        j = i + 1
        while j < len(lines) and not lines[j].strip():
            j += 1
        fence = _FENCE.match(lines[j]) if j < len(lines) else None
        if fence is None or fence.group(2) not in ("bash", "sh", "shell"):
            raise ValueError(
                f"README line {i + 1}: '<!-- test: fast -->' must be followed by a ```bash block"
            )
        close = fence.group(1)
        body: list[str] = []
        k = j + 1
        while k < len(lines) and lines[k].strip() != close:
            body.append(lines[k])
            k += 1
        if k >= len(lines):
            raise ValueError(f"README line {j + 1}: the marked bash block is never closed")
        # A "$ " prompt is not part of the command.
        script = "\n".join(s[2:] if s.startswith("$ ") else s for s in body)
        blocks.append(Block(line=j + 1, script=script, timeout_s=int(marker.group(1) or DEFAULT_TIMEOUT_S)))
        i = k + 1
    return blocks


# ----------------------------------------------------------------------------- the parser


def test_parser_finds_only_marked_bash_blocks():
    text = "\n".join(
        [
            "# Title",
            "```bash",
            "echo unmarked",
            "```",
            "<!-- test: fast -->",
            "",
            "```bash",
            "echo one",
            "$ echo two",
            "```",
            "text",
            "<!--test:fast timeout=42-->",
            "```sh",
            "echo three",
            "```",
            "```python",
            "print('not shell')",
            "```",
        ]
    )
    blocks = fast_blocks(text)
    assert [b.script for b in blocks] == ["echo one\necho two", "echo three"]
    assert [b.timeout_s for b in blocks] == [DEFAULT_TIMEOUT_S, 42]
    assert [b.line for b in blocks] == [7, 13]


def test_parser_rejects_a_marker_without_a_bash_block():
    with pytest.raises(ValueError, match="line 1"):
        fast_blocks("<!-- test: fast -->\n```python\nprint(1)\n```\n")
    with pytest.raises(ValueError, match="followed by"):
        fast_blocks("<!-- test: fast -->\nsome prose\n```bash\necho\n```\n")
    with pytest.raises(ValueError, match="never closed"):
        fast_blocks("<!-- test: fast -->\n```bash\necho unterminated\n")


def test_parser_keeps_longer_fences_and_empty_text():
    assert fast_blocks("") == []
    text = "<!-- test: fast -->\n````bash\necho '```'\n````\n"
    assert [b.script for b in fast_blocks(text)] == ["echo '```'"]


def test_readme_markers_are_well_formed():
    if not README.is_file():
        pytest.skip("no README.md yet")
    fast_blocks(README.read_text(encoding="utf-8"))  # raises on a broken marker


# ------------------------------------------------------------------- running the commands


def _readme_params():
    try:
        blocks = fast_blocks(README.read_text(encoding="utf-8")) if README.is_file() else []
    except ValueError:
        blocks = []  # reported by test_readme_markers_are_well_formed
    if not blocks:
        return [
            pytest.param(
                None,
                id="none",
                marks=pytest.mark.skip(reason="README.md has no '<!-- test: fast -->' bash blocks yet"),
            )
        ]
    return [pytest.param(b, id=b.id) for b in blocks]


def _tail(text: str, n: int = 4000) -> str:
    return text if len(text) <= n else "..." + text[-n:]


def _run(script: str, timeout_s: int) -> tuple[int | None, str, str]:
    """``(exit code or None on timeout, stdout, stderr)``; on timeout the whole process group is killed."""
    env = {**os.environ, "MPLBACKEND": "Agg"}
    proc = subprocess.Popen(
        ["bash", "-eo", "pipefail", "-c", script],
        cwd=REPO,
        env=env,
        text=True,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        start_new_session=True,
    )
    try:
        out, err = proc.communicate(timeout=timeout_s)
        return proc.returncode, out, err
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)  # the block's own process group, children included
        out, err = proc.communicate()
        return None, out, err


def test_runner_reports_failures_and_timeouts():
    assert _run("echo ok", 30)[:2] == (0, "ok\n")
    assert _run("false\necho not reached", 30)[0] != 0  # -e: the first failing command fails the block
    assert _run("false | true", 30)[0] != 0  # pipefail
    code, _, _ = _run("sleep 30 & wait", 1)
    assert code is None


@pytest.mark.slow
@pytest.mark.parametrize("block", _readme_params())
def test_readme_command_runs(block: Block):
    code, out, err = _run(block.script, block.timeout_s)
    what = f"README block at line {block.line}"
    assert code is not None, (
        f"{what} ran past {block.timeout_s} s:\n{block.script}\n"
        f"--- stdout ---\n{_tail(out)}\n--- stderr ---\n{_tail(err)}"
    )
    assert code == 0, (
        f"{what} exited {code}:\n{block.script}\n--- stdout ---\n{_tail(out)}\n--- stderr ---\n{_tail(err)}"
    )
