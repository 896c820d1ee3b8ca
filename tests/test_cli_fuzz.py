"""A seeded random-input smoke test of the CLI (issue 16): no traceback, no exit 0 with a non-finite output.

The CLI runs in-process through :func:`wristjax.cli.main` (one compilation per program shape, not per
case).  Cases: random flag values for ``simulate`` (tiny durations; the few valid shapes compile once
each), small mutations of a parameter file (``params --show`` and some ``simulate`` runs), of a sweep
file (real 3 x 3 sweeps), of a tremor study file and of a recording CSV.  The tremor study and the fit
themselves are stubbed (each compiles for minutes): those cases check reading and validation, up to
the point where the work would start.

Every case must end in a clean return or ``SystemExit`` with code 0, 1 (a failed fit), 2 (bad input
or a meaningless result) or 130, with no traceback on stderr; a case that exits 0 must have written
only finite numbers.
"""

from __future__ import annotations

import collections
import json
import math
import random
import tomllib
from pathlib import Path

import numpy as np
import pytest

import wristjax as wj
from wristjax.cli import main
from wristjax.commands import fit as fit_cmd
from wristjax.commands import tremor as tremor_cmd

DATA = Path(__file__).parent / "data"
SEED = 16
N_SIMULATE, N_PARAMS, N_SWEEP, N_TREMOR, N_RECORDING, N_POSITION = 120, 90, 12, 40, 40, 20

_VALUES = ["0", "-1", "nan", "inf", "-inf", "1e400", "1e-12", "abc", "", "0.5", "2", "1e6", "-0.0"]


class _StudyReached(Exception):
    """Raised by the stubbed tremor study / fit: the command got past every check."""


def _pick(rng, good, bad_p=0.35):
    return rng.choice(_VALUES) if rng.random() < bad_p else rng.choice(good)


def _simulate_case(rng, out):
    argv = ["simulate", "--duration", _pick(rng, ["0.02", "0.05"], 0.15), "--save-every",
            _pick(rng, ["5"], 0.1), "--variant", rng.choice(["no_muscle", "simplified", "full"])]
    if rng.random() < 0.6:
        argv += ["--theta0", _pick(rng, ["0.0", "0.3", "-0.5", "1.2"], 0.3)]
    for flag, good in (("--e-af", ["0.2", "0.5", "1"]), ("--e-ae", ["0.1", "0.3"]), ("--u-h", ["0", "0.1"]),
                       ("--tremor-amplitude", ["0.1", "0", "-0.2", "2"]), ("--tremor-frequency", ["5", "0", "11"]),
                       ("--dt", ["2e-4"])):
        if rng.random() < 0.3:
            argv += [flag, _pick(rng, good, 0.4)]
    if rng.random() < 0.15:
        argv += ["--fes-amplitude", _pick(rng, ["0.02", "0"], 0.3), _pick(rng, ["0.02", "0.015"], 0.3)]
        if rng.random() < 0.5:
            argv += ["--fes-width", _pick(rng, ["2.5e-4", "1e-4"], 0.5)]
        if rng.random() < 0.5:
            argv += ["--fes-frequency", _pick(rng, ["40", "20", "300"], 0.5)]
    if rng.random() < 0.2:
        argv += ["--set", rng.choice(["J", "k_p", "F0[FCR]", "k_rfs", "b_p", "Jx", "F0[PL]", "lmt_coef[FCR,1]",
                                      "theta_max", "="]) + "=" + _pick(rng, ["0.004", "0.5", "400"], 0.5)]
    if rng.random() < 0.05:
        argv += ["--muscles", rng.choice(["FCR,ECRL", "FCR,FCR", "XX", ",", "FCR,ECRL,ECRB"])]
    return argv + ["--out", str(out)]


def _mutate_lines(rng, text: str, tokens) -> str:
    lines = text.splitlines()
    i = rng.randrange(len(lines))
    kind = rng.choice(["delete", "duplicate", "value", "rename", "insert", "truncate", "header"])
    if kind == "delete":
        del lines[i]
    elif kind == "duplicate":
        lines.insert(i, lines[i])
    elif kind == "value" and "=" in lines[i]:
        key = lines[i].split("=")[0]
        lines[i] = f"{key}= {rng.choice(tokens)}"
    elif kind == "rename" and "=" in lines[i]:
        key, rest = lines[i].split("=", 1)
        lines[i] = key.strip() + rng.choice(["x", "_", "2"]) + " =" + rest
    elif kind == "insert":
        lines.insert(i, rng.choice(["stray = 1", "[jiont]", "[muscles.FCRR]", "J = 0.004", "base = \"nothere.toml\"",
                                    "[meta]", "num = 3"]))
    elif kind == "truncate":
        return text[: rng.randrange(len(text) + 1)]
    elif kind == "header":
        j = next((k for k, ln in enumerate(lines) if ln.startswith("[")), i)
        lines[j] = lines[j].replace("]", rng.choice(["x]", "", "]]"]), 1)
    return "\n".join(lines) + "\n"


_TOKENS = ["nan", "-1", "0", "\"x\"", "[1, 2]", "1e400", "true", "{a = 1}", "3", "0.5", "-0.5", "[]"]


def _finite_outputs(out: Path) -> list[str]:
    """Names of the files under ``out`` that hold a non-finite number (CSV, NPZ, JSON)."""
    bad = []
    for f in sorted(out.rglob("*")):
        if f.suffix == ".csv":
            rows = [ln for ln in f.read_text().splitlines() if ln and not ln.startswith("#")][1:]  # after the header
            if not all(math.isfinite(float(x)) for ln in rows for x in ln.split(",")):
                bad.append(f.name)
        elif f.suffix == ".npz":
            with np.load(f) as z:
                for k in z.files:
                    v = z[k]
                    if v.dtype.kind == "f" and not np.all(np.isfinite(v)):
                        bad.append(f"{f.name}:{k}")
        elif f.suffix == ".json":
            text = f.read_text()
            if "NaN" in text or "Infinity" in text:
                bad.append(f.name)
    return bad


def _run(argv, capsys):
    """(exit code or exception name, stderr, stdout) of one in-process CLI call."""
    try:
        code = main(argv)
    except SystemExit as e:
        code = e.code if isinstance(e.code, int) else 2
    except _StudyReached:
        code = "reached"
    except Exception as e:  # noqa: BLE001  (a finding: reported, not raised)
        code = f"{type(e).__name__}: {e}"
    cap = capsys.readouterr()
    return code, cap.err, cap.out


def _cases(rng, tmp: Path):
    """Yield (label, argv, out folder or None, check stdout TOML)."""
    for i in range(N_SIMULATE):
        out = tmp / f"sim{i}"
        yield "simulate flags", _simulate_case(rng, out), out, False
    base = tmp / "base_params.toml"
    wj.save_params(wj.default_params(), base)
    text = base.read_text()
    for i in range(N_PARAMS):
        path = tmp / f"p{i}.toml"
        path.write_text(_mutate_lines(rng, text if rng.random() < 0.7 else "[joint]\nJ = 0.004\n", _TOKENS))
        if i % 6 == 0:  # a small partial file with one odd value, run for real
            field = rng.choice(["[joint]\nJ", "[joint]\nk_p", "[joint]\nb_p", "[muscles.FCR]\nk_rfs",
                                "[muscles.ECRL]\nF0", "[muscles.ECRB]\neps0_se", "[joint]\npronation"])
            path.write_text(f"{field} = {rng.choice(['0.5', '3', '-0.5', '0', '1e-6', '50', 'nan', '0.01'])}\n")
            out = tmp / f"psim{i}"
            yield "params file (simulate)", ["simulate", "--params", str(path), "--variant", "no_muscle",
                                             "--duration", "0.02", "--theta0", "0", "--out", str(out)], out, False
        else:
            yield "params file", ["params", "--params", str(path), "--show"], None, True
    sweep = "[sweep]\nname = \"fz\"\nn = 3\nvariant = \"simplified\"\nchunk_rows = 3\n[curve]\nn = 5\n" \
            "[overrides]\nk_rfs = 18.0\n[outputs]\nfigures = false\n"
    for i in range(N_SWEEP):
        path = tmp / f"s{i}.toml"
        path.write_text(_mutate_lines(rng, sweep, _TOKENS) if i else sweep)
        out = tmp / f"sw{i}"
        yield "sweep file", ["sweep", str(path), "--out", str(out)], out, False
    tremor = (DATA.parent.parent / "sweeps" / "tremor.toml").read_text()
    for i in range(N_TREMOR):
        path = tmp / f"t{i}.toml"
        path.write_text(_mutate_lines(rng, tremor, _TOKENS))
        flags = rng.choice([[], ["--tremor-frequency", _pick(rng, ["5"], 0.6)], ["--u-c0", rng.choice(
            ["0,0.5", "0:1:3", "1:0:0", "a", "0,,1", "2"])], ["--study", rng.choice(
                ["maps.duration=0.5", "fig5.variants=[]", "drive.amplitude=-1", "x.y=1", "maps.u_c0={a=1}",
                 "fig5.save_every=0", "fes_tremor.duty=1"])]])
        yield "tremor file", ["tremor", "--config", str(path), *flags, "--out", str(tmp / f"tr{i}")], None, False
    rec = (DATA / "sinusoid_simplified.csv").read_text()
    for i in range(N_RECORDING):
        path = tmp / f"r{i}.csv"
        path.write_text(_mutate_lines(rng, rec, ["nan", "abc", "", "1e400", "-1", "0", "0.01,0.02"]))
        yield "recording CSV", ["fit", str(path), "--free", rng.choice(["b_p", "J,bias", "Jx", "F0[*]"]),
                                "--variant", "simplified", "--out", str(tmp / f"f{i}")], None, False
    opts = [["--float32"], ["--set", "J=0.004"], ["--muscles", "FCR,ECRL"], ["--params", str(base)],
            ["--out", str(tmp / "pos")], ["--set", "k_rfs=nan"]]
    for _ in range(N_POSITION):
        pre, post = [], []
        for o in rng.sample(opts, 3):
            (pre if rng.random() < 0.5 else post).extend(o)
        yield "shared option positions", pre + ["params", "--show"] + post, None, True


@pytest.mark.slow
def test_cli_fuzz(tmp_path, capsys, monkeypatch):
    def stub(*a, **k):
        raise _StudyReached

    monkeypatch.setattr(tremor_cmd, "run_study", stub)
    monkeypatch.setattr(fit_cmd, "fit", stub)
    monkeypatch.chdir(tmp_path)
    rng = random.Random(SEED)
    findings, codes, samples = [], collections.Counter(), collections.defaultdict(list)
    n = 0
    for label, argv, out, toml_out in _cases(rng, tmp_path):
        n += 1
        code, err, stdout = _run(argv, capsys)
        codes[(label, code if isinstance(code, int) or code == "reached" else "EXCEPTION")] += 1
        if code == 2 and len(samples[label]) < 3:
            samples[label].append(err.strip().splitlines()[-1][:200] if err.strip() else "")
        if not (code in (0, 1, 2, 130, "reached")) or "Traceback" in err:
            findings.append((argv, code, err[-500:]))
        elif code == 2 and err.count("\n") != 1 and "usage:" not in err:
            findings.append((argv, "not one line", err[-500:]))
        elif code == 0 and out is not None and out.exists():
            bad = _finite_outputs(out)
            if bad:
                findings.append((argv, "exit 0 with non-finite output", bad))
        elif code == 0 and toml_out:
            vals = _numbers(stdout)
            if not all(math.isfinite(v) for v in vals):
                findings.append((argv, "exit 0 with non-finite parameters", stdout[-300:]))
    summary = {f"{k[0]} -> {k[1]}": v for k, v in sorted(codes.items(), key=str)}
    print(f"\nCLI fuzz: {n} cases (seed {SEED})\n" + json.dumps(summary, indent=1) + "\nsample messages:\n"
          + json.dumps(samples, indent=1, ensure_ascii=False))
    assert n >= 300
    assert not findings, "\n".join(map(str, findings))


def _numbers(toml_text: str) -> list[float]:
    out = []

    def walk(x):
        if isinstance(x, dict):
            for v in x.values():
                walk(v)
        elif isinstance(x, list):
            for v in x:
                walk(v)
        elif isinstance(x, float):
            out.append(x)

    walk(tomllib.loads(toml_text))
    return out
