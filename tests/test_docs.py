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


def test_the_field_reference_is_the_schema():
    from typer.testing import CliRunner

    from closedchain.cli import app
    from closedchain.scenario.fields import field_rows, fields_markdown

    # docs/scenarios.md is generated: regenerate it with fields_markdown() when the schema changes
    assert (ROOT / "docs" / "scenarios.md").read_text() == fields_markdown()
    keys = {r.key for r in field_rows()}
    for key in ("arms[i].grasp.palm_side", "arms[i].grasp.phi0", "simulation.baumgarte",
                "arms[i].links[i].com_lateral", "controller.nn.init_range"):
        row = next(r for r in field_rows() if r.key == key)
        assert key in keys and row.description and "[" in row.description  # a meaning and a unit
    result = CliRunner().invoke(app, ["fields", "controller.nn"])
    assert result.exit_code == 0 and "controller.nn.eta" in result.output and "simulation" not in result.output
    assert CliRunner().invoke(app, ["fields", "nonsense"]).exit_code == 2
