"""Issue 12.3: docs/tutorial.ipynb runs from top to bottom (nbclient, a fresh ipykernel), and its
own checks against independent calculations (the steady state, the static gain, the fitted area)
pass; the plots come out as images."""
import os

import pytest

from .conftest import ROOT

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")
pytest.importorskip("ipykernel")


@pytest.mark.slow
def test_tutorial_notebook_runs(monkeypatch):
    nb = nbformat.read(ROOT / "docs" / "tutorial.ipynb", as_version=4)
    # the kernel is another process: it finds this checkout's bgc and the test cache by the environment
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep))
    monkeypatch.setenv("MPLBACKEND", "module://matplotlib_inline.backend_inline")
    client = nbclient.NotebookClient(nb, timeout=300, kernel_name="python3",
                                     resources={"metadata": {"path": str(ROOT / "docs")}})
    client.execute()          # a failing cell (an assert of the notebook) raises CellExecutionError
    outputs = [o for cell in nb.cells if cell.cell_type == "code" for o in cell.get("outputs", [])]
    assert not [o for o in outputs if o.get("output_type") == "error"]
    html = [o["data"]["text/html"] for o in outputs if "text/html" in o.get("data", {})]
    assert any("bgc model FilledVolume" in h and "10 mm^2" in h for h in html)       # the Model's HTML
    assert any("bgc result" in h and ">bar<" in h for h in html)                     # the Result's HTML
    images = [o for o in outputs if "image/png" in o.get("data", {})]
    assert len(images) >= 3                   # result.plot, the Bode magnitude, the calibrated fit
    text = "".join(o.get("text", "") for o in outputs if o.get("output_type") == "stream")
    assert "true 13 mm^2" in text and "'p': 'bar'" in text
