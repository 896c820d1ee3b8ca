"""Partial and strict parameter files, --set overrides, FITTED labels (issue 16)."""

import jax
import numpy as np
import pytest

import wristjax as wj
from wristjax.params_io import apply_settings, params_toml


def _write(tmp_path, text, name="p.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def _leaves_equal(a, b):
    return all(np.array_equal(np.asarray(x), np.asarray(y)) for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b),
                                                                              strict=True))


def test_three_line_file_changes_one_parameter(tmp_path, p3):
    q = wj.load_params(_write(tmp_path, "# one change\n[joint]\nJ = 0.004\n"))
    assert float(q.joint.J) == 0.004
    assert _leaves_equal(q.replace(J=p3.joint.J), p3) and q.names == p3.names


def test_partial_muscle_table_and_muscle_list(tmp_path, p5):
    q = wj.load_params(_write(tmp_path, '[meta]\nmuscles = ["FCR", "FCU", "ECRL", "ECRB", "ECU"]\n'
                                        "[muscles.FCU]\nF0 = 500.0\n"))
    assert q.names == p5.names and q.muscles.roles == p5.muscles.roles and q.muscles.channels == p5.muscles.channels
    want = np.asarray(p5.muscles.F0).copy()
    want[1] = 500.0
    np.testing.assert_array_equal(np.asarray(q.muscles.F0), want)


def test_base_file_then_this_file(tmp_path, p3):
    wj.save_params(p3.replace(J=0.005, k_p=0.4), tmp_path / "base.toml")
    sub = tmp_path / "sub"
    sub.mkdir()
    q = wj.load_params(_write(sub, 'base = "../base.toml"\n[joint]\nk_p = 0.5\n'))
    assert float(q.joint.J) == 0.005 and float(q.joint.k_p) == 0.5
    _write(tmp_path, 'base = "b.toml"\n', "a.toml")
    _write(tmp_path, 'base = "a.toml"\n', "b.toml")
    with pytest.raises(ValueError, match="cycle"):
        wj.load_params(tmp_path / "a.toml")
    with pytest.raises(ValueError, match=r"nothere\.toml does not exist"):
        wj.load_params(_write(tmp_path, 'base = "nothere.toml"\n', "c.toml"))


@pytest.mark.parametrize("text, words", [
    ("[jiont]\nJ = 0.004\n", ["'jiont'", "known: base, meta, joint, muscles"]),
    ("J = 0.004\n", ["'J'", "top-level"]),
    ("[muscles.FCRR]\nF0 = 400.0\n", ["[muscles.FCRR]", "FCR, ECRL, ECRB", "meta.muscles"]),
    ("[joint]\nJJ = 0.004\n", ["joint.JJ", "known: J, k_p"]),
    ("[muscles.FCR]\nF00 = 400.0\n", ["muscles.FCR.F00", "known: F0, l0"]),
    ("[meta]\nmuscle = [\"FCR\"]\n", ["meta.muscle", "known: format, muscles, description"]),
    ("[meta]\nformat = \"other\"\n", ["meta.format"]),
    ("[joint]\nJ = \"heavy\"\n", ["joint.J", "must be a number"]),
    ("[muscles]\nFCR = 1.0\n", ["muscles.FCR must be a table"]),
])
def test_unknown_names_are_errors_listing_the_known_ones(tmp_path, text, words):
    path = _write(tmp_path, text)
    with pytest.raises(ValueError) as e:
        wj.load_params(path)
    msg = str(e.value)
    assert str(path) in msg
    for w in words:
        assert w in msg, (w, msg)


def test_requested_muscles_must_agree_with_the_file(tmp_path):
    path = _write(tmp_path, '[meta]\nmuscles = ["FCR", "ECRL"]\n')
    assert wj.load_params(path, muscles=("FCR", "ECRL")).names == ("FCR", "ECRL")
    assert wj.load_params(_write(tmp_path, "[joint]\nJ = 0.004\n", "q.toml"), muscles=("FCR", "ECU")).names == (
        "FCR", "ECU")
    with pytest.raises(ValueError, match="differ from the requested"):
        wj.load_params(path, muscles=("FCR", "ECRB"))


def test_set_uses_the_handle_grammar(p3):
    q = apply_settings(p3, ["J=0.005", "F0[FCR]=450", "k_rfs=0", "lmt_coef[ECRL,2]=-1e-3"])
    assert float(q.joint.J) == 0.005
    np.testing.assert_array_equal(np.asarray(q.muscles.F0), [450.0, 337.3, 252.5])
    np.testing.assert_array_equal(np.asarray(q.muscles.k_rfs), [0.0, 0.0, 0.0])
    assert float(q.muscles.lmt_coef[1, 2]) == -1e-3 and float(q.muscles.lmt_coef[0, 2]) == float(
        p3.muscles.lmt_coef[0, 2])
    # the same change through a file and through --set gives the same parameters
    assert _leaves_equal(apply_settings(p3, ["J=0.004"]), p3.replace(J=0.004))


@pytest.mark.parametrize("setting, words", [
    ("J", ["NAME=VALUE"]), ("Jx=1", ["'Jx'", "known names"]), ("F0[XX]=1", ["'XX'"]),
    ("J=heavy", ["not a number", "kg m^2"]), ("J=-1", ["J=-1", "must be > 0"]),
    ("lmt_coef[FCR]=1", ["lmt_coef[MUSCLE,k]"]),
])
def test_bad_settings_name_the_flag(p3, setting, words):
    with pytest.raises(ValueError) as e:
        apply_settings(p3, [setting], "--set")
    assert str(e.value).startswith("--set")
    for w in words:
        assert w in str(e.value), (w, str(e.value))


def test_override_shape_error_is_plain(p3):
    with pytest.raises(ValueError) as e:
        p3.replace(F0=[400.0, 300.0])
    msg = str(e.value)
    assert "F0: got 2 values" in msg and "3 muscles FCR, ECRL, ECRB" in msg and "broadcast" not in msg


def test_fitted_fields_are_labelled(p3, tmp_path):
    text = params_toml(p3, fitted=["J", "F0[FCR]", "b_p"])
    j = next(ln for ln in text.splitlines() if ln.startswith("J ="))
    assert j.endswith("kg m^2, FITTED") and "EXACT" not in j
    f0 = [ln for ln in text.splitlines() if ln.startswith("F0 =")]
    assert f0[0].endswith("FITTED") and f0[1].endswith("EXACT") and f0[2].endswith("EXACT")
    wj.save_params(p3, tmp_path / "p.toml", fitted=["J"])
    assert _leaves_equal(wj.load_params(tmp_path / "p.toml"), p3)


def test_changed_values_are_marked(p3):
    """A value that is not the library default (a --set, an edited file) does not keep a bare EXACT label."""
    lines = params_toml(apply_settings(p3, ["J=0.004", "F0[ECRL]=300"])).splitlines()
    j = next(ln for ln in lines if ln.startswith("J ="))
    assert j.endswith("EXACT default, CHANGED (default 0.0029)")
    f0 = [ln for ln in lines if ln.startswith("F0 =")]
    assert f0[0].endswith("# N, EXACT") and "CHANGED (default 337.3)" in f0[1]
    assert not any("CHANGED" in ln for ln in params_toml(p3).splitlines() if not ln.startswith("#"))
