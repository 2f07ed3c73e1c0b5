"""Output paths: a file that closedchain did not write is never replaced, whatever kind of path it is, and a
write that fails (a full disk, a read-only folder) leaves nothing half-written and says so."""

from __future__ import annotations

import errno
import os

import numpy as np
import pytest
from typer.testing import CliRunner

from closedchain import output
from closedchain.cli import app
from closedchain.plants.mjcf import MARKER

runner = CliRunner()
EXPORT = ["export-mjcf", "paper", "-o"]
RUN = ["run", "paper", "--set", "simulation.duration=0.05", "-q"]


def _refused(args, *words):
    result = runner.invoke(app, args)
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output
    for word in words:
        assert word in result.output, result.output
    return result


def test_an_export_never_replaces_a_file_closedchain_did_not_write(tmp_path):
    notes = tmp_path / "notes.xml"
    notes.write_text("my own model\n")
    _refused([*EXPORT, str(notes)], "closedchain did not write it")
    _refused([*EXPORT, str(notes), "--overwrite"], "closedchain did not write it")
    assert notes.read_text() == "my own model\n"


def test_an_earlier_export_is_replaced_only_on_request(tmp_path):
    out = tmp_path / "paper.xml"
    assert runner.invoke(app, [*EXPORT, str(out)]).exit_code == 0
    assert MARKER in out.read_text()
    _refused([*EXPORT, str(out)], "--overwrite")
    again = runner.invoke(app, [*EXPORT, str(out), "--overwrite", "--set", "contact.mu=0.3"])
    assert again.exit_code == 0 and 'friction="0.3' in out.read_text()


@pytest.mark.parametrize("kind", ["folder", "below a file", "fifo"])
def test_an_export_to_a_path_that_is_not_a_file_is_refused(tmp_path, kind):
    if kind == "folder":
        target, words = tmp_path, ["is a folder"]
    elif kind == "below a file":
        (tmp_path / "f").write_text("x")
        target, words = tmp_path / "f" / "paper.xml", ["is a file"]
    else:
        if not hasattr(os, "mkfifo"):
            pytest.skip("no FIFOs here")
        target, words = tmp_path / "pipe", ["not a regular file"]
        os.mkfifo(target)
    _refused([*EXPORT, str(target)], *words)
    assert not [p for p in tmp_path.rglob(".*")]  # no temporary file left behind


def _fail_with(code):
    def fail(*args, **kwargs):
        raise OSError(code, os.strerror(code))
    return fail


def test_an_export_onto_a_full_disk_leaves_no_partial_file(tmp_path, monkeypatch):
    monkeypatch.setattr(os, "fdopen", _fail_with(errno.ENOSPC))
    _refused([*EXPORT, str(tmp_path / "paper.xml")], "No space left on device", "nothing was written")
    assert list(tmp_path.iterdir()) == []


def test_a_run_onto_a_full_disk_keeps_nothing_half_written_and_leaves_the_folder_alone(tmp_path, monkeypatch):
    out = tmp_path / "run"
    monkeypatch.setattr(np, "savetxt", _fail_with(errno.ENOSPC))
    result = _refused([*RUN, "--out", str(out)], "No space left on device", "nothing of them was kept")
    assert not out.exists() and list(tmp_path.iterdir()) == [], result.output


def test_a_read_only_place_is_refused_with_its_name(tmp_path, monkeypatch):
    # (the tests may run as root, for whom permissions do not hold: make the folder fail as it would)
    monkeypatch.setattr(output.tempfile, "mkdtemp", _fail_with(errno.EACCES))
    _refused([*RUN, "--out", str(tmp_path / "run")], str(tmp_path / "run"), "Permission denied")
    monkeypatch.setattr(output.tempfile, "mkstemp", _fail_with(errno.EACCES))
    _refused([*EXPORT, str(tmp_path / "paper.xml")], "Permission denied")
    assert list(tmp_path.iterdir()) == []


def test_the_current_folder_is_refused_as_an_output_unless_closedchain_wrote_it(tmp_path, monkeypatch):
    (tmp_path / "NOTES.txt").write_text("keep me")
    monkeypatch.chdir(tmp_path)
    _refused([*RUN, "--out", "."], "closedchain did not write it")
    assert (tmp_path / "NOTES.txt").read_text() == "keep me"
