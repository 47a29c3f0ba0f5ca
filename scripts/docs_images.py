"""Draw every image in docs/images from the shipped files, so that the docs cannot go stale.

    python scripts/docs_images.py           # (re)write every image
    python scripts/docs_images.py --check   # write nothing; exit 1 listing every stale image

Each image is the SVG that `locoman graph TASK -o IMAGE.svg` draws, made here by the same
library call (`locoman.fsm.render.render`). The SVG is deterministic text, so a test
(tests/docs/test_docs_images.py) compares it with the committed file. No PNG: GitHub shows SVG
in Markdown, and a PNG would need a rasteriser whose output depends on its version and fonts.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from locoman.fsm.render import render
from locoman.spec.check import load_task

ROOT = Path(__file__).resolve().parent.parent
IMAGES_DIR = ROOT / "docs" / "images"

#: Image in docs/images -> the shipped task file it draws (relative to the repository root).
IMAGES: dict[str, str] = {
    "door_opening_fsm.svg": "tasks/door_opening.yaml",
    "load_carrying_fsm.svg": "tasks/load_carrying.yaml",
}

REGENERATE = "python scripts/docs_images.py"


def draw(name: str) -> str:
    """The text that image `name` (a key of `IMAGES`) should hold."""
    spec = load_task(ROOT / IMAGES[name])
    return render(spec.stage_graph(), "svg")


def stale_images() -> list[str]:
    """One line for each image in docs/images that is missing, differs from what `draw` makes,
    or is not made by this script at all (an orphan)."""
    problems = []
    for name in IMAGES:
        path = IMAGES_DIR / name
        if not path.is_file():
            problems.append(f"docs/images/{name}: missing (drawn from {IMAGES[name]})")
        elif path.read_text(encoding="utf-8") != draw(name):
            problems.append(f"docs/images/{name}: stale, {IMAGES[name]} draws a different picture")
    for path in sorted(IMAGES_DIR.iterdir()) if IMAGES_DIR.is_dir() else []:
        if path.name not in IMAGES:
            problems.append(f"docs/images/{path.name}: not drawn by scripts/docs_images.py (delete it or add it there)")
    return problems


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="write nothing; exit 1 when any image is stale")
    args = parser.parse_args(argv)
    if args.check:
        problems = stale_images()
        for line in problems:
            print(line)
        if problems:
            print(f"regenerate with: {REGENERATE}")
        return 1 if problems else 0
    IMAGES_DIR.mkdir(parents=True, exist_ok=True)
    for name in IMAGES:
        path = IMAGES_DIR / name
        text = draw(name)
        old = path.read_text(encoding="utf-8") if path.is_file() else None
        if old != text:
            path.write_text(text, encoding="utf-8", newline="\n")
        print(f"docs/images/{name}: {'unchanged' if old == text else 'written'} (from {IMAGES[name]})")
    orphans = [p.name for p in sorted(IMAGES_DIR.iterdir()) if p.name not in IMAGES]
    for name in orphans:
        print(f"docs/images/{name}: not drawn by this script; delete it or add it to IMAGES", file=sys.stderr)
    return 1 if orphans else 0


if __name__ == "__main__":
    sys.exit(main())
