"""``wristjax tremor``: the tremor-suppression study (paper §III-A, Fig. 5) into ``--out``.

It writes, from a TOML study file (``--config sweeps/tremor.toml``; built-in defaults
without it):

* ``fig5/``: the three variants (and the reduced model) under the same drive and FES:
  ``trajectory_<variant>.npz/.csv``, ``metrics.csv``, ``metrics.json`` and
  ``theta.png`` (black no muscle / red full / green simplified, as in the paper);
* ``maps/``: attenuation over u_c0 (along the zero-torque curve) × tremor frequency
  for each variant: ``attenuation_map.npz``, ``attenuation_map.csv`` (long format),
  ``attenuation_vs_u_c0.png``, ``attenuation_vs_frequency.png``;
* ``mechanisms/``: the one-at-a-time switches of :func:`wristjax.tremor.mechanism_study`
  (``mechanisms.csv``);
* ``fes_tremor/``: the Fig. 3 protocol (extensor bursts at the tremor frequency,
  without and with co-contraction): ``fes_tremor.npz/.csv``, ``omega.png``;
* ``summary.txt``: the findings in words and numbers.
"""

from __future__ import annotations

import argparse
import time
import tomllib
from pathlib import Path

import jax
import numpy as np

import wristjax as wj

from .. import tremor as T
from ..io import TRAJECTORY_CSV_UNITS, read_toml, save_figure, trajectory_arrays, write_csv, write_json, write_npz
from ..plotting import VARIANT_MARKERS, VARIANT_STYLES, pyplot
from ._common import add_shared_options, load_params_from_args, progress, start_output

DEFAULT_CONFIG = {
    "drive": {"amplitude": 0.2, "frequency": 5.0},
    "fig5": {"enabled": True, "e_af": 0.2, "duration": 2.5, "t_transient": 1.0, "save_every": 5,
             "variants": ["no_muscle", "full", "simplified", "reduced"]},
    "maps": {"enabled": True, "u_c0": {"start": 0.0, "stop": 1.0, "num": 11},
             "frequencies": {"start": 3.0, "stop": 12.0, "num": 10}, "duration": 2.0,
             "t_transient": 1.0, "save_every": 10, "variants": ["full", "simplified", "reduced"],
             "batch_size": 0},
    "mechanisms": {"enabled": True, "e_af": 0.2, "duration": 2.0, "t_transient": 1.0, "save_every": 10},
    "fes_tremor": {"enabled": True, "burst_amplitude": 0.025, "pulse_width": 250e-6, "pulse_frequency": 40.0,
                   "duty": 0.5, "e_af": 0.2, "duration": 2.5, "t_transient": 1.0, "save_every": 5},
}

QUICK = {
    "fig5": {"duration": 1.5, "t_transient": 0.7},
    "maps": {"u_c0": {"start": 0.0, "stop": 1.0, "num": 3}, "frequencies": {"start": 4.0, "stop": 10.0, "num": 3},
             "duration": 1.2, "t_transient": 0.6},
    "mechanisms": {"enabled": False},
    "fes_tremor": {"enabled": False},
}


def load_config(path=None, quick: bool = False, flags=()) -> dict:
    """Study configuration: defaults, overlaid by the TOML file, then by ``quick``, then by ``flags``.

    Args:
        path: study file (TOML) or None.
        quick: the small smoke-test grids of :data:`QUICK`.
        flags: ``(section, key, value, label)`` overrides from the command line (``label`` is the
            flag named in errors, e.g. ``"--tremor-frequency"``).

    Every value is then checked (:func:`check_config`), so a bad one fails before any work.

    Raises:
        ValueError: unknown section or key (named, with the known ones), a value of the wrong type
            or out of range (naming the file and key, or the flag, and the unit).
    """
    cfg = {k: dict(v) for k, v in DEFAULT_CONFIG.items()}
    origin: dict = {}
    if path is not None:
        path = Path(path)
        user = read_toml(path, "--config: file")
        study = user.pop("study", {})
        if not isinstance(study, dict) or set(study) - {"description"}:
            raise ValueError(f"{path}: [study] takes only a free-text description = \"...\"")
        for sec, vals in user.items():
            if sec not in cfg:
                raise ValueError(f"{path}: unknown section or key {sec!r}; known sections: "
                                 f"{', '.join(['study', *cfg])}")
            if not isinstance(vals, dict):
                raise ValueError(f"{path}: [{sec}] must be a table")
            for k, v in vals.items():
                _set(cfg, origin, sec, k, v, f"{path}: {sec}.{k}")
    if quick:
        for sec, vals in QUICK.items():
            cfg[sec].update(vals)
    for sec, k, v, label in flags:
        _set(cfg, origin, sec, k, v, label)
    check_config(cfg, origin)
    return cfg


def _set(cfg, origin, sec, k, v, label):
    if sec not in cfg:
        raise ValueError(f"{label}: unknown section {sec!r}; known: {', '.join(cfg)}")
    if k not in cfg[sec]:
        raise ValueError(f"{label}: unknown key {sec}.{k}; known in [{sec}]: {', '.join(cfg[sec])}")
    ref = DEFAULT_CONFIG[sec][k]
    grid = isinstance(ref, dict)
    if (isinstance(ref, bool) != isinstance(v, bool)) or (
            isinstance(ref, (int, float)) and not isinstance(v, (int, float))) or (
            isinstance(ref, int) and not isinstance(ref, bool) and not isinstance(v, int)) or (
            isinstance(ref, list) and not isinstance(v, list)) or (
            grid and not isinstance(v, (dict, list))):
        raise ValueError(f"{label} has the wrong type ({type(v).__name__}, expected {type(ref).__name__})")
    cfg[sec][k] = v
    origin[(sec, k)] = label


_UNITS = {"amplitude": "N·m", "frequency": "Hz", "duration": "s", "t_transient": "s", "burst_amplitude": "A",
          "pulse_width": "s", "pulse_frequency": "Hz"}


def check_config(cfg: dict, origin: dict | None = None) -> None:
    """Every value of a study configuration in range; ValueError naming the key (or flag) and its unit."""
    origin = origin or {}

    def name(sec, k):
        return origin.get((sec, k), f"{sec}.{k}")

    def need(ok, sec, k, what):
        if not ok:
            u = _UNITS.get(k, "")
            v = cfg[sec][k]
            raise ValueError(f"{name(sec, k)} = {v}{(' ' + u) if u and not isinstance(v, dict) else ''} {what}")

    def fin(x):
        return isinstance(x, (int, float)) and np.isfinite(x)

    d = cfg["drive"]
    need(fin(d["amplitude"]) and d["amplitude"] >= 0, "drive", "amplitude", "must be >= 0")
    need(fin(d["frequency"]) and d["frequency"] > 0, "drive", "frequency", "must be > 0")
    for sec, c in cfg.items():
        if "duration" in c:
            need(fin(c["duration"]) and c["duration"] > 0, sec, "duration", "must be > 0")
            need(fin(c["t_transient"]) and 0 <= c["t_transient"] < c["duration"], sec, "t_transient",
                 f"must lie in [0, {sec}.duration = {c['duration']} s)")
            need(c["save_every"] >= 1, sec, "save_every", "must be an integer >= 1")
        if "e_af" in c:
            need(fin(c["e_af"]) and 0 <= c["e_af"] <= 1, sec, "e_af", "must lie in [0, 1]")
    for sec, known in (("fig5", wj.SIMULATE_VARIANTS), ("maps", T.MAP_VARIANTS)):
        bad = [v for v in cfg[sec]["variants"] if v not in known]
        need(not bad and cfg[sec]["variants"], sec, "variants", f"must be a non-empty list from {', '.join(known)}")
    m = cfg["maps"]
    for k, lo, hi, word in (("u_c0", 0.0, 1.0, "in [0, 1]"), ("frequencies", 0.0, np.inf, "> 0 Hz")):
        try:
            g = _grid(m[k], name("maps", k))
        except (ValueError, TypeError) as e:
            raise ValueError(str(e)) from None
        ok = np.all(np.isfinite(g)) and np.all(g >= lo) and np.all(g <= hi) and (k == "u_c0" or np.all(g > 0))
        need(ok, "maps", k, f"must give values {word}")
        if k == "frequencies" and ok:
            need(g.min() * (m["duration"] - m["t_transient"]) >= 1 - 1e-9, "maps", "duration",
                 f"minus maps.t_transient must hold one period of the lowest map frequency {g.min():g} Hz")
    need(m["batch_size"] >= 0, "maps", "batch_size", "must be an integer >= 0 (0: all at once)")
    f = cfg["fes_tremor"]
    need(fin(f["burst_amplitude"]) and f["burst_amplitude"] >= 0, "fes_tremor", "burst_amplitude", "must be >= 0")
    need(fin(f["pulse_frequency"]) and f["pulse_frequency"] > 0, "fes_tremor", "pulse_frequency", "must be > 0")
    need(fin(f["pulse_width"]) and 0 < f["pulse_width"] < 1.0 / f["pulse_frequency"], "fes_tremor", "pulse_width",
         "must be > 0 and shorter than the pulse period 1/pulse_frequency")
    need(fin(f["duty"]) and 0 < f["duty"] < 1, "fes_tremor", "duty", "must lie in (0, 1)")


def _grid(spec, name):
    """A grid from ``{start, stop, num}`` (inclusive linspace) or an explicit list of values."""

    if isinstance(spec, dict):
        if set(spec) != {"start", "stop", "num"} or not isinstance(spec["num"], int) or spec["num"] < 1 or not all(
                isinstance(spec[k], (int, float)) and not isinstance(spec[k], bool) for k in ("start", "stop")):
            raise ValueError(f"{name} must be {{start = ..., stop = ..., num = <int >= 1>}} or a list of values")
        return np.linspace(float(spec["start"]), float(spec["stop"]), spec["num"])
    if not isinstance(spec, list) or not spec or not all(
            isinstance(x, (int, float)) and not isinstance(x, bool) for x in spec):
        raise ValueError(f"{name} must be {{start, stop, num}} or a non-empty list of numbers")
    return np.asarray(spec, float)


def _grid_flag(text: str, flag: str):
    """``"0,0.5,1"`` (values) or ``"0:1:11"`` (start:stop:num) from a command-line flag."""
    try:
        if ":" in text:
            a, b, n = text.split(":")
            return {"start": float(a), "stop": float(b), "num": int(n)}
        return [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise ValueError(f"{flag} {text!r}: give comma-separated values (0,0.5,1) or START:STOP:NUM (0:1:11)") \
            from None


PARTS = ("fig5", "maps", "mechanisms", "fes_tremor")


def register(sub) -> None:
    p = sub.add_parser("tremor", help="tremor suppression by co-contraction: Fig. 5, attenuation maps, mechanisms",
                       description=__doc__.split("\n\n")[0] + " See sweeps/tremor.toml for the options; every one "
                       "is also reachable from flags (the named ones below, or --study SECTION.KEY=VALUE).  "
                       "Flags override the file.")
    add_shared_options(p, "results/tremor")
    p.add_argument("--config", type=Path, default=None,
                   help="study file (TOML; e.g. sweeps/tremor.toml); default: built-in defaults")
    p.add_argument("--quick", action="store_true", help="small grids and short runs (a smoke test)")
    p.add_argument("--tremor-amplitude", type=float, default=None,
                   help="tremor moment amplitude [N·m] (drive.amplitude; default 0.2)")
    p.add_argument("--tremor-frequency", type=float, default=None,
                   help="tremor frequency [Hz] of Fig. 5, the mechanisms and the FES bursts (drive.frequency; "
                        "default 5)")
    p.add_argument("--e-af", type=float, default=None,
                   help="flexor co-activation e_af in [0, 1] of Fig. 5, the mechanisms and the FES-tremor run; "
                        "e_ae is taken on the zero-torque curve (default 0.2)")
    p.add_argument("--u-c0", default=None, metavar="VALUES",
                   help="co-contraction levels of the maps along C0, in [0, 1]: 0,0.5,1 or START:STOP:NUM")
    p.add_argument("--frequencies", default=None, metavar="VALUES",
                   help="tremor frequencies of the maps [Hz]: 3,5,8 or START:STOP:NUM")
    p.add_argument("--burst-amplitude", type=float, default=None,
                   help="FES-tremor burst pulse amplitude [A] (fes_tremor.burst_amplitude; default 0.025)")
    p.add_argument("--parts", default=None,
                   help=f"comma-separated parts to run, the others off: {', '.join(PARTS)} (default: the file's)")
    p.add_argument("--study", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="any study option in TOML syntax, e.g. maps.duration=3.0 or 'fig5.variants=[\"full\"]'")
    p.set_defaults(func=run)


def _flags(args) -> list:
    """The command-line overrides as ``(section, key, value, flag)``."""
    out = []
    for flag, val in (("--tremor-amplitude", args.tremor_amplitude), ("--tremor-frequency", args.tremor_frequency)):
        if val is not None:
            out.append(("drive", flag.split("-")[-1], val, flag))
    if args.e_af is not None:
        out += [(sec, "e_af", args.e_af, "--e-af") for sec in ("fig5", "mechanisms", "fes_tremor")]
    if args.burst_amplitude is not None:
        out.append(("fes_tremor", "burst_amplitude", args.burst_amplitude, "--burst-amplitude"))
    for flag, key, text in (("--u-c0", "u_c0", args.u_c0), ("--frequencies", "frequencies", args.frequencies)):
        if text is not None:
            out.append(("maps", key, _grid_flag(text, flag), flag))
    if args.parts is not None:
        parts = [x.strip() for x in args.parts.split(",") if x.strip()]
        bad = [x for x in parts if x not in PARTS]
        if bad or not parts:
            raise ValueError(f"--parts {args.parts!r}: unknown part(s) {bad}; known: {', '.join(PARTS)}")
        out += [(sec, "enabled", sec in parts, "--parts") for sec in PARTS]
    for item in args.study:
        key, sep, text = item.partition("=")
        sec, dot, k = key.strip().partition(".")
        if not sep or not dot:
            raise ValueError(f"--study {item!r}: expected SECTION.KEY=VALUE, e.g. maps.duration=3.0")
        try:
            val = tomllib.loads(f"v = {text.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            raise ValueError(f"--study {item!r}: {text!r} is not a TOML value (numbers, true/false, "
                             "[lists], {start = 0, stop = 1, num = 5})") from None
        out.append((sec, k.strip(), val, f"--study {sec}.{k.strip()}"))
    return out


def run(args: argparse.Namespace) -> int:
    cfg = load_config(args.config, args.quick, _flags(args))
    params = load_params_from_args(args)
    out = start_output(args, args.out, params)
    lines = run_study(params, out, cfg)
    print("\n".join(lines))
    return 0


def run_study(params, out: Path, cfg: dict) -> list[str]:
    """Run every enabled part of the study; returns the summary lines (also in summary.txt)."""
    pyplot()  # the one backend guard (Agg outside a notebook)


    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    A, f = float(cfg["drive"]["amplitude"]), float(cfg["drive"]["frequency"])
    lines: list[str] = []
    t0 = time.time()
    progress("tremor: zero-torque curve and k_c along it ...")
    curve = T.co_contraction_curve(params)
    lines.append(f"zero-torque curve from {curve['source']}: k_c along C0 in [{curve['k_c'].min():.3f}, "
                 f"{curve['k_c'].max():.3f}] N·m/rad")
    if cfg["fig5"]["enabled"]:
        lines += _fig5(params, out / "fig5", cfg, A, f, T, np, write_json)
    if cfg["maps"]["enabled"]:
        lines += _maps(params, out / "maps", cfg, A, curve, T, np)
    if cfg["mechanisms"]["enabled"]:
        lines += _mechanisms(params, out / "mechanisms", cfg, A, f, T, np)
    if cfg["fes_tremor"]["enabled"]:
        lines += _fes(params, out / "fes_tremor", cfg, f, T, np, jax)
    lines.append(f"tremor study written to {out}/ in {time.time() - t0:.0f} s")
    (out / "summary.txt").write_text("\n".join(lines) + "\n")
    return lines


def _fig5(params, out, cfg, A, f, T, np, write_json):
    import matplotlib.pyplot as plt  # noqa: PLC0415


    c = cfg["fig5"]
    progress(f"tremor: Fig. 5 comparison ({', '.join(c['variants'])}) ...")
    r = T.fig5_comparison(params, e_af=float(c["e_af"]), amplitude=A, frequency=f, variants=tuple(c["variants"]),
                          duration=float(c["duration"]), t_transient=float(c["t_transient"]),
                          save_every=int(c["save_every"]))
    out.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(8, 3.5))
    for v, tr in r.trajectories.items():
        arr = trajectory_arrays(tr, params.names)
        write_npz(out / f"trajectory_{v}.npz", muscles=list(params.names), **arr)
        write_csv(out / f"trajectory_{v}.csv", arr, header_comment=(
            f"wristjax tremor fig5, variant {v}; e_af={r.e_af:.6g}, e_ae={r.e_ae:.6g}; tremor {A} N·m at {f} Hz; "
            + TRAJECTORY_CSV_UNITS))
        ax.plot(arr["t"], np.degrees(arr["theta"]), lw=1.2, label=v.replace("_", " "), **VARIANT_STYLES.get(v, {}))
    ax.set_xlabel("time [s]")
    ax.set_ylabel("θ [deg] (+ flexion)")
    ax.set_title(f"Fig. 5: tremor {A} N·m at {f} Hz, e_af = {r.e_af:.3f}, e_ae = {r.e_ae:.3f} (zero-torque curve)")
    ax.legend(loc="upper right", fontsize=8)
    save_figure(fig, out / "theta.png")
    cols = {"variant_index": [], "theta_amplitude": [], "omega_amplitude": [], "theta_phase": [], "omega_phase": [],
            "theta_rms": [], "omega_rms": [], "theta_mean": [], "dominant_frequency": [], "attenuation": []}
    js = {"e_af": r.e_af, "e_ae": r.e_ae, "drive": r.drive, "k_c": r.k_c, "theta_eq": r.theta_eq,
          "t_transient": r.t_transient, "variants": {}}
    for i, (v, m) in enumerate(r.metrics.items()):
        cols["variant_index"].append(i)
        for k in m._fields:
            cols[k].append(float(getattr(m, k)))
        cols["attenuation"].append(r.attenuation[v])
        js["variants"][v] = {**{k: float(getattr(m, k)) for k in m._fields}, "attenuation": r.attenuation[v]}
    write_csv(out / "metrics.csv", cols, header_comment="variants: " + ", ".join(
        f"{i}={v}" for i, v in enumerate(r.metrics)) + "; amplitudes rad, rad/s; phases rad vs the drive; Hz")
    write_json(out / "metrics.json", js)
    lines = ["Fig. 5 comparison: " + ln for ln in r.summary_lines()]
    a = {v: float(m.theta_amplitude) for v, m in r.metrics.items()}
    if {"no_muscle", "full", "simplified"} <= set(a):
        fa = a["no_muscle"] > max(a["full"], a["simplified"])
        fb = a["simplified"] > a["full"]
        lines.append(f"  finding (a) no-muscle response largest: {'HOLDS' if fa else 'DOES NOT HOLD'}")
        lines.append(f"  finding (b) simplified attenuates less than full: {'HOLDS' if fb else 'DOES NOT HOLD'} "
                     f"(full {np.degrees(a['full']):.3f} deg vs simplified {np.degrees(a['simplified']):.3f} deg)")
    return lines


def _maps(params, out, cfg, A, curve, T, np):
    c = cfg["maps"]
    u = _grid(c["u_c0"], "maps.u_c0")
    fr = _grid(c["frequencies"], "maps.frequencies")
    bs = int(c["batch_size"]) or None
    progress(f"tremor: attenuation maps {len(u)} u_c0 x {len(fr)} frequencies x {len(c['variants'])} variants "
             f"({len(u) * len(fr) * len(c['variants']) + len(fr)} simulations) ...")
    t0 = time.time()
    m = T.attenuation_map(params, u_c0=u, frequencies=fr, amplitude=A, variants=tuple(c["variants"]),
                          duration=float(c["duration"]), t_transient=float(c["t_transient"]),
                          save_every=int(c["save_every"]), batch_size=bs, curve=curve)
    dt_run = time.time() - t0
    out.mkdir(parents=True, exist_ok=True)
    arrays = dict(u_c0=m.u_c0, frequency=m.frequency, amplitude=m.amplitude, e_af=m.e_af, e_ae=m.e_ae, k_c=m.k_c,
                  reference_theta_amplitude=m.reference.theta_amplitude,
                  reference_omega_amplitude=m.reference.omega_amplitude, variants=np.asarray(list(m.metrics)))
    for v, mm in m.metrics.items():
        for k in mm._fields:
            arrays[f"{v}_{k}"] = getattr(mm, k)
        arrays[f"{v}_attenuation"] = m.attenuation[v]
        arrays[f"{v}_ok"] = m.ok[v]
        arrays[f"{v}_status"] = m.status[v]
    write_npz(out / "attenuation_map.npz", **arrays)
    write_csv(out / "attenuation_map.csv", m.to_columns(), header_comment=(
        "variants: " + ", ".join(f"{i}={v}" for i, v in enumerate(m.metrics))
        + f"; tremor amplitude {A} N·m; attenuation = theta amplitude / no-muscle theta amplitude; "
        "amplitudes rad and rad/s; k_c N·m/rad; zero-torque curve: " + m.curve_source))
    # figures
    styles = {v: VARIANT_STYLES[v]["color"] for v in m.metrics}
    title = f"tremor {A} N·m: below 1 = attenuated, above 1 = amplified"
    picks_f = sorted({0, len(fr) // 2, len(fr) - 1})
    _attenuation_figure(m.u_c0, {v: [(m.attenuation[v][:, j], f"{v}, {fr[j]:.1f} Hz") for j in picks_f]
                                 for v in m.metrics}, styles,
                        "co-contraction level u_c0 (along the zero-torque curve)", title,
                        out / "attenuation_vs_u_c0.png")
    picks_u = sorted({0, len(u) // 2, len(u) - 1})
    _attenuation_figure(m.frequency, {v: [(m.attenuation[v][i], f"{v}, u_c0 = {u[i]:.2f}") for i in picks_u]
                                      for v in m.metrics}, styles, "tremor frequency [Hz]", title,
                        out / "attenuation_vs_frequency.png")
    n_sim = len(u) * len(fr) * len(m.metrics) + len(fr)
    lines = [f"attenuation maps: {n_sim} simulations in {dt_run:.0f} s (incl. compilation); grid u_c0 "
             f"{u.min():.2f}..{u.max():.2f} ({len(u)}), f {fr.min():.1f}..{fr.max():.1f} Hz ({len(fr)})"]
    for v in m.metrics:
        att = np.where(m.ok[v], m.attenuation[v], np.nan)
        lines.append(f"  {v:>10s}: attenuation ratio range [{np.nanmin(att):.3f}, {np.nanmax(att):.3f}], "
                     f"{int(m.ok[v].sum())}/{m.ok[v].size} points ok")
    if "full" in m.metrics and "reduced" in m.metrics:
        rel = np.abs(m.attenuation["reduced"] - m.attenuation["full"]) / m.attenuation["full"]
        lines.append(f"  reduced vs full: relative attenuation difference median {np.nanmedian(rel):.2f}, "
                     f"max {np.nanmax(rel):.2f} (reduced has no muscle damping, no reflex dynamics)")
    return lines


def _mechanisms(params, out, cfg, A, f, T, np):
    c = cfg["mechanisms"]
    progress(f"tremor: mechanism study ({len(T.DEFAULT_MECHANISMS)} cases x 3 variants) ...")
    r = T.mechanism_study(params, e_af=float(c["e_af"]), amplitude=A, frequency=f, duration=float(c["duration"]),
                          t_transient=float(c["t_transient"]), save_every=int(c["save_every"]))
    out.mkdir(parents=True, exist_ok=True)
    cols = {k: np.asarray(v, float) for k, v in r.items() if k != "label"}
    cols = {"case": np.arange(len(r["label"])), **cols}
    write_csv(out / "mechanisms.csv", cols, header_comment="cases: " + "; ".join(
        f"{i}={lab}" for i, lab in enumerate(r["label"])) + "; amplitudes rad; k_c N·m/rad; phases rad")
    lines = [f"mechanism study (tremor {A} N·m; amplitudes in deg; ratio = full / simplified amplitude):"]
    for i, lab in enumerate(r["label"]):
        ratio = r["amp_full"][i] / r["amp_simplified"][i]
        lines.append(f"  {lab:<36s} f={r['frequency'][i]:4.1f} Hz e_af={r['e_af'][i]:.2f} e_ae={r['e_ae'][i]:.3f}: "
                     f"none {np.degrees(r['amp_no_muscle'][i]):.3f}, full {np.degrees(r['amp_full'][i]):.3f}, "
                     f"simplified {np.degrees(r['amp_simplified'][i]):.3f}, full/simplified {ratio:.2f}, "
                     f"k_c full {r['k_c_full'][i]:.3f} / simplified {r['k_c_simplified'][i]:.3f}"
                     + ("" if r["ok"][i] else "  [NOT OK]"))
    return lines


def _fes(params, out, cfg, f, T, np, jax):
    import matplotlib.pyplot as plt  # noqa: PLC0415


    c = cfg["fes_tremor"]
    progress("tremor: FES-induced tremor (Fig. 3 protocol), without and with co-contraction ...")
    dur = float(c["duration"])
    pulses = T.fes_tremor_pulses(f, duration=dur + 0.1, burst_amplitude=float(c["burst_amplitude"]),
                                 pulse_width=float(c["pulse_width"]), pulse_frequency=float(c["pulse_frequency"]),
                                 duty=float(c["duty"]))
    e_af = float(c["e_af"])
    e_ae = float(wj.zero_torque_point(params, e_af)[0])
    res = {}
    for label, (a, b) in (("bursts only", (0.0, 0.0)), ("bursts + co-contraction", (e_af, e_ae))):
        inp = wj.make_inputs(params.n_muscles, e_af=a, e_ae=b, pulses=pulses)
        tr = wj.simulate(params, inp, duration=dur, variant="full", save_every=int(c["save_every"]))
        met = jax.tree.map(np.asarray, T.tremor_metrics(tr.t, tr.theta, tr.omega, f,
                                                         t_start=float(c["t_transient"])))
        res[label] = (tr, met)
    out.mkdir(parents=True, exist_ok=True)
    (tr0, m0), (tr1, m1) = res["bursts only"], res["bursts + co-contraction"]
    cols = dict(t=np.asarray(tr0.t), omega_bursts=np.asarray(tr0.omega), theta_bursts=np.asarray(tr0.theta),
                omega_cocontraction=np.asarray(tr1.omega), theta_cocontraction=np.asarray(tr1.theta))
    write_npz(out / "fes_tremor.npz", **cols, e_af=e_af, e_ae=e_ae)
    write_csv(out / "fes_tremor.csv", cols, header_comment=(
        f"Fig. 3 protocol: extensor FES bursts {c['burst_amplitude']} A at {f} Hz (duty {c['duty']}), "
        f"co-contraction e_af={e_af:.4g}, e_ae={e_ae:.4g}; s, rad/s, rad"))
    fig, ax = plt.subplots(figsize=(8, 3.5))
    ax.plot(cols["t"], cols["omega_bursts"], "k", lw=1, label="extensor bursts")
    ax.plot(cols["t"], cols["omega_cocontraction"], "r--", lw=1, label="bursts + FCR/ECR co-contraction")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("angular rate ω [rad/s]")
    ax.set_title(f"FES-induced tremor at {f} Hz (Fig. 3 protocol), full model")
    ax.legend(fontsize=8)
    save_figure(fig, out / "omega.png")
    ratio = float(m1.omega_amplitude / m0.omega_amplitude)
    return [f"FES-induced tremor (Fig. 3 protocol, {c['burst_amplitude']} A bursts at {f} Hz on the extensors): "
            f"ω amplitude {float(m0.omega_amplitude):.3f} rad/s without, {float(m1.omega_amplitude):.3f} rad/s "
            f"with co-contraction (e_af={e_af:.2f}, e_ae={e_ae:.3f}): ratio {ratio:.3f}; dominant frequency "
            f"{float(m0.dominant_frequency):.2f} Hz / {float(m1.dominant_frequency):.2f} Hz"]


def _attenuation_figure(x, series, styles, xlabel, title, path):
    """Attenuation ratio curves (up to three line styles per variant) against ``x``, saved to ``path``."""
    import matplotlib.pyplot as plt  # noqa: PLC0415


    fig, ax = plt.subplots(figsize=(6, 4))
    for v, curves in series.items():
        for (y, label), ls in zip(curves, ("-", "--", ":"), strict=False):
            ax.plot(x, y, color=styles.get(v, "k"), linestyle=ls, marker=VARIANT_MARKERS.get(v, "."), ms=4,
                    label=label)  # colour and marker: the variant; line style: the frequency / level
    ax.set_xlabel(xlabel)
    ax.set_ylabel("attenuation ratio θ / θ(no muscle)")
    ax.axhline(1.0, color="0.5", lw=0.8)
    ax.set_ylim(bottom=0)
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7)
    save_figure(fig, path)
