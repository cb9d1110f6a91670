"""examples/explore.ipynb: in sync with its source examples/explore.py, and every cell runs.

The notebook is generated from the jupytext-style "percent" script
``examples/explore.py`` (``# %%`` code cells, ``# %% [markdown]`` cells of
``# ``-prefixed lines). Rebuild it after editing the script with::

    python tests/test_notebook.py

The execution test runs the notebook in a real IPython kernel (nbclient) and
fails if any cell raises; it takes about a minute and a half (three compiles:
the solve, its forward-mode derivative, the batched sweep).
"""

import re
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SOURCE = ROOT / "examples" / "explore.py"
NOTEBOOK = ROOT / "examples" / "explore.ipynb"
CELL_TIMEOUT = 600  # s


def cells_of(text):
    """``[(kind, source)]`` of a percent-format script (kind: 'code' or 'markdown')."""
    cells = []
    for block in re.split(r"^(?=# %%)", text, flags=re.M):
        if not block.strip():
            continue
        header, _, body = block.partition("\n")
        kind = "markdown" if "[markdown]" in header else "code"
        body = body.strip("\n")
        if kind == "markdown":
            body = "\n".join(re.sub(r"^# ?", "", line) for line in body.splitlines())
        cells.append((kind, body))
    return cells


def build_notebook(text):
    """An nbformat v4 notebook of the percent-format script ``text``."""
    import nbformat

    nb = nbformat.v4.new_notebook()
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    nb.metadata["language_info"] = {"name": "python"}
    make = {"code": nbformat.v4.new_code_cell, "markdown": nbformat.v4.new_markdown_cell}
    nb.cells = [make[kind](source) for kind, source in cells_of(text)]
    for i, cell in enumerate(nb.cells):
        cell["id"] = f"cell-{i}"  # stable ids: the file only changes when the script does
    return nb


def test_notebook_matches_its_script():
    nbformat = pytest.importorskip("nbformat")
    nb = nbformat.read(NOTEBOOK, as_version=4)
    nbformat.validate(nb)
    expected = [(kind, source) for kind, source in cells_of(SOURCE.read_text())]
    assert [(c.cell_type, c.source) for c in nb.cells] == expected, (
        "examples/explore.ipynb is stale: run `python tests/test_notebook.py`")


@pytest.mark.slow
def test_notebook_executes_without_errors(tmp_path):
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    pytest.importorskip("ipykernel")
    nb = nbformat.read(NOTEBOOK, as_version=4)
    client = nbclient.NotebookClient(
        nb, timeout=CELL_TIMEOUT, kernel_name="python3", allow_errors=False,
        resources={"metadata": {"path": str(tmp_path)}},  # anything the notebook writes lands here
    )
    client.execute()  # raises CellExecutionError naming the cell on the first error
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", ()) if o.output_type == "error"]
    assert not errors
    text = "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", ()))
    assert "status: ok" in text and "compiling: 0.0 s" in text  # the second run compiles nothing
    images = [o for c in nb.cells for o in c.get("outputs", ()) if "image/png" in o.get("data", {})]
    assert len(images) >= 3  # the tension, spin-rate and sweep thrust figures displayed inline


if __name__ == "__main__":
    import nbformat

    nbformat.write(build_notebook(SOURCE.read_text()), NOTEBOOK)
    print(f"wrote {NOTEBOOK.relative_to(ROOT)}", file=sys.stderr)
