"""The benchmark suite's own machinery (benchmarks/__main__.py, bench_xla's flop counter): cheap checks.

The benchmarks themselves are not run here (they are timed, not tested); this checks the
pieces whose numbers the suite reports: the fitted scaling exponent, the HLO flop counter
(against XLA's own cost analysis on a loop-free function, and its trip-count handling),
discovery and the Markdown/JSON writers.
"""

import jax

jax.config.update("jax_enable_x64", True)

import json  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import benchmarks.__main__ as suite  # noqa: E402
from benchmarks.bench_xla import cpu_peak_flops, hlo_flops  # noqa: E402


def test_fit_exponent_recovers_power_law():
    x = np.array([10.0, 100.0, 1000.0, 1e4])
    assert abs(suite.fit_exponent(x, 3e-6 * x ** 1.5) - 1.5) < 1e-12
    assert suite.fit_exponent([1.0], [1.0]) is None


def _xla_flops(compiled):
    ca = compiled.cost_analysis()
    ca = ca[0] if isinstance(ca, (list, tuple)) else ca
    return ca["flops"]


def test_hlo_flop_counter_matches_xla_without_loops_and_multiplies_trip_counts():
    x = jnp.linspace(0.5, 1.5, 4096)

    def f(x):
        return jnp.sum(jnp.exp(-((x - 1.1) / 0.45) ** 2) * (x * 3.0 + 1.0) / (x + 2.0))

    c = jax.jit(f).lower(x).compile()
    mine = hlo_flops(c.as_text())
    assert abs(mine["flops"] - _xla_flops(c)) <= 0.01 * _xla_flops(c) + 2
    assert mine["transcendentals"] == 4096

    def g(x):
        return jax.lax.fori_loop(0, 7, lambda i, y: jnp.exp(-y) * y + 1.0, x)

    c = jax.jit(g).lower(x).compile()
    mine = hlo_flops(c.as_text())
    assert mine["unknown_trip_loops"] == 0
    assert mine["transcendentals"] == 7 * 4096  # XLA's own analysis counts the body once
    assert abs(mine["flops"] - 7 * 3 * 4096) <= 7 * 4


def test_cpu_peak_is_positive_and_explained():
    pk = cpu_peak_flops(64)
    assert pk["peak_flops"] > 0 and "cores" in pk["reason"]
    assert cpu_peak_flops(32)["peak_flops"] == 2 * pk["peak_flops"]


def test_discovery_and_markdown(tmp_path):
    names = suite.discover()
    assert "bench_xla" in names and "bench_opensim" in names
    res = {"machine": {"command": "python -m benchmarks --quick", "date": "d", "git_commit": "c", "cpu": "x"},
           "quick": True,
           "modules": {"bench_a": {"timings": {"w": {"compile_s": 1.0, "run_s": 2e-3, "n": 10, "per_item_s": 2e-4}},
                                   "ratios": {"r": 1234.5}, "checks": {"c": np.float64(1e-9)},
                                   "scaling": {"s": {"x": [1, 10, 100], "seconds": [1e-3, 1e-2, 1e-1],
                                                     "xlabel": "batch size"}}},
                       "bench_b": {"skipped": "no peer"}}}
    res = suite._clean(res)
    res["scaling_series"] = suite.scaling_series(res)
    assert abs(res["scaling_series"][0]["exponent"] - 1.0) < 1e-12
    md = suite.to_markdown(res)
    assert "| bench_a | r | 1.23e+03 |" in md and "skipped: no peer" in md
    json.dumps(res)  # serialisable
    figs = suite.plot_scaling(res["scaling_series"], tmp_path)
    assert len(figs) == 1 and (tmp_path / "scaling_batch.png").exists()


def test_update_readme_replaces_only_the_marked_block(tmp_path):
    p = tmp_path / "README.md"
    p.write_text("# title\n\nkept text\n")
    suite.update_readme(p, "# Benchmark results\n\nfirst\n\n## Timings\n\nx\n")
    suite.update_readme(p, "# Benchmark results\n\nsecond\n\n## Timings\n\ny\n")
    text = p.read_text()
    assert text.startswith("# title\n\nkept text\n")
    assert "second" in text and "first" not in text and text.count(suite.BEGIN) == 1
    assert "#### Timings" in text
