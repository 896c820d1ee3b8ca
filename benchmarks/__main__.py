"""Run the whole benchmark suite: ``python -m benchmarks [--quick] [--only a,b] [--out DIR]``.

Discovers every ``benchmarks/bench_*.py`` module, calls its ``run(quick) -> dict``
(protocol in benchmarks/README.md) in this one process (so every ratio is measured
on the same machine in the same run), and writes

* ``<out>/latest.json``: machine, device kind, JAX version, per-module results;
* ``<out>/latest.md``: the same as Markdown tables;
* ``<out>/scaling_grid.png`` and ``<out>/scaling_batch.png``: seconds versus grid
  points / batch size on log axes, with the fitted scaling exponent of each series.

A module that raises is recorded with its error and the suite goes on.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import importlib
import json
import math
import os
import platform
import subprocess
import sys
import time
import traceback
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent


def discover() -> list[str]:
    """Names of the benchmark modules (``bench_*.py``), sorted."""
    return sorted(p.stem for p in HERE.glob("bench_*.py"))


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def machine_info() -> dict:
    """Machine, software and device description for the result header."""
    import jax
    import numpy
    import scipy

    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True,
                                timeout=10).stdout.strip()
    except Exception:  # noqa: BLE001
        commit = ""
    devs = jax.devices()
    try:
        load = os.getloadavg()
    except OSError:
        load = None
    return dict(
        date=_dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        command=" ".join(["python -m benchmarks"] + sys.argv[1:]),
        git_commit=commit,
        platform=platform.platform(),
        cpu=_cpu_model(),
        cpu_count=os.cpu_count(),
        load_average_at_start=load,
        python=platform.python_version(),
        jax=jax.__version__,
        jaxlib=getattr(jax.lib, "__version__", None) or _jaxlib_version(),
        numpy=numpy.__version__,
        scipy=scipy.__version__,
        backend=jax.default_backend(),
        device_kind=devs[0].device_kind,
        device_count=len(devs),
        x64=bool(jax.config.read("jax_enable_x64")),
    )


def _jaxlib_version():
    try:
        import jaxlib

        return jaxlib.__version__
    except Exception:  # noqa: BLE001
        return None


def _clean(obj):
    """Make a result JSON-serialisable (numpy scalars/arrays -> Python)."""
    import numpy as np

    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _clean(obj.tolist())
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return str(obj)
    if isinstance(obj, (str, int, float, bool)) or obj is None:
        return obj
    return str(obj)


def run_suite(quick: bool, only=None) -> dict:
    """Run the selected modules; returns {"machine": ..., "quick": ..., "modules": {name: result}}."""
    import jax

    from wristjax.backend import prepare_cpu_backend  # noqa: PLC0415

    prepare_cpu_backend()  # before JAX starts its backend (wristjax.backend)
    jax.config.update("jax_enable_x64", True)  # as the CLI does; modules may use float32 explicitly
    names = discover()
    if only:
        unknown = set(only) - set(names)
        if unknown:
            raise SystemExit(f"--only: unknown benchmark module(s) {sorted(unknown)}; found {names}")
        names = [n for n in names if n in only]
    out = {"machine": machine_info(), "quick": quick, "modules": {}}
    for name in names:
        print(f"[benchmarks] {name} ...", flush=True)
        t0 = time.perf_counter()
        try:
            mod = importlib.import_module(f"benchmarks.{name}")
            res = mod.run(quick=quick)
            if not isinstance(res, dict):
                res = {"error": f"run() returned {type(res).__name__}, expected dict"}
        except Exception as exc:  # noqa: BLE001
            traceback.print_exc()
            res = {"error": f"{type(exc).__name__}: {exc}"}
        res = _clean(res)
        res["wall_s"] = time.perf_counter() - t0
        out["modules"][name] = res
        status = "skipped: " + res["skipped"] if "skipped" in res else ("ERROR: " + res["error"] if "error" in res
                                                                       else "ok")
        print(f"[benchmarks] {name}: {status} ({res['wall_s']:.1f} s)", flush=True)
    return out


# ---------------------------------------------------------------------------------------
# scaling plots
# ---------------------------------------------------------------------------------------
def fit_exponent(x, y) -> float | None:
    """Least-squares slope of log(y) versus log(x) (the scaling exponent); None if < 2 points."""
    import numpy as np

    x, y = np.asarray(x, float), np.asarray(y, float)
    ok = (x > 0) & (y > 0) & np.isfinite(x) & np.isfinite(y)
    if ok.sum() < 2:
        return None
    return float(np.polyfit(np.log(x[ok]), np.log(y[ok]), 1)[0])


def _kind(xlabel: str) -> str:
    s = (xlabel or "").lower()
    return "grid" if ("grid" in s or "point" in s) else "batch"


def scaling_series(results: dict) -> list[dict]:
    """All ``scaling`` series of all modules, with their fitted exponents."""
    out = []
    for mod, res in results["modules"].items():
        for name, ser in (res.get("scaling") or {}).items():
            x, y = ser.get("x", []), ser.get("seconds", [])
            out.append(dict(module=mod, name=name, x=x, seconds=y, xlabel=ser.get("xlabel", ""),
                            kind=_kind(ser.get("xlabel", "")), exponent=fit_exponent(x, y)))
    return out


def plot_scaling(series: list[dict], out_dir: Path) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from wristjax.io import save_figure

    paths = []
    for kind, xl in (("grid", "grid points"), ("batch", "batch size")):
        ss = [s for s in series if s["kind"] == kind]
        if not ss:
            continue
        fig, ax = plt.subplots(figsize=(6.5, 4.5))
        for s in ss:
            e = s["exponent"]
            lab = f"{s['module']}: {s['name']}" + (f" (exponent {e:.2f})" if e is not None else "")
            ax.loglog(s["x"], s["seconds"], "o-", label=lab)
        ax.set(xlabel=xl, ylabel="seconds (median run, after compilation)", title=f"cost versus {xl}")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
        fig.tight_layout()
        p = out_dir / f"scaling_{kind}.png"
        save_figure(fig, p)
        plt.close(fig)
        paths.append(str(p.relative_to(ROOT)) if p.is_relative_to(ROOT) else str(p))
    return paths


# ---------------------------------------------------------------------------------------
# Markdown
# ---------------------------------------------------------------------------------------
def _fmt(v) -> str:
    if isinstance(v, bool) or v is None:
        return str(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if v == 0.0:
            return "0"
        a = abs(v)
        return f"{v:.3g}" if 1e-3 <= a < 1e5 else f"{v:.3e}"
    return str(v)


def to_markdown(results: dict) -> str:
    m = results["machine"]
    lines = ["# Benchmark results", "",
             f"Command: `{m['command']}` ({'quick' if results['quick'] else 'full'} mode), {m['date']}, "
             f"commit `{m['git_commit']}`.", "",
             "| machine | value |", "|---|---|"]
    for k in ("cpu", "cpu_count", "load_average_at_start", "platform", "backend", "device_kind", "device_count",
              "python", "jax", "jaxlib", "numpy", "scipy", "x64"):
        lines.append(f"| {k} | {_fmt(m.get(k))} |")
    lines.append("")
    lines += ["## Timings", "",
              "Run time = median of repeated calls after warm-up (each ended by `block_until_ready`); compile = "
              "first call including compilation.", "",
              "| module | workload | n | compile [s] | run [s] | per item [s] | repeats | note |",
              "|---|---|---|---|---|---|---|---|"]
    for mod, res in results["modules"].items():
        for w, t in (res.get("timings") or {}).items():
            lines.append(f"| {mod} | {w} | {_fmt(t.get('n'))} | {_fmt(t.get('compile_s'))} | {_fmt(t.get('run_s'))} "
                         f"| {_fmt(t.get('per_item_s'))} | {_fmt(t.get('repeats'))} | {t.get('note', '')} |")
    lines += ["", "## Ratios (measured in the same process)", "", "| module | ratio | value |", "|---|---|---|"]
    for mod, res in results["modules"].items():
        for k, v in (res.get("ratios") or {}).items():
            lines.append(f"| {mod} | {k} | {_fmt(v)} |")
    lines += ["", "## Checks (agreement, precision)", "", "| module | check | value |", "|---|---|---|"]
    for mod, res in results["modules"].items():
        for k, v in (res.get("checks") or {}).items():
            lines.append(f"| {mod} | {k} | {_fmt(v)} |")
    ser = results.get("scaling_series") or []
    if ser:
        lines += ["", "## Scaling", "", "| module | series | x | seconds | fitted exponent |", "|---|---|---|---|---|"]
        for s in ser:
            lines.append(f"| {s['module']} | {s['name']} | {', '.join(_fmt(x) for x in s['x'])} | "
                         f"{', '.join(_fmt(y) for y in s['seconds'])} | {_fmt(s['exponent'])} |")
    figs = list(results.get("scaling_figures") or [])
    for res in results["modules"].values():
        figs += list(res.get("figures") or [])
    if figs:
        lines += ["", "## Figures", ""] + [f"- `{f}`" for f in figs]
    lines += ["", "## Module status and notes", ""]
    for mod, res in results["modules"].items():
        st = ("skipped: " + res["skipped"]) if "skipped" in res else (("ERROR: " + res["error"]) if "error" in res
                                                                     else "ok")
        lines.append(f"- **{mod}** ({_fmt(res.get('wall_s'))} s): {st}")
        for n in res.get("notes") or []:
            lines.append(f"  - {n}")
    return "\n".join(lines) + "\n"


BEGIN, END = "<!-- latest:begin -->", "<!-- latest:end -->"
RECORDED = HERE / "recorded"  # tracked copy of a recorded run (benchmarks/results/ is git-ignored)


def record(out_dir: Path, results: dict) -> None:
    """Copy latest.json/.md and every figure of this run into ``benchmarks/recorded/``."""
    import shutil

    RECORDED.mkdir(exist_ok=True)
    figs = [Path(f) for f in results.get("scaling_figures") or []]
    for res in results["modules"].values():
        figs += [Path(f) for f in res.get("figures") or []]
    for f in [out_dir / "latest.json", out_dir / "latest.md"] + [f if f.is_absolute() else ROOT / f for f in figs]:
        if f.exists():
            shutil.copy2(f, RECORDED / f.name)


def update_readme(path: Path, md: str) -> None:
    """Replace the text between the ``latest`` markers of ``path`` (appended if absent)."""
    text = path.read_text() if path.exists() else ""
    body = md.replace("# Benchmark results", "### Latest recorded run", 1)
    body = body.replace("\n## ", "\n#### ")
    block = f"{BEGIN}\n{body}{END}"
    if BEGIN in text and END in text:
        a, b = text.index(BEGIN), text.index(END) + len(END)
        text = text[:a] + block + text[b:]
    else:
        text = text.rstrip("\n") + "\n\n" + block + "\n"
    from wristjax.io import atomic_path

    with atomic_path(path) as tmp:
        Path(tmp).write_text(text)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small sizes (about a minute per module)")
    ap.add_argument("--only", default="", help="comma-separated module names, e.g. bench_xla,bench_opensim")
    ap.add_argument("--out", default=str(HERE / "results"), help="output folder (default benchmarks/results)")
    ap.add_argument("--list", action="store_true", help="list the benchmark modules and exit")
    ap.add_argument("--readme", action="store_true",
                    help="also copy the tables into benchmarks/README.md between its 'latest' markers")
    args = ap.parse_args(argv)
    if args.list:
        print("\n".join(discover()))
        return 0
    only = [s.strip() for s in args.only.split(",") if s.strip()]
    out_dir = Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    results = run_suite(args.quick, only)
    series = scaling_series(results)
    results["scaling_series"] = series
    results["scaling_figures"] = plot_scaling(series, out_dir)
    from wristjax.io import atomic_path

    with atomic_path(out_dir / "latest.json") as tmp:
        Path(tmp).write_text(json.dumps(_clean(results), indent=2))
    with atomic_path(out_dir / "latest.md") as tmp:
        Path(tmp).write_text(to_markdown(results))
    print(f"[benchmarks] wrote {out_dir / 'latest.json'} and {out_dir / 'latest.md'}")
    if args.readme:
        record(out_dir, results)
        update_readme(HERE / "README.md", to_markdown(results))
        print(f"[benchmarks] updated {HERE / 'README.md'} and {RECORDED}")
    errors = [n for n, r in results["modules"].items() if "error" in r]
    return 1 if errors else 0


if __name__ == "__main__":
    raise SystemExit(main())
