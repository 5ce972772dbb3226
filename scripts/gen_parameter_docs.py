"""Write the parameter tables of the docs from the declarations in flatrack.core.parameters.

Each table sits between two marker comments in its Markdown file::

    <!-- parameters:estimator begin -->
    | key | default | unit | range | meaning |
    ...
    <!-- parameters:estimator end -->

and everything between them is replaced by ``flatrack.core.parameters.markdown_table(name)``;
the text around the markers is left as it is.

Usage::

    python scripts/gen_parameter_docs.py           # rewrite the tables in docs/
    python scripts/gen_parameter_docs.py --check   # exit 1 if a file differs from what it would write
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

from flatrack.core.parameters import TABLES, markdown_table

ROOT = Path(__file__).resolve().parent.parent

#: Which tables each documentation file holds.
FILES = {
    "docs/sensors.md": ("sensors", "faults", "estimator", "loops", "disturbances"),
    "docs/scenarios.md": ("robot", "controller", "observer", "mpc", "calibration", "simulation", "metrics", "plant",
                          "model"),
    "docs/tuning.md": ("tune",),
    "docs/ros2.md": ("node", "reference"),
}

_BLOCK = re.compile(r"(<!-- parameters:(?P<name>[\w.*-]+) begin -->\n)(?P<body>.*?)(<!-- parameters:(?P=name) end -->)",
                    re.DOTALL)


def render(text: str, names: tuple[str, ...], path: str = "<text>") -> str:
    """``text`` with the body of every marked table replaced; each of ``names`` must be marked exactly once."""
    found = [m.group("name") for m in _BLOCK.finditer(text)]
    for name in names:
        if found.count(name) != 1:
            raise ValueError(f"{path}: the table {name!r} must be marked exactly once "
                             f"(<!-- parameters:{name} begin --> ... end), found {found.count(name)}")
    for name in found:
        if name not in names or name not in TABLES:
            raise ValueError(f"{path}: the marked table {name!r} does not belong in this file")
    return _BLOCK.sub(lambda m: m.group(1) + markdown_table(m.group("name")) + m.group(4), text)


def expected(root: Path = ROOT) -> dict[Path, tuple[str, str]]:
    """For each documentation file: (its text now, the text this script would write)."""
    out = {}
    for rel, names in FILES.items():
        path = root / rel
        text = path.read_text(encoding="utf-8")
        out[path] = (text, render(text, names, rel))
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="only check; exit 1 if a file is stale")
    args = parser.parse_args(argv)
    stale = []
    for path, (now, new) in expected().items():
        if now == new:
            continue
        stale.append(path.relative_to(ROOT))
        if not args.check:
            path.write_text(new, encoding="utf-8")
    if args.check and stale:
        print(f"stale parameter tables in {', '.join(map(str, stale))}: run python scripts/gen_parameter_docs.py",
              file=sys.stderr)
        return 1
    for path in stale:
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
