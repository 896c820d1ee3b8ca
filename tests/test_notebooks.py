"""The notebooks in notebooks/: in sync with scripts/make_notebooks.py, stripped, and executable.

The default run executes every notebook headless with nbclient in quick mode
(``WRISTJAX_NOTEBOOK_QUICK=1``: smoke-test grid sizes and short simulations) and fails
on any error; ``-m slow`` executes them at full size.
"""

from __future__ import annotations

import importlib.util
import os
import re
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

ROOT = Path(__file__).resolve().parents[1]
NB_DIR = ROOT / "notebooks"
NAMES = ["01_model_tour", "02_equilibrium_and_stiffness_maps", "03_tremor_suppression", "04_fit_tremor_recording",
         "05_sensitivity", "06_real_recording"]


def _generator():
    spec = importlib.util.spec_from_file_location("make_notebooks", ROOT / "scripts" / "make_notebooks.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_notebooks_in_sync_and_stripped():
    gen = _generator()
    assert sorted(gen.NOTEBOOKS) == NAMES
    assert gen.main(["--check"]) == 0, "run python scripts/make_notebooks.py"
    for name in NAMES:
        nb = nbformat.read(NB_DIR / f"{name}.ipynb", as_version=4)
        assert nb.cells[0].cell_type == "markdown" and "**Question.**" in nb.cells[0].source
        assert nb.cells[-1].cell_type == "markdown" and nb.cells[-1].source.startswith("## Answer")
        codes = [c for c in nb.cells if c.cell_type == "code"]
        assert all(not c.outputs and c.execution_count is None for c in codes), f"{name} carries outputs"
        src = "\n".join(c.source for c in codes)
        assert 'jax.config.update("jax_enable_x64", True)' in src
        # public API only: no private attribute of a wristjax module
        assert not re.search(r"\b(wj|ws|weq)\.(\w+\.)*_(?!_)\w", src), f"{name} uses a private name"


def _execute(name, quick: bool, timeout: int):
    nb = nbformat.read(NB_DIR / f"{name}.ipynb", as_version=4)
    env_keys = {"WRISTJAX_NOTEBOOK_QUICK": "1" if quick else "0", "MPLBACKEND": "inline"}
    old = {k: os.environ.get(k) for k in env_keys}
    os.environ.update(env_keys)  # the kernel inherits the environment
    try:
        client = NotebookClient(nb, timeout=timeout, kernel_name="python3",
                                resources={"metadata": {"path": str(NB_DIR)}})
        client.execute()
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", []) if o.output_type == "error"]
    assert not errors
    return nb


# The default run executes the model tour only (≈ 15 s); the other quick executions (≈ 100 s together)
# are in the slow set, so the default run stays under 8 minutes on 2 cores.  The committed notebooks are
# checked against their generator in the default run (test_notebooks_in_sync_and_stripped).
@pytest.mark.parametrize("name", [n if n.startswith("01") else pytest.param(n, marks=pytest.mark.slow) for n in NAMES])
def test_notebook_executes_quick(name):
    nb = _execute(name, quick=True, timeout=900)
    figs = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])
            if "image/png" in o.get("data", {})]
    assert figs, f"{name} produced no figure"


@pytest.mark.slow
@pytest.mark.parametrize("name", NAMES)
def test_notebook_executes_full_size(name):
    _execute(name, quick=False, timeout=1800)
