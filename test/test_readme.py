"""Every shell block of the README runs as written, or the README says why it is not run here.

A fenced ``bash`` block is preceded (on the nearest non-blank line) by one marker:

* ``<!-- shell: no-ros -->``: needs no ROS 2 install, only ``make setup``; this test runs it, with
  ``.venv/bin`` first on ``PATH``, from a scratch folder that links to the checkout's files (what it writes
  to ``out/`` stays there), and it must exit 0;
* ``<!-- shell: ros -->``: needs a ROS 2 install (sourced, ``colcon``, ``ros2``, a robot): not run here;
* ``<!-- shell: long -->``: needs no ROS 2 but takes minutes or is the test suite itself: not run here.
"""

import os
import re
import signal
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
SHELL_LANGUAGES = ("bash", "sh", "shell")
MARKER = re.compile(r"^<!--\s*shell:\s*(no-ros|ros|long)\s*-->$")
FENCE = re.compile(r"^```(\w*)\s*$")
#: Top-level entries of the checkout a scratch folder does not link to: what commands write.
WRITTEN = {"out", "build", "install", "log"}


@dataclass(frozen=True)
class ShellBlock:
    """A fenced shell block: the number of its first line in the file, its marker (None: unmarked), its text."""

    line: int
    kind: str | None
    text: str


def shell_blocks(markdown: str) -> list:
    """The fenced shell blocks of a Markdown text, each with the marker on the nearest non-blank line before it."""
    blocks, lines, k = [], markdown.splitlines(), 0
    while k < len(lines):
        opening = FENCE.match(lines[k])
        if not opening:
            k += 1
            continue
        end = next((j for j in range(k + 1, len(lines)) if lines[j].strip() == "```"), len(lines))
        if opening.group(1) in SHELL_LANGUAGES:
            before = next((lines[j].strip() for j in range(k - 1, -1, -1) if lines[j].strip()), "")
            marker = MARKER.match(before)
            blocks.append(ShellBlock(k + 2, marker.group(1) if marker else None, "\n".join(lines[k + 1:end])))
        k = end + 1
    return blocks


def test_shell_blocks_are_found_with_their_markers():
    text = ("# t\n<!-- shell: no-ros -->\n```bash\necho one\n```\n\n```python\nx = 1\n```\n"
            "<!-- shell: ros -->\n\n```bash\nros2 run a b\n# two\n```\n```sh\nunmarked\n```\n")
    assert shell_blocks(text) == [ShellBlock(4, "no-ros", "echo one"), ShellBlock(13, "ros", "ros2 run a b\n# two"),
                                  ShellBlock(17, None, "unmarked")]


BLOCKS = shell_blocks(README.read_text(encoding="utf-8"))


def test_every_shell_block_of_the_readme_says_whether_it_needs_ros():
    assert [block.line for block in BLOCKS if block.kind is None] == []


def scratch_checkout(folder: Path) -> Path:
    """A folder that links to every top-level entry of the checkout but what commands write."""
    for entry in ROOT.iterdir():
        if entry.name not in WRITTEN:
            (folder / entry.name).symlink_to(entry)
    return folder


@pytest.mark.parametrize("block", [b for b in BLOCKS if b.kind == "no-ros"], ids=lambda b: f"README.md:{b.line}")
def test_readme_shell_block_that_needs_no_ros_runs_as_written(block, tmp_path):
    environment = {**os.environ, "PATH": os.pathsep.join([str(Path(sys.executable).parent), os.environ["PATH"]])}
    # A session of its own, so that what the block starts in the background (a node) is stopped with it.
    shell = subprocess.Popen(["bash", "-e", "-o", "pipefail", "-c", block.text], cwd=scratch_checkout(tmp_path),
                             env=environment, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        stdout, stderr = shell.communicate(timeout=600)
    finally:
        try:
            os.killpg(shell.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        shell.wait()
    assert shell.returncode == 0, f"README.md:{block.line}\n{block.text}\n--- stdout\n{stdout}\n--- stderr\n{stderr}"
