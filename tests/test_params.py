"""Default parameters equal MODEL.md §8 / the dossier; save/load round trip; file errors name the field."""

import math
import subprocess
import sys
from pathlib import Path

import jax
import numpy as np
import pytest

import wristjax as wj
from wristjax.params import JOINT_FIELDS, MUSCLE_FIELDS, MUSCLES, PARAMETER_TABLE

ROOT = Path(__file__).resolve().parents[1]

# MODEL.md §8 (and §3 for T_act/T_deact, FES) - typed in independently of params.py
MODEL_MD = dict(
    l_sh=0.45, l_oo=1.0, l_shft=0.15, v_sh=0.25, v_shl=0.16, v_ml=1.4, v_vm=10.0, v_rat=0.5, pe_sh=5.0,
    pe_xm=0.6, se_sh=3.0, eps0_se=0.033, T_en=0.03, T_act=0.010, T_deact=0.040, k_rfs=18.0, k_rfd=0.9,
    phi_if=0.2, eps0_if=0.10, v_vm_if=4.0, d_ce=0.001, d_if=0.003, u_gamma=0.0, i_rh=0.006, p_ch=0.00025,
    x_mid=1.75,
)
JOINT_MD = dict(J=0.0029, k_p=0.3, b_p=0.02, k_pg_f=5.0e-7, k_pe_f=8.80, k_pg_e=1.2e-6, k_pe_e=8.80,
                theta_min=-1.22, theta_max=1.22, m_h=0.5819, pronation=math.pi / 2)
# dossier §3.1 (MoBL-ARMS 4.1, EXACT) and §9 delays
ARCH = {"FCR": (407.9, 0.0628, 0.2440, 0.0258), "ECRL": (337.3, 0.0810, 0.2440, 0.0286),
        "ECRB": (252.5, 0.0585, 0.2223, 0.0286), "ECU": (192.9, 0.0622, 0.2285, 0.0283),
        "FCU": (479.8, 0.0509, 0.2650, 0.0364)}


def test_defaults_match_model_md(p5):
    for k, v in MODEL_MD.items():
        np.testing.assert_allclose(getattr(p5.muscles, k), v, rtol=1e-12, err_msg=k)
    for k, v in JOINT_MD.items():
        assert float(getattr(p5.joint, k)) == pytest.approx(v, rel=1e-12), k
    # gravity: neutral forearm gives no flexion moment by default (MODEL.md §5)
    assert float(wj.joint.gravity_moment(0.3, p5.joint)) == pytest.approx(0.0, abs=1e-15)
    for i, name in enumerate(p5.names):
        F0, l0, lts, tau = ARCH[name]
        assert float(p5.muscles.F0[i]) == F0 and float(p5.muscles.l0[i]) == l0
        assert float(p5.muscles.l_ts[i]) == lts and float(p5.muscles.tau_d[i]) == pytest.approx(tau, abs=1e-12)


def test_fes_defaults_meet_design_rules(p3):
    mp = p3.muscles
    # i_th = 12 mA at 250 us, and x = 2.5 gives ~98 % recruitment (MODEL.md §3)
    assert float(wj.fes.threshold_current(250e-6, mp.i_rh[0], mp.p_ch[0])) == pytest.approx(0.012, rel=1e-12)
    e = float(wj.fes.spatial_recruitment(2.5 * 0.012, 250e-6, mp.i_rh[0], mp.p_ch[0], mp.x_mid[0], mp.x_slope[0]))
    assert 0.97 <= e <= 0.99


def test_default_structure_and_roles(p3, p5):
    assert p3.names == ("FCR", "ECRL", "ECRB")
    assert p3.muscles.channels == (0, 1, 1) and p3.muscles.roles == ("flexor", "extensor", "extensor")
    assert p5.muscles.channels == (0, 0, 1, 1, 1)
    for k in MUSCLE_FIELDS:
        assert np.shape(getattr(p3.muscles, k)) == ((3, 6) if k == "lmt_coef" else (3,)), k
    for k in JOINT_FIELDS:
        assert np.shape(getattr(p3.joint, k)) == (), k
    assert all(leaf.dtype == np.float64 for leaf in jax.tree.leaves(p3))


def test_every_default_has_unit_source_and_confidence():
    names = set()
    for row in PARAMETER_TABLE:
        assert row["confidence"] in {"EXACT", "RECON", "RECALLED", "ASSUMED"}, row["name"]
        assert row["unit"] and row["source"] and row["meaning"], row["name"]
        names.add(row["name"])
    assert names == set(MUSCLE_FIELDS) | set(JOINT_FIELDS)
    # every per-muscle value has an entry in the muscle library for every muscle
    for row in PARAMETER_TABLE:
        if row["default"] is None:
            assert all(row["name"] in MUSCLES[m] for m in MUSCLES), row["name"]


def test_save_load_roundtrip(tmp_path, p5):
    p = p5.replace(J=0.0031, k_rfs=np.array([1.0, 2.0, 3.0, 4.0, 5.0]))
    path = tmp_path / "p.toml"
    wj.save_params(p, path)
    text = path.read_text()
    for sym in ("l_sh", "l_oo", "l_shft", "v_sh", "v_shl", "v_ml", "v_vm", "v_rat", "pe_sh", "pe_xm", "se_sh",
                "eps0_se", "k_p", "b_p", "k_pg_f", "k_pe_f", "T_en", "k_rfs", "k_rfd", "[muscles.FCU]"):
        assert sym in text, sym
    assert "# N m/rad, ASSUMED" in text  # units and confidence are in the file
    q = wj.load_params(path)
    assert q.names == p.names and q.muscles.channels == p.muscles.channels and q.muscles.roles == p.muscles.roles
    for a, b in zip(jax.tree.leaves(p), jax.tree.leaves(q), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def _write_and_break(tmp_path, p3, old, new):
    path = tmp_path / "p.toml"
    wj.save_params(p3, path)
    text = path.read_text()
    assert old in text
    path.write_text(text.replace(old, new, 1))
    return path


def _remove_line(tmp_path, p3, prefix):
    path = tmp_path / "p.toml"
    wj.save_params(p3, path)
    lines = path.read_text().splitlines()
    i = next(i for i, line in enumerate(lines) if line.startswith(prefix))
    path.write_text("\n".join(lines[:i] + lines[i + 1:]))
    return path


@pytest.mark.parametrize("prefix,field", [("k_p =", "joint.k_p"), ("T_en =", "muscles.FCR.T_en"),
                                          ("lmt_coef =", "muscles.FCR.lmt_coef")])
def test_a_field_left_out_takes_its_default(tmp_path, p3, prefix, field):
    """Partial files (issue 16): a field removed from a full file is the default, not an error."""
    path = _remove_line(tmp_path, p3, prefix)
    q = wj.load_params(path)
    for a, b in zip(jax.tree.leaves(p3), jax.tree.leaves(q), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_a_muscle_outside_the_library_must_give_every_field(tmp_path, p3):
    path = _write_and_break(tmp_path, p3, "[muscles.FCR]", "[muscles.XYZ]")
    path.write_text(path.read_text().replace('muscles = ["FCR"', 'muscles = ["XYZ"').replace("T_en = 0.03", "", 1))
    with pytest.raises(ValueError, match=r"missing field muscles\.XYZ\.T_en.*not a library muscle"):
        wj.load_params(path)


@pytest.mark.parametrize("old,new,match", [
    ("k_rfd = 0.9", "k_rfd = \"fast\"", r"muscles\.FCR\.k_rfd"),        # not a number
    ("k_rfd = 0.9", "k_rfd = -0.9", r"k_rfd"),                           # negative
    ("J = 0.0029", "J = nan", r"joint\.J"),                              # NaN
    ("l_sh = 0.45", "l_sh = 0.45\nl_shh = 1.0", r"l_shh"),              # unknown field
    ("muscles = [", "muscles = [\"XYZ\", ", r"muscles\.XYZ"),           # table missing for a listed muscle
    ("[joint]", "[joint\n", r"not a valid TOML"),                        # malformed syntax
])
def test_malformed_file_errors_name_the_field(tmp_path, p3, old, new, match):
    path = _write_and_break(tmp_path, p3, old, new)
    with pytest.raises(ValueError, match=match):
        wj.load_params(path)


def test_readme_parameter_table_is_generated():
    """README's "## Parameters" table is exactly what scripts/gen_param_table.py generates (no drift)."""
    r = subprocess.run([sys.executable, str(ROOT / "scripts" / "gen_param_table.py"), "--check"],
                       capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    readme = (ROOT / "README.md").read_text()
    assert "## Parameters" in readme
    assert wj.parameter_table_markdown() in readme


def test_retired_field_in_an_old_file_is_read_and_dropped(tmp_path):
    """k_ea_fall (read by nothing: eq. (11) multiplies it by u_a = 0) is gone; files that have it still load."""
    old = Path(__file__).parent / "data" / "true_params.toml"
    assert "k_ea_fall" in old.read_text()
    p = wj.load_params(old)
    assert "k_ea_fall" not in MUSCLE_FIELDS and not hasattr(p.muscles, "k_ea_fall")
    wj.save_params(p, tmp_path / "p.toml")
    assert "k_ea_fall" not in (tmp_path / "p.toml").read_text()
    back = wj.load_params(tmp_path / "p.toml")
    np.testing.assert_array_equal(np.asarray(back.muscles.F0), np.asarray(p.muscles.F0))
