"""The design pages in docs/ stay true to the code they describe: every section a
docstring or config file cites exists, and the architecture's layout names every
package of the tree (a package added without a line there fails here)."""

import re

from path_helpers import ROOT

CITATION = re.compile(r'docs/(\w+)\.md\W{0,3}"([A-Za-z ]+)"')


def _cited_sections() -> set[tuple[str, str]]:
    found = set()
    for folder in ("twin", "tests", "config"):
        for path in (ROOT / folder).rglob("*"):
            if path.suffix in (".py", ".toml") and path.is_file():
                found |= set(CITATION.findall(path.read_text()))
    return found


def test_every_cited_section_exists():
    cited = _cited_sections()
    assert len(cited) >= 3, cited
    for page, section in sorted(cited):
        headings = [line[3:] for line in (ROOT / "docs" / f"{page}.md").read_text()
                    .splitlines() if line.startswith("## ")]
        assert any(h.startswith(section) for h in headings), (page, section, headings)


def test_the_layout_names_every_package():
    page = (ROOT / "docs" / "architecture.md").read_text()
    layout = page[page.index("## Layout"):page.index("## Contracts")]
    packages = sorted(p.parent.name for p in (ROOT / "twin").glob("*/__init__.py"))
    missing = [name for name in packages if not re.search(rf"^\s+{name}/", layout, re.M)]
    assert len(packages) >= 10 and not missing, missing
