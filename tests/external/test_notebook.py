"""docs/tutorial.ipynb: committed without outputs, and it runs top to bottom in a real kernel (nbclient)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

NOTEBOOK = Path(__file__).resolve().parents[2] / "docs" / "tutorial.ipynb"

# Appended to the executed copy: what the tutorial's cells left in the kernel, as JSON.
CHECK = """
import json as _json
print("CHECK " + _json.dumps({
    "runs": {name: trace.summary() for name, (trace, _) in runs.items()},
    "cliff": {"unshielded": learn_cliff(False), "shielded": learn_cliff(True)},
    "window": window.tolist(),
    "planned_reason": first.diagnostics["reason"],
}))
"""


def test_the_notebook_is_committed_without_outputs() -> None:
    nbformat = pytest.importorskip("nbformat")
    nb = nbformat.read(NOTEBOOK, as_version=4)
    nbformat.validate(nb)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert code and all(not c.outputs and c.execution_count is None for c in code)
    assert "Exercises" in "".join(c.source for c in nb.cells if c.cell_type == "markdown")


def test_the_notebook_runs_top_to_bottom() -> None:
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    nb = nbformat.read(NOTEBOOK, as_version=4)
    nb.cells.append(nbformat.v4.new_code_cell(CHECK))
    # The timeout guards against a hang; it is no speed target (the run takes about 25 s here).
    client = nbclient.NotebookClient(
        nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(NOTEBOOK.parent)}}
    )
    client.execute()  # raises CellExecutionError, naming the cell, if any cell fails
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs if o.output_type == "error"]
    assert not errors
    images = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs if "image/png" in o.get("data", {})]
    assert images, "the trajectory figure is drawn inline"
    text = "".join(o.get("text", "") for o in nb.cells[-1].outputs)
    result = json.loads(text.split("CHECK ", 1)[1])
    runs = result["runs"]
    assert runs["unshielded"]["collisions"] == 1 and runs["unshielded"]["goal_rate"] == 0.0
    assert runs["fallback"]["collisions"] == 0 and runs["fallback"]["goal_rate"] == 0.0  # it stops for good
    assert runs["predictive"]["collisions"] == 0 and runs["predictive"]["goal_rate"] == 1.0  # it replans
    unshielded_falls, _ = result["cliff"]["unshielded"]
    shielded_falls, _ = result["cliff"]["shielded"]
    assert unshielded_falls > 0 and shielded_falls == 0
    assert len(result["window"]) == 5 and result["planned_reason"].startswith("planned over 5 states")
