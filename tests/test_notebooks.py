"""The committed notebooks read well on a code host: executed in order, with outputs, no volatile metadata.

pytest's ``--nbmake`` (pyproject.toml) re-executes every notebook afresh; the checks here are about the files
as committed, which a code host renders without running them. To re-execute notebooks and save them the way
these checks expect (outputs kept; timings, widget views and machine-specific metadata dropped)::

    .venv/bin/python tests/test_notebooks.py                            # every notebook
    .venv/bin/python tests/test_notebooks.py notebooks/02_env.ipynb     # some of them
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

import nbformat
import pytest

NOTEBOOK_DIR = Path(__file__).resolve().parent.parent / "notebooks"
EXPECTED = (
    "01_model.ipynb",
    "02_env.ipynb",
    "03_train_and_replay.ipynb",
    "04_realism.ipynb",
    "05_robust_and_export.ipynb",
    "06_tracking_and_commands.ipynb",
    "07_real_flights.ipynb",
)
NOTEBOOKS = sorted(NOTEBOOK_DIR.glob("*.ipynb"))
KERNEL = "python3"
WIDGET_VIEW = "application/vnd.jupyter.widget-view+json"
# Paths that exist only on the machine that executed the notebook.
MACHINE_PATH = re.compile(r"(/home/|/Users/|/tmp/|/work/|[A-Z]:\\\\)")
REGENERATE = "re-execute it with: python tests/test_notebooks.py notebooks/{name}"


def clean(nb: nbformat.NotebookNode) -> nbformat.NotebookNode:
    """The notebook as it is committed: outputs kept; what changes from run to run or machine to machine dropped.

    Dropped: cell timings, widget views and widget state (the inline Rerun viewer: random ids, and a code host
    cannot render it), interpreter versions. Consecutive stream outputs are merged, so how the kernel happened
    to chunk a cell's prints does not show up in a diff.
    """
    nb = nbformat.from_dict(nb)
    nb.metadata = nbformat.from_dict(
        {
            "kernelspec": {"display_name": "Python 3", "language": "python", "name": KERNEL},
            "language_info": {"name": "python", "pygments_lexer": "ipython3"},
        }
    )
    for cell in nb.cells:
        cell.metadata.pop("execution", None)
        if cell.cell_type != "code":
            continue
        outputs: list[nbformat.NotebookNode] = []
        for out in cell.outputs:
            if WIDGET_VIEW in out.get("data", {}):
                continue
            last = outputs[-1] if outputs else None
            if out.output_type == "stream" and last is not None and last.get("name") == out.name:
                last.text += out.text
            else:
                outputs.append(out)
        cell.outputs = outputs
    return nb


def execute(path: Path) -> None:
    """Run the notebook top to bottom in a fresh ``python3`` kernel from its folder; save it :func:`clean`."""
    from nbclient import NotebookClient

    nb = nbformat.read(path, as_version=4)
    NotebookClient(nb, timeout=600, kernel_name=KERNEL, resources={"metadata": {"path": str(path.parent)}}).execute()
    nbformat.write(clean(nb), path)


# ----------------------------------------------------------------------------------------------------


def _code_cells(nb: nbformat.NotebookNode) -> list[nbformat.NotebookNode]:
    return [cell for cell in nb.cells if cell.cell_type == "code"]


def _output_text(cell: nbformat.NotebookNode) -> str:
    parts = []
    for out in cell.outputs:
        parts.append(out.text if out.output_type == "stream" else out.get("data", {}).get("text/plain", ""))
    return "".join(parts)


def test_notebooks_are_the_tutorial_series():
    assert tuple(p.name for p in NOTEBOOKS) == EXPECTED


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_committed_with_outputs_in_order(path: Path):
    """Every code cell ran, top to bottom in one kernel, and none failed; there are plots to read."""
    cells = _code_cells(nbformat.read(path, as_version=4))
    assert cells, f"{path.name} has no code cells"
    counts = [cell.execution_count for cell in cells]
    assert counts == list(range(1, len(cells) + 1)), (
        f"{path.name} was not executed top to bottom in a fresh kernel (execution counts {counts}); "
        + REGENERATE.format(name=path.name)
    )
    for cell in cells:
        for out in cell.outputs:
            assert out.output_type != "error", f"{path.name} was committed with an error: {out.get('ename')}"
    assert any("image/png" in out.get("data", {}) for cell in cells for out in cell.outputs), (
        f"{path.name} has no plot output"
    )


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_committed_clean(path: Path):
    """The file is already in its clean form, so re-executing it changes only what the computation changed."""
    text = path.read_text(encoding="utf-8")
    assert nbformat.writes(clean(nbformat.reads(text, as_version=4))) + "\n" == text, (
        f"{path.name} holds timings, widget state or machine metadata; " + REGENERATE.format(name=path.name)
    )


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_outputs_name_no_machine_paths(path: Path):
    """Printed paths are relative, so the outputs read the same from any clone."""
    for cell in _code_cells(nbformat.read(path, as_version=4)):
        match = MACHINE_PATH.search(_output_text(cell))
        assert match is None, f"{path.name}: cell {cell.get('id')} prints a machine path ({match.group(0)}...)"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_relative_links_resolve(path: Path):
    """Links from markdown cells to other files of the repository point at files that exist."""
    for cell in nbformat.read(path, as_version=4).cells:
        if cell.cell_type != "markdown":
            continue
        for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", cell.source):
            if "://" not in target:
                assert (path.parent / target).exists(), f"{path.name} links to {target}, which does not exist"


def test_clean_drops_only_volatile_content():
    """``clean`` keeps code, text and plots; it drops timings and widget views, and merges stream chunks."""
    nb = nbformat.v4.new_notebook()
    cell = nbformat.v4.new_code_cell("print(1)", execution_count=1)
    cell.metadata["execution"] = {"iopub.execute_input": "2026-01-01T00:00:00Z"}
    cell.outputs = [
        nbformat.v4.new_output("stream", name="stdout", text="a\n"),
        nbformat.v4.new_output("stream", name="stdout", text="b\n"),
        nbformat.v4.new_output("display_data", data={WIDGET_VIEW: {"model_id": "x"}, "text/plain": "Viewer()"}),
        nbformat.v4.new_output("display_data", data={"image/png": "iVBORw0KGgo=", "text/plain": "<Figure>"}),
    ]
    nb.cells = [nbformat.v4.new_markdown_cell("# title"), cell]
    nb.metadata["widgets"] = {"state": {}}
    nb.metadata["language_info"] = {"name": "python", "version": "3.11.7"}

    out = clean(nb)
    assert "widgets" not in out.metadata and "version" not in out.metadata.language_info
    assert out.metadata.kernelspec.name == KERNEL
    code = out.cells[1]
    assert "execution" not in code.metadata and code.source == "print(1)" and code.execution_count == 1
    assert [o.output_type for o in code.outputs] == ["stream", "display_data"]
    assert code.outputs[0].text == "a\nb\n" and "image/png" in code.outputs[1].data
    assert out.cells[0].source == "# title"
    assert clean(out) == out
    assert "execution" in cell.metadata, "clean must not modify its argument"


if __name__ == "__main__":
    for arg in sys.argv[1:] or [str(p) for p in NOTEBOOKS]:
        print(f"executing {arg}", flush=True)
        execute(Path(arg).resolve())
