"""The CLI as one tool (issue 16): shared options in any position, params command, provenance, --truth layouts."""

import json
import subprocess
import tomllib
from pathlib import Path

import jax
import numpy as np
import pytest

import wristjax as wj
from wristjax import provenance as prov
from wristjax.cli import main
from wristjax.commands import fit as fit_cmd
from wristjax.commands import sweep as sweep_cmd
from wristjax.commands import tremor as tremor_cmd
from wristjax.commands._truth import read_truth, truth_values

DATA = Path(__file__).parent / "data"


def _toml_out(capsys):
    return tomllib.loads(capsys.readouterr().out)


@pytest.mark.parametrize("argv", [
    ["--set", "J=0.004", "params"], ["params", "--set", "J=0.004"], ["--set", "k_p=1", "params", "--set", "J=0.004"],
    ["--float32", "params", "--set", "J=0.004"], ["params", "--float32", "--set", "J=0.004"],
])
def test_shared_options_before_or_after_the_command(argv, capsys):
    assert main(argv + ["--show"]) == 0
    t = _toml_out(capsys)
    assert t["joint"]["J"] == 0.004
    assert t["joint"]["k_p"] == (1.0 if "k_p=1" in argv else 0.3)


def test_muscles_in_either_position(capsys):
    assert main(["--muscles", "FCR,ECU", "params"]) == 0
    assert _toml_out(capsys)["meta"]["muscles"] == ["FCR", "ECU"]
    assert main(["params", "--muscles", "FCR,FCU,ECRL"]) == 0
    assert _toml_out(capsys)["meta"]["muscles"] == ["FCR", "FCU", "ECRL"]


def test_params_write_gives_the_documented_defaults(tmp_path, p3):
    path = tmp_path / "defaults.toml"
    assert main(["params", "--write", str(path)]) == 0
    text = path.read_text()
    assert "J = 0.0029  # kg m^2, EXACT" in text and "k_rfs = 18.0  # 1/strain, ASSUMED" in text
    q = wj.load_params(path)
    for a, b in zip(jax.tree.leaves(q), jax.tree.leaves(p3), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_simulate_provenance_and_one_parameter_by_file_or_set(tmp_path, capsys):
    """A three-line file and one --set change J the same way; every output folder has its provenance."""
    three = tmp_path / "mine.toml"
    three.write_text("# my wrist\n[joint]\nJ = 0.004\n")
    common = ["simulate", "--variant", "no_muscle", "--duration", "0.05", "--theta0", "0.0"]
    assert main(common + ["--params", str(three), "--out", str(tmp_path / "a")]) == 0
    assert main(["--set", "J=0.004"] + common + ["--out", str(tmp_path / "b")]) == 0
    out = capsys.readouterr().out
    assert "\r" not in out  # progress: one line per message, also in a log file
    ta = np.loadtxt(tmp_path / "a" / "trajectory_no_muscle.csv", delimiter=",", skiprows=2)
    tb = np.loadtxt(tmp_path / "b" / "trajectory_no_muscle.csv", delimiter=",", skiprows=2)
    np.testing.assert_array_equal(ta, tb)
    for d in ("a", "b"):
        prov = json.loads((tmp_path / d / "provenance.json").read_text())
        assert prov["wristjax_version"] and "git_commit" in prov and prov["float64"] is True
        assert prov["command_line"].startswith("wristjax ") and "--out" in prov["command_line"]
        assert prov["params_file"] == "params_used.toml"
        assert float(wj.load_params(tmp_path / d / "params_used.toml").joint.J) == 0.004
    assert "--set J=0.004" in json.loads((tmp_path / "b" / "provenance.json").read_text())["command_line"]
    head = (tmp_path / "a" / "trajectory_no_muscle.csv").read_text().splitlines()[0]
    assert "l_m_*" in head and "in units of the muscle's optimal fibre length l0" in head and "not metres" in head


def test_tremor_and_fit_take_the_same_one_line_change(tmp_path, monkeypatch):
    """tremor and fit receive the changed parameter (the studies themselves are stubbed: plumbing only)."""
    seen = {}

    def fake_study(params, out, cfg):
        seen["tremor"] = (float(params.joint.J), cfg)
        return ["stub"]

    class Stop(Exception):
        pass

    def fake_fit(recs, params, **kw):
        seen["fit"] = float(params.joint.J)
        raise Stop

    monkeypatch.setattr(tremor_cmd, "run_study", fake_study)
    monkeypatch.setattr(fit_cmd, "fit", fake_fit)
    assert main(["tremor", "--set", "J=0.004", "--tremor-frequency", "7", "--e-af", "0.3", "--u-c0", "0:1:5",
                 "--parts", "fig5,maps", "--study", "maps.duration=3.0", "--out", str(tmp_path / "t")]) == 0
    J, cfg = seen["tremor"]
    assert J == 0.004 and cfg["drive"]["frequency"] == 7.0 and cfg["fig5"]["e_af"] == 0.3
    assert cfg["maps"]["u_c0"] == {"start": 0.0, "stop": 1.0, "num": 5} and cfg["maps"]["duration"] == 3.0
    assert cfg["fig5"]["enabled"] and cfg["maps"]["enabled"] and not cfg["mechanisms"]["enabled"]
    assert (tmp_path / "t" / "provenance.json").exists()
    with pytest.raises(Stop):
        main(["fit", str(DATA / "sinusoid_simplified.csv"), "--free", "b_p", "--set", "J=0.004",
              "--out", str(tmp_path / "f")])
    assert seen["fit"] == 0.004


def test_truth_json_of_the_shipped_layout(p3):
    truth = read_truth(DATA / "truth.json")
    names = ["J", "b_p", "F0", "tremor_amplitude", "tremor_frequency", "bias"]
    v = truth_values(truth, names, p3, [str(DATA / "sinusoid_simplified.csv")])
    tp = wj.load_params(DATA / "true_params.toml")
    raw = json.loads((DATA / "truth.json").read_text())["recordings"]["sinusoid_simplified.csv"]["drive"]
    assert v["J"] == float(tp.joint.J) and v["b_p"] == float(tp.joint.b_p)
    assert v["F0"] == pytest.approx(float(np.mean(np.asarray(tp.muscles.F0))) / float(np.mean(np.asarray(
        p3.muscles.F0))))
    for k in ("tremor_amplitude", "tremor_frequency", "bias"):
        assert v[k] == raw[k]
    flat = truth_values(read_truth_flat({"J": 0.0035}), ["J", "b_p"], p3, [])
    assert flat == {"J": 0.0035}


def read_truth_flat(d):
    return {"_layout": "flat", "values": d, "path": "x.json"}


def test_sweep_takes_params_muscles_and_set(tmp_path, monkeypatch):
    """sweep FILE: --params/--muscles replace the file's parameter set, [overrides] apply, then --set wins."""
    seen = {}

    def fake_run_sweep(spec, out, *, params=None, max_chunks=None):
        seen["params"], seen["overrides"] = params, spec.overrides
        return {"complete": False}

    monkeypatch.setattr(sweep_cmd, "run_sweep", fake_run_sweep)
    f = tmp_path / "s.toml"
    f.write_text("[sweep]\nn = 3\n[overrides]\nk_rfs = 5.0\nJ = 0.003\n")
    assert main(["sweep", str(f), "--muscles", "FCR,ECU", "--set", "J=0.004", "--out", str(tmp_path / "o")]) == 0
    p = seen["params"]
    assert p.names == ("FCR", "ECU") and float(p.joint.J) == 0.004 and np.all(np.asarray(p.muscles.k_rfs) == 5.0)
    assert seen["overrides"] == {}  # applied once, here (so --set wins)
    assert (tmp_path / "o" / "provenance.json").exists()
    assert main(["sweep", str(f), "--out", str(tmp_path / "o2")]) == 0
    assert seen["params"] is None and seen["overrides"] == {"k_rfs": 5.0, "J": 0.003}


def test_provenance_without_git(tmp_path, monkeypatch):
    def no_git(*a, **k):
        raise FileNotFoundError("git")

    prov.git_commit.cache_clear()
    monkeypatch.setattr(subprocess, "run", no_git)
    try:
        path = prov.write_provenance(tmp_path, command_line=["wristjax", "params"])
        d = json.loads(path.read_text())
        assert d["git_commit"] is None and d["command_line"] == "wristjax params" and d["params_file"] is None
    finally:
        prov.git_commit.cache_clear()
