"""The example notebooks (docs/examples/*.ipynb): committed without outputs, and executed top to
bottom by nbclient in a real Jupyter kernel of this interpreter (ipykernel), each cell's
assertions included."""
from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "docs" / "examples"
NOTEBOOKS = sorted(EXAMPLES.glob("*.ipynb"))


def test_the_examples_are_there():
    assert {p.name for p in NOTEBOOKS} >= {"backswing_optimisation.ipynb", "release_dispersion.ipynb"}


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_committed_notebook_has_no_outputs(path):
    nb = json.loads(path.read_text())
    code = [c for c in nb["cells"] if c["cell_type"] == "code"]
    assert code, path
    for c in code:
        assert c.get("outputs") == [] and c.get("execution_count") is None, (path.name, c["source"][:60])
    assert "widgets" not in nb.get("metadata", {})


@pytest.fixture(scope="module")
def kernel(tmp_path_factory):
    """A kernelspec ``tether-sim`` that starts ipykernel in this very interpreter (the venv), found
    through JUPYTER_PATH; the kernel inherits this environment (PYTHONPATH, ROS_DOMAIN_ID)."""
    d = tmp_path_factory.mktemp("jupyter")
    spec = d / "kernels" / "tether-sim"
    spec.mkdir(parents=True)
    (spec / "kernel.json").write_text(json.dumps({
        "argv": [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"],
        "display_name": "tether-sim (venv)", "language": "python"}))
    old = {k: os.environ.get(k) for k in ("JUPYTER_PATH", "PYTHONPATH")}
    os.environ["JUPYTER_PATH"] = str(d) + (os.pathsep + old["JUPYTER_PATH"] if old["JUPYTER_PATH"] else "")
    os.environ.setdefault("PYTHONPATH", str(ROOT))  # the kernel imports this checkout, as the tests do
    try:
        yield "tether-sim"
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


@pytest.mark.proc  # the kernel is a process
@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_runs_top_to_bottom(path, kernel, tmp_path):
    import nbformat
    from nbclient import NotebookClient

    nb = nbformat.read(path, as_version=4)
    client = NotebookClient(nb, kernel_name=kernel, timeout=900, allow_errors=False,
                            resources={"metadata": {"path": str(tmp_path)}})
    client.execute()  # raises CellExecutionError on the first failing cell
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert all(c.execution_count for c in code)
    errors = [o for c in code for o in c.outputs if o.output_type == "error"]
    assert not errors
    images = [o for c in code for o in c.outputs if "image/png" in o.get("data", {})]
    assert images, "the notebook shows its figures"
