"""The README's Python snippets run (issue 16): they cannot drift from the library.

Every fenced ```python block of README.md is executed in a fresh namespace after the setup of the
README's first block (x64 on, ``import wristjax as wj``, ``params = wj.default_params()``, ``inputs``),
in a scratch folder where ``tests/``, ``sweeps/`` and ``../shared`` resolve as from the repository root.
Executing a block compiles the model, so execution is in the slow set (every block takes > 20 s: measured
on the loaded 2-core CPU, 7 blocks in 30 min: first block 59 s, vmap recipe 23 s, maps 165 s, tremor
215 s, impedance 603 s, IMU episodes 50 s, sensitivity 685 s); the default run checks that every block
parses and that every ``wj.NAME`` it uses exists.
"""

from __future__ import annotations

import ast
import re
import time
from pathlib import Path

import pytest

import wristjax as wj

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"

SETUP = """
import jax
jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp
import numpy as np
import wristjax as wj
params = wj.default_params()
inputs = wj.make_inputs(params.n_muscles, e_af=0.2, e_ae=0.2, M_e=wj.sinusoid(0.1, 5.0))
"""


def readme_blocks() -> list[tuple[str, int, str]]:
    """(section heading, line number, code) of every ```python block of the README."""
    out, heading = [], ""
    lines = README.read_text().splitlines()
    i = 0
    while i < len(lines):
        if lines[i].startswith("#"):
            heading = lines[i].lstrip("#").strip()
        if lines[i].strip() == "```python":
            j = i + 1
            while lines[j].strip() != "```":
                j += 1
            out.append((heading, i + 1, "\n".join(lines[i + 1:j])))
            i = j
        i += 1
    return out


BLOCKS = readme_blocks()
IDS = [f"L{n}-{re.sub(r'[^A-Za-z0-9]+', '_', h)[:30]}" for h, n, _ in BLOCKS]


def test_there_are_snippets():
    assert len(BLOCKS) >= 6
    assert any("batched_params" in code and "n_buffer" in code for _, _, code in BLOCKS)  # the vmap recipe


@pytest.mark.parametrize("block", BLOCKS, ids=IDS)
def test_snippet_parses_and_names_exist(block):
    heading, line, code = block
    tree = ast.parse(code, filename=f"README.md:{line}")
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id == "wj":
            assert hasattr(wj, node.attr), f"README.md:{line} ({heading}): wj.{node.attr} does not exist"


def _scratch(tmp_path: Path) -> Path:
    """A folder where README's relative paths (tests/, sweeps/, data/, ../shared) resolve as from the repo root."""
    work = tmp_path / "repo"
    work.mkdir()
    for name in ("tests", "sweeps", "data"):
        (work / name).symlink_to(ROOT / name)
    shared = ROOT.parent / "shared"
    if shared.exists():
        (tmp_path / "shared").symlink_to(shared)
    return work


@pytest.mark.slow
@pytest.mark.parametrize("block", BLOCKS, ids=IDS)
def test_snippet_runs(block, tmp_path, monkeypatch, capsys):
    heading, line, code = block
    monkeypatch.chdir(_scratch(tmp_path))
    ns: dict = {}
    exec(compile(SETUP, "README setup", "exec"), ns)  # noqa: S102  (the README's own code)
    t0 = time.perf_counter()
    exec(compile(code, f"README.md:{line}", "exec"), ns)  # noqa: S102
    with capsys.disabled():  # the time each block takes (the ones over 20 s are why this is in the slow set)
        print(f"\nREADME.md:{line} ({heading}): {time.perf_counter() - t0:.1f} s", end="")
