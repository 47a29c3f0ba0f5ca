"""The images in docs/ are what scripts/docs_images.py draws from the shipped task files, and
every image the docs show exists (no torch, mujoco or physics here)."""

from __future__ import annotations

import importlib.util
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "scripts" / "docs_images.py"
IMAGE_SUFFIXES = (".svg", ".png", ".jpg", ".jpeg", ".gif", ".webp")
#: `![alt](path)`, `[text](path.svg)` and `<img src="path">` in Markdown.
IMAGE_LINK = re.compile(
    r"!\[[^\]]*\]\(\s*<?([^)\s>]+)"
    r"|\]\(\s*<?([^)\s>]+\.(?:svg|png|jpe?g|gif|webp))"
    r"|<img\s[^>]*src=[\"']([^\"']+)",
    re.IGNORECASE,
)


def _load_script():
    spec = importlib.util.spec_from_file_location("docs_images", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


docs_images = _load_script()


def _markdown_files() -> list[Path]:
    return [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


def _image_links() -> list[tuple[Path, str, Path]]:
    """(Markdown file, link as written, the file it points to) for every local image link."""
    links = []
    for md in _markdown_files():
        for match in IMAGE_LINK.finditer(md.read_text(encoding="utf-8")):
            link = next(group for group in match.groups() if group)
            if re.match(r"[a-z][a-z0-9+.-]*:", link, re.IGNORECASE):  # http:, data:, ...
                continue
            links.append((md, link, (md.parent / link.split("#")[0]).resolve()))
    return links


@pytest.mark.parametrize("name", sorted(docs_images.IMAGES))
def test_committed_image_is_what_the_script_draws(name):
    path = docs_images.IMAGES_DIR / name
    assert path.is_file(), f"docs/images/{name} is missing; draw it with `{docs_images.REGENERATE}`"
    assert path.read_text(encoding="utf-8") == docs_images.draw(name), (
        f"docs/images/{name} is stale: {docs_images.IMAGES[name]} now draws a different picture; "
        f"regenerate it with `{docs_images.REGENERATE}` and commit the result"
    )


def test_every_image_the_docs_show_exists():
    links = _image_links()
    assert links, "found no image links at all: the link pattern is broken"
    missing = [f"{md.relative_to(ROOT)}: {link}" for md, link, target in links if not target.is_file()]
    assert not missing, "image links to files that do not exist:\n" + "\n".join(missing)


def test_every_image_in_docs_is_drawn_by_the_script_and_shown():
    images = sorted(p for p in (ROOT / "docs").rglob("*") if p.suffix.lower() in IMAGE_SUFFIXES)
    drawn = {docs_images.IMAGES_DIR / name for name in docs_images.IMAGES}
    orphans = [str(p.relative_to(ROOT)) for p in images if p not in drawn]
    assert not orphans, f"images not drawn by scripts/docs_images.py (add them to its IMAGES or delete them): {orphans}"
    shown = {target for _, _, target in _image_links()}
    unshown = [name for name in docs_images.IMAGES if (docs_images.IMAGES_DIR / name).resolve() not in shown]
    assert not unshown, f"docs/images files that no doc shows or links to: {unshown}"


def test_check_names_a_stale_image_and_writing_fixes_it(tmp_path, monkeypatch, capsys):
    name = sorted(docs_images.IMAGES)[0]
    for image in docs_images.IMAGES:
        (tmp_path / image).write_text(docs_images.draw(image), encoding="utf-8")
    (tmp_path / name).write_text("<svg>an old picture</svg>\n", encoding="utf-8")
    (tmp_path / "hand_made.png").write_bytes(b"\x89PNG")
    monkeypatch.setattr(docs_images, "IMAGES_DIR", tmp_path)

    assert docs_images.main(["--check"]) == 1
    out = capsys.readouterr().out
    assert f"docs/images/{name}: stale" in out
    assert "docs/images/hand_made.png: not drawn" in out
    assert "python scripts/docs_images.py" in out
    assert (tmp_path / name).read_text(encoding="utf-8") == "<svg>an old picture</svg>\n"  # --check writes nothing

    (tmp_path / "hand_made.png").unlink()
    assert docs_images.main([]) == 0
    assert (tmp_path / name).read_text(encoding="utf-8") == docs_images.draw(name)
    capsys.readouterr()
    assert docs_images.main(["--check"]) == 0
    assert capsys.readouterr().out == ""


def test_script_checks_the_shipped_images_without_torch_or_mujoco():
    # A fresh interpreter (a new hash seed, too): the committed images are current and drawing
    # them imports nothing heavy.
    code = (
        "import runpy, sys; sys.argv = [sys.argv[0], '--check']\n"
        "try:\n"
        f"    runpy.run_path({str(SCRIPT)!r}, run_name='__main__')\n"
        "except SystemExit as stop:\n"
        "    heavy = [m for m in ('torch', 'mujoco', 'placo') if m in sys.modules]\n"
        "    print('heavy:', heavy)\n"
        "    sys.exit(stop.code)\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert result.returncode == 0, result.stdout + result.stderr
    assert result.stdout.strip().endswith("heavy: []"), result.stdout + result.stderr
