"""The user documentation's shape: the README's first screen (a paragraph, the pictures, install,
main job, tests, links), every page of docs/ in the MkDocs navigation, every picture present.
(`mkdocs build --strict` in CI checks the links.)"""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = ROOT / "docs"


def test_the_readme_fits_one_screen_with_picture_install_main_job_tests_and_links():
    text = README.read_text()
    first_screen = "\n".join(text.splitlines()[:45])
    for needed in (
        "docs/images/rerun_overview.png",
        "docs/images/fig8_contour.png",
        "bash scripts/install.sh",
        "python3 -m jaxcal.experiments.m3",
        "python3 -m pytest -q",
        "](docs/getting_started.md)",
    ):
        assert needed in first_screen, needed
    assert len(text.splitlines()) <= 45


def test_every_page_is_in_the_navigation_and_every_picture_exists():
    nav = (ROOT / "mkdocs.yml").read_text()
    pages = {p.name for p in DOCS.glob("*.md")}
    listed = set(re.findall(r":\s*(\S+\.md)\s*$", nav, flags=re.M))
    assert pages == listed, (pages - listed, listed - pages)
    for doc in [README, *DOCS.glob("*.md")]:
        text = doc.read_text()
        for src in re.findall(r'!\[[^\]]*\]\(([^)\s]+)\)|<img src="([^"]+)"', text):
            src = next(s for s in src if s)
            assert (doc.parent / src).is_file(), f"{doc.name}: {src}"
