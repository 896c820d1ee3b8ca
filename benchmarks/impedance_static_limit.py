"""The f -> 0 limit of the small-signal impedance against the static total stiffness along C0 (issue 13).

Run: ``python -m benchmarks.impedance_static_limit`` (about 2 min on the 2-core CPU); writes
``benchmarks/results/impedance_static_limit.md``.

At 16 points of the zero-torque curve (u_c0 = 0, 0.01, ..., 0.12, 0.3, 0.6, 1), full model: the
relative difference between 1/|H(f)| and the static k_total of ``solve_equilibrium`` (an exact
derivative) for the kink-exact response (:func:`wristjax.describing_response`, default 12 Newton
steps, at f = 1 mHz and 0.1 mHz, with its fixed-point residual and ``converged`` flag) and for the
averaged linearisation (:func:`wristjax.frequency_response` at f = 0).
"""

from __future__ import annotations

from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

from wristjax.backend import prepare_cpu_backend  # noqa: E402

prepare_cpu_backend()  # before JAX starts its backend (wristjax.backend)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import wristjax as wj  # noqa: E402
from wristjax import linear as L  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results"
FREQS = (1e-3, 1e-4)


def main() -> None:
    p = wj.default_params()
    u = jnp.concatenate([jnp.linspace(0.0, 0.12, 13), jnp.array([0.3, 0.6, 1.0])])
    ef, ee = wj.f0(wj.zero_torque_curve(p), u)
    lin = L.linearise(p, ef, ee, variant="full")
    k = np.asarray(lin.k_static)
    hb = L.describing_response(p, lin, jnp.array(FREQS), variant="full")
    z = 1.0 / np.abs(np.asarray(hb["theta"]))
    res, conv = np.asarray(hb["residual"]), np.asarray(hb["converged"])
    z0 = 1.0 / np.real(np.asarray(L.frequency_response(lin, jnp.array([0.0]))["theta"])[:, 0])
    lines = ["# f -> 0 limit of the small-signal impedance against k_total (full model, along C0)", "",
             "Produced by `python -m benchmarks.impedance_static_limit` (protocol in its docstring).", "",
             "| u_c0 | k_total [N·m/rad] | " + " | ".join(
                 f"kink-exact at {f * 1e3:g} mHz: 1/abs(H)/k - 1 (residual, converged)" for f in FREQS)
             + " | averaged Jacobian at 0 Hz: 1/H/k - 1 |", "|---|---|" + "---|" * (len(FREQS) + 1)]
    for i in range(u.size):
        cells = [f"{z[i, j] / k[i] - 1:+.1e} ({res[i, j]:.1e}, {'yes' if conv[i, j] else 'NO'})"
                 for j in range(len(FREQS))]
        lines.append(f"| {float(u[i]):.2f} | {k[i]:.4f} | " + " | ".join(cells) + f" | {z0[i] / k[i] - 1:+.1e} |")
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "impedance_static_limit.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
