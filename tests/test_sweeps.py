"""Sweep files, chunked resumable execution, outputs (issue 3)."""

import jax

jax.config.update("jax_enable_x64", True)

import csv  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import pytest  # noqa: E402

import wristjax as wj  # noqa: E402
from wristjax.sweeps import load_sweep, parse_sweep, run_sweep  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def test_shipped_sweep_files_parse():
    for f in sorted((ROOT / "sweeps").glob("*.toml")):
        if f.name == "tremor.toml":
            continue  # the tremor study's config (issue 4), not a map sweep
        spec = load_sweep(f)
        assert spec.n >= 2 and spec.variant in ("full", "simplified", "no_muscle")
    assert load_sweep(ROOT / "sweeps" / "default.toml").n == 101


@pytest.mark.parametrize("data, field", [
    ({"sweep": {"n": 1}}, "sweep.n"),
    ({"sweep": {"n": "ten"}}, "sweep.n"),
    ({"sweep": {"variant": "rigid"}}, "sweep.variant"),
    ({"sweep": {"grid": 3}}, "sweep.grid"),
    ({"sweep": {"chunk_rows": 0}}, "sweep.chunk_rows"),
    ({"sweep": {"muscles": ["FCR", "XYZ"]}}, "sweep.muscles"),
    ({"sweep": {"u_h": 2.0}}, "sweep.u_h"),
    ({"curve": {"n": 1}}, "curve.n"),
    ({"overrides": {"k_nope": 1.0}}, "overrides.k_nope"),
    ({"overrides": {"k_rfs": "big"}}, "overrides.k_rfs"),
    ({"outputs": {"figures": 1}}, "outputs.figures"),
    ({"extra": {}}, "extra"),
])
def test_bad_sweep_fields_are_named(data, field):
    with pytest.raises(ValueError, match=field.replace(".", r"\.")):
        parse_sweep(data)


def test_bad_override_value_named(tmp_path):
    spec = parse_sweep({"overrides": {"k_p": -1.0}})
    with pytest.raises(ValueError, match="overrides"):
        spec.params()
    with pytest.raises(ValueError, match="does not exist"):
        load_sweep(tmp_path / "nope.toml")


def test_interrupt_and_resume(tmp_path):
    # the simplified model: the chunking, resume and outputs do not depend on the variant (the full
    # model's map rows are checked in test_map_tables / test_equilibrium), and its programs compile in
    # a few seconds instead of a minute
    spec = parse_sweep({"sweep": {"name": "t", "n": 5, "chunk_rows": 2, "variant": "simplified"},
                        "curve": {"n": 11}, "overrides": {"k_p": 0.1}})
    out = tmp_path / "sw"
    r1 = run_sweep(spec, out, max_chunks=2, quiet=True)
    assert not r1["complete"] and r1["computed"] == [0, 1]
    chunks = sorted((out / "chunks").glob("rows_*.npz"))
    assert len(chunks) == 2
    assert not list((out / "chunks").glob(".*tmp*"))  # nothing half-written left behind
    mtimes = {c.name: c.stat().st_mtime_ns for c in chunks}
    r2 = run_sweep(spec, out, quiet=True)
    assert r2["complete"] and r2["skipped"] == [0, 1] and r2["computed"] == [2]
    for c in chunks:
        assert c.stat().st_mtime_ns == mtimes[c.name]  # finished chunks were not recomputed
    # outputs
    with np.load(out / "equilibrium_map.npz") as z:
        for k in ("e_af", "e_ae", "theta", "k_c", "k_total", "status", "residual"):
            assert z[k].shape == (5, 5), k
        ref = wj.equilibrium_map(spec.params(), 5, variant="simplified")
        np.testing.assert_allclose(z["theta"], np.asarray(ref.theta), atol=1e-12)
        np.testing.assert_array_equal(z["status"], np.asarray(ref.status))
    rows = list(csv.reader(l for l in open(out / "zero_torque_curve.csv") if not l.startswith("#")))
    assert rows[0][:5] == ["u_c0", "e_af", "e_ae", "theta", "k_c"] and len(rows) == 12
    p = wj.load_params(out / "params.toml")
    assert p.names == ("FCR", "ECRL", "ECRB")
    for f in ("equilibrium_map.png", "stiffness_map.png", "k_c_along_C0.png", "summary.json"):
        assert (out / f).stat().st_size > 0
    s = r2["summary"]
    assert sum(s["status_counts"].values()) == 25
    # a changed definition does not reuse old chunks
    spec2 = parse_sweep({"sweep": {"name": "t", "n": 5, "chunk_rows": 2, "variant": "simplified"},
                         "curve": {"n": 11}, "overrides": {"k_p": 0.12}, "outputs": {"figures": False}})
    r3 = run_sweep(spec2, out, max_chunks=1, quiet=True)
    assert r3["computed"] == [0] and r3["skipped"] == []
