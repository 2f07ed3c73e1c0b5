"""The project stands on its own: its model is documented inside it, and every citation points there."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SOURCES = [*ROOT.glob("src/closedchain/**/*.py"), *ROOT.glob("src/closedchain/**/*.toml"), *ROOT.glob("docs/*.md"),
           ROOT / "README.md"]


def test_nothing_sends_a_reader_outside_the_repository():
    for path in SOURCES:
        text = path.read_text()
        assert "MODEL.md" not in text and "../shared" not in text, path


def test_every_section_cited_exists_in_docs_model():
    model = (ROOT / "docs" / "model.md").read_text()
    sections = set(re.findall(r"^## (\d+)\.", model, flags=re.M))
    subsections = set(re.findall(r"^### (\d+\.\d+)", model, flags=re.M))
    cited = set()
    for path in SOURCES:
        cited.update(re.findall(r"docs/model\.md §(\d+(?:\.\d+)?)", path.read_text()))
    assert cited, "the code cites the model's sections"
    assert cited <= sections | subsections, sorted(cited - sections - subsections)


def test_licence_citation_changelog_and_version():
    import tomllib

    from typer.testing import CliRunner

    import closedchain
    from closedchain.cli import app

    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert closedchain.__version__ == project["version"]
    assert "MIT License" in (ROOT / "LICENSE").read_text() and project["license"] == "MIT"
    citation = (ROOT / "CITATION.cff").read_text()
    assert "Pajaziti" in citation and "Kopacek" in citation and "1998" in citation
    assert (ROOT / "CHANGELOG.md").read_text().startswith("# Changelog")
    result = CliRunner().invoke(app, ["--version"])
    assert result.exit_code == 0 and result.output.strip() == f"closedchain {project['version']}"
