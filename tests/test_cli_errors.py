"""What a new user hits on the command line (issue 16): one line naming the flag, exit 2, no traceback."""

import pytest

from wristjax.cli import main


@pytest.mark.parametrize("argv, words", [
    (["simulate", "--fes-amplitude", "0.02", "0.02", "--e-af", "0.3"], ["--fes-amplitude", "--e-af"]),
    (["simulate", "--tremor-frequency", "-5"], ["--tremor-frequency", "Hz"]),
    (["simulate", "--fes-amplitude", "0.02", "0.02", "--fes-width", "0"], ["--fes-width", " s "]),
    (["simulate", "--e-ae", "1.5"], ["--e-ae", "[0, 1]"]),
    (["simulate", "--duration", "0"], ["--duration"]),
    (["simulate", "--dt", "0"], ["--dt"]),
    (["simulate", "--theta0", "3"], ["--theta0", "valid range"]),
    (["simulate", "--params", "no/such/params.toml"], ["no/such/params.toml"]),
])
def test_bad_simulate_input_is_one_line_naming_the_flag(argv, words, tmp_path, capsys):
    assert main(argv + ["--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    for w in words:
        assert w in err, (w, err)
    assert not (tmp_path / "out").exists()  # validated before any work


def test_version(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0 and capsys.readouterr().out.startswith("wristjax ")


REC = "tests/data/sinusoid_simplified.csv"


def _file(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return str(p)


def _cases(tmp_path):
    """(argv, words that the one-line message must contain) for every issue-16 case."""
    jiont = _file(tmp_path, "jiont.toml", "[jiont]\nJ = 0.004\n")
    fcrr = _file(tmp_path, "fcrr.toml", "[muscles.FCRR]\nF0 = 400.0\n")
    stray = _file(tmp_path, "stray.toml", "J = 0.004\n[joint]\nk_p = 0.3\n")
    neg_f = _file(tmp_path, "tremor_neg.toml", "[drive]\nfrequency = -5.0\n")
    tr_key = _file(tmp_path, "tremor_key.toml", "[maps]\nnum = 3\n")
    tr_sec = _file(tmp_path, "tremor_sec.toml", "[mapz]\nduration = 1.0\n")
    tr_top = _file(tmp_path, "tremor_top.toml", "amplitude = 0.1\n")
    sw_shape = _file(tmp_path, "shape.toml", "[sweep]\nn = 3\n[overrides]\nF0 = [400.0, 300.0]\n")
    sw_key = _file(tmp_path, "swkey.toml", "[sweep]\nn = 3\nnn = 4\n")
    return [
        (["simulate", "--params", jiont], [jiont, "'jiont'", "known: base, meta, joint, muscles"]),
        (["simulate", "--params", fcrr], [fcrr, "[muscles.FCRR]", "meta.muscles"]),
        (["simulate", "--params", stray], [stray, "'J'", "top-level"]),
        (["tremor", "--params", jiont], [jiont, "'jiont'"]),
        (["fit", REC, "--free", "J", "--params", fcrr], [fcrr, "FCRR"]),
        (["simulate", "--fes-width", "0"], ["--fes-width", "0.0 s", "> 0"]),
        (["simulate", "--fes-width", "1e-4"], ["--fes-width", "--fes-amplitude"]),
        (["tremor", "--tremor-frequency", "-5"], ["--tremor-frequency", "Hz", "> 0"]),
        (["tremor", "--config", neg_f], [neg_f, "drive.frequency", "Hz", "> 0"]),
        (["tremor", "--config", tr_key], [tr_key, "maps.num", "known in [maps]"]),
        (["tremor", "--config", tr_sec], [tr_sec, "'mapz'", "known sections"]),
        (["tremor", "--config", tr_top], [tr_top, "'amplitude'"]),
        (["tremor", "--e-af", "1.5"], ["--e-af", "[0, 1]"]),
        (["tremor", "--u-c0", "0,2"], ["--u-c0", "[0, 1]"]),
        (["tremor", "--frequencies", "a:b"], ["--frequencies", "START:STOP:NUM"]),
        (["tremor", "--study", "maps.duration=-1"], ["--study maps.duration", " s ", "> 0"]),
        (["tremor", "--study", "fig5.colour=1"], ["--study fig5.colour", "known in [fig5]"]),
        (["tremor", "--parts", "fig6"], ["--parts", "fig5, maps"]),
        (["fit", REC, "--free", "J", "--dt", "0"], ["--dt", " s ", "> 0"]),
        (["fit", REC, "--free", "J", "--tremor-frequency", "-5"], ["--tremor-frequency", "Hz"]),
        (["fit", REC, "--free", "J", "--restarts", "0"], ["--restarts", ">= 1"]),
        (["fit", REC, "--free", "J,Jx"], ["--free J,Jx", "'Jx'"]),
        (["fit", REC, "--free", "tau_d"], ["--free tau_d", "cannot be fitted"]),
        (["fit", REC, "--free", "J", "--truth", jiont], ["--truth", jiont]),
        (["sweep", "sweeps/default.toml", "--max-chunks", "-1"], ["--max-chunks", ">= 1"]),
        (["sweep", sw_shape], [sw_shape, "F0: got 2 values", "3 muscles FCR, ECRL, ECRB"]),
        (["sweep", sw_key], [sw_key, "sweep.nn"]),
        (["simulate", "--set", "Jx=1"], ["--set 'Jx=1'", "unknown parameter name", "known names"]),
        (["simulate", "--set", "J=-1"], ["--set J=-1", "J must be > 0"]),
        (["--set", "F0[PL]=400", "tremor"], ["--set 'F0[PL]=400'", "'PL'"]),
        (["simulate", "--muscles", "FCR,FDS"], ["--muscles", "'FDS'"]),
        (["--out", "x", "simulate", "--out", "y"], ["--out", "before and after"]),
        (["impedance", "--n-u", "1"], ["--n-u", ">= 2"]),
        (["impedance", "--f-max", "-1"], ["--f-max", "Hz"]),
    ]


def test_every_issue16_case_is_one_line_before_any_work(tmp_path, capsys):
    """Each bad input: exit 2, one stderr line naming the flag / file / field, nothing on stdout, no folder."""
    for argv, words in _cases(tmp_path):
        out = tmp_path / "out"
        full = argv + (["--out", str(out)] if "--out" not in argv else [])
        assert main(full) == 2, argv
        cap = capsys.readouterr()
        err = cap.err
        assert err.count("\n") == 1 and "Traceback" not in err, (argv, err)
        assert "error: " in err, (argv, err)
        for w in words:
            assert w in err, (argv, w, err)
        assert cap.out == "", (argv, cap.out)  # no banner, no progress line: validated before any work
        assert not out.exists(), argv


def test_flags_not_python_arguments_in_messages(capsys, tmp_path):
    for argv in (["simulate", "--fes-amplitude", "0.02", "0.02", "--e-af", "0.3"],
                 ["simulate", "--fes-amplitude", "-1", "0.02"]):
        assert main(argv + ["--out", str(tmp_path / "o")]) == 2
        err = capsys.readouterr().err
        assert "--fes-amplitude" in err and "pulses[" not in err and "amplitude'" not in err, err
