"""No tracked file points a reader at the project's working notes, which are not in the repository.

The notes (a description of the authors' code, an environment version matrix, a survey of
TorchRL, timing notes, the design and style notes) live outside the checkout, so a user who meets
a citation of one cannot follow it. Code, docs, presets and tests cite what a user can check
instead: the paper, the authors' code (NM512/r2dreamer, by file and function or config key) or a
page of ``docs/``. This test reads every file ``git ls-files`` lists, CHANGELOG.md included, and
names the file and line of each citation it finds.

The patterns use character classes (``[-]``, ``[.]``) so that this file does not match them
itself.
"""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: The note names and the folder they live in, as a user would meet them in a file.
PRIVATE_REFERENCES = re.compile(
    r"r2dreamer[-]reference"
    r"|env[-]matrix"
    r"|DESIGN[.]md"
    r"|STYLE[.]md"
    r"|torchrl[-]ecosystem"
    r"|cpu[-]timing"
    r"|[.][.]/shared"
    r"|shared[/]reference"
)


def find_references(text: str, name: str) -> list[str]:
    """``"<name>:<line>: <the line>"`` for each line of ``text`` that cites a working note."""
    return [
        f"{name}:{number}: {line.strip()}"
        for number, line in enumerate(text.splitlines(), start=1)
        if PRIVATE_REFERENCES.search(line)
    ]


def tracked_text_files() -> dict[str, str]:
    """``{path: text}`` of every file git tracks in the checkout that reads as UTF-8 text."""
    listing = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True).stdout.decode()
    files = {}
    for name in filter(None, listing.split("\0")):
        path = ROOT / name
        if not path.is_file():  # deleted in the work tree, or a submodule
            continue
        data = path.read_bytes()
        if b"\0" in data:
            continue
        try:
            files[name] = data.decode("utf-8")
        except UnicodeDecodeError:
            continue
    return files


def test_the_patterns_find_each_note():
    notes = [
        "r2dreamer" + "-reference.md §5.1",
        "env" + "-matrix.md, failure 4",
        "DESIGN" + ".md",
        "STYLE" + ".md",
        "torchrl" + "-ecosystem.md",
        "torchrl-dreamerv3-cpu" + "-timing.md",
        "see .." + "/shared/notes",
    ]
    text = "\n".join(["clean line"] + notes + ["the paper's Table 5"])
    found = find_references(text, "x.py")
    assert [entry.split(":")[1] for entry in found] == [str(n) for n in range(2, 2 + len(notes))]
    assert found[0] == "x.py:2: " + notes[0]


@pytest.mark.skipif(shutil.which("git") is None or not (ROOT / ".git").exists(), reason="needs a git checkout")
def test_no_tracked_file_cites_a_working_note():
    files = tracked_text_files()
    assert "README.md" in files and "torchrl_r2/__init__.py" in files, sorted(files)[:20]
    found = [entry for name, text in sorted(files.items()) for entry in find_references(text, name)]
    assert not found, "citations of working notes that are not in the repository:\n" + "\n".join(found)
