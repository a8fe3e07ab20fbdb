"""The committed notebooks read well on a code host: executed in order, with outputs, no volatile metadata.

pytest's ``--nbmake`` (pyproject.toml) re-executes every notebook afresh; these checks are about the files
as committed, which a code host renders without running them.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

NOTEBOOK_DIR = Path(__file__).resolve().parent.parent / "notebooks"
EXPECTED = ("01_model.ipynb", "02_env.ipynb", "03_train_and_replay.ipynb")
NOTEBOOKS = sorted(NOTEBOOK_DIR.glob("*.ipynb"))
# Paths that exist only on the machine that executed the notebook.
WIDGET_VIEW = "application/vnd.jupyter.widget-view+json"
MACHINE_PATH = re.compile(r"(/home/|/Users/|/tmp/|/work/|[A-Z]:\\\\)")


def _load(path: Path) -> dict:
    return json.loads(path.read_text(encoding="utf-8"))


def _code_cells(nb: dict) -> list[dict]:
    return [cell for cell in nb["cells"] if cell["cell_type"] == "code"]


def _output_text(cell: dict) -> str:
    parts = []
    for out in cell.get("outputs", []):
        if out["output_type"] == "stream":
            parts.append("".join(out["text"]))
        else:
            parts.append("".join(out.get("data", {}).get("text/plain", "")))
    return "".join(parts)


def test_notebooks_are_the_tutorial_series():
    assert tuple(p.name for p in NOTEBOOKS) == EXPECTED


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_committed_with_outputs_in_order(path: Path):
    """Every code cell ran, top to bottom in one kernel, and none failed."""
    cells = _code_cells(_load(path))
    assert cells, f"{path.name} has no code cells"
    counts = [cell["execution_count"] for cell in cells]
    assert counts == list(range(1, len(cells) + 1)), (
        f"{path.name} is not executed top to bottom in a fresh kernel (execution counts {counts}); "
        "re-run it with 'Restart kernel and run all' and save"
    )
    for cell in cells:
        for out in cell.get("outputs", []):
            assert out["output_type"] != "error", f"{path.name} was committed with an error: {out.get('ename')}"
    assert any("image/png" in out.get("data", {}) for cell in cells for out in cell.get("outputs", [])), (
        f"{path.name} has no plot output"
    )


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_no_volatile_or_machine_metadata(path: Path):
    """Timings and machine paths change on every run; they would make every re-execution a diff."""
    nb = _load(path)
    assert nb["metadata"]["kernelspec"]["name"] == "python3"
    # Widget state (the inline Rerun viewer) holds random ids; a code host cannot show it anyway.
    assert "widgets" not in nb["metadata"], f"{path.name} stores widget state"
    for cell in nb["cells"]:
        assert "execution" not in cell.get("metadata", {}), f"{path.name}: cell {cell.get('id')} has timings"
    for cell in _code_cells(nb):
        for out in cell.get("outputs", []):
            assert WIDGET_VIEW not in out.get("data", {}), f"{path.name}: cell {cell.get('id')} stores a widget view"
        match = MACHINE_PATH.search(_output_text(cell))
        assert match is None, f"{path.name}: cell {cell.get('id')} prints a machine path ({match.group(0)}...)"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_relative_links_resolve(path: Path):
    """Links from markdown cells to other files of the repository point at files that exist."""
    for cell in _load(path)["cells"]:
        if cell["cell_type"] != "markdown":
            continue
        for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", "".join(cell["source"])):
            if "://" in target:
                continue
            assert (path.parent / target).exists(), f"{path.name} links to {target}, which does not exist"
