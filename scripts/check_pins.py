"""Check that the running environment holds exactly the versions of a constraints file.

Every package that the file pins and the environment has must be at the pinned version (a
pinned package that is not installed is fine: the file also pins the docs environment's and
other platforms' packages). ``.ci/run`` calls it after the install, so that a green CI means
that the suite ran on the pins that ``scripts/setup.sh`` gives a user.

Usage: ``python scripts/check_pins.py [constraints.txt]``; exits 1 naming each mismatch.
"""

from __future__ import annotations

import re
import sys
from importlib import metadata
from pathlib import Path


def canonical(name: str) -> str:
    """A distribution name as pip compares it (PEP 503)."""
    return re.sub(r"[-_.]+", "-", name).lower()


def pins(path: Path) -> dict[str, str]:
    """``{name: version}`` of the ``name==version`` lines of a constraints file."""
    found = {}
    for line in path.read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            name, sep, version = line.partition("==")
            if not sep:
                raise SystemExit(f"{path}: {line!r} is not a 'name==version' pin")
            found[canonical(name)] = version.strip()
    return found


def main(argv: list[str]) -> int:
    path = Path(argv[0] if argv else "constraints.txt")
    installed = {canonical(d.metadata["Name"]): d.version for d in metadata.distributions()}
    wrong = [
        f"{name}: installed {installed[name]}, pinned {version}"
        for name, version in sorted(pins(path).items())
        # A local label (+cpu) is a build of the pinned version.
        if name in installed and installed[name].split("+", 1)[0] != version
    ]
    for line in wrong:
        print(f"check_pins: {line}", file=sys.stderr)
    print(f"check_pins: {len(wrong)} of the installed packages differ from {path}")
    return 1 if wrong else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
