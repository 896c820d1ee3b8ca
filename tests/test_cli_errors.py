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
