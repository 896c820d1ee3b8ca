"""Implicit vs finite-difference stiffness on the default 101×101 map, and the one point where they differ.

Run: ``python benchmarks/check_fd_kink.py``.  Prints the largest |k_c(implicit) - k_c(fd)| over the
converged points, the points where it exceeds 1e-6 N·m/rad with their distance to the spindle slack
threshold (l_m = 1 with the default u_h = u_gamma = 0), and the finite difference at smaller steps there.
"""

import jax

jax.config.update("jax_enable_x64", True)

from wristjax.backend import prepare_cpu_backend  # noqa: E402

prepare_cpu_backend()  # before JAX starts its backend (wristjax.backend)

import numpy as np  # noqa: E402

import wristjax as wj  # noqa: E402


def main():
    p = wj.default_params()
    mi = wj.equilibrium_map(p, 101)
    mf = wj.equilibrium_map(p, 101, stiffness_method="fd", fd_step=1e-4)
    ok = np.asarray(mi.status) == 0
    d = np.abs(np.asarray(mi.k_c) - np.asarray(mf.k_c))
    big = ok & (d > 1e-6)
    print(f"converged points: {ok.sum()}; max |k_c implicit - fd(h=1e-4)| = {d[ok].max():.3g} N·m/rad; "
          f"median {np.median(d[ok]):.3g}; points above 1e-6: {big.sum()}; max elsewhere {d[ok & ~big].max():.3g}")
    for idx in zip(*np.nonzero(big), strict=True):
        lm = np.asarray(mi.l_m)[idx]
        print(f"  e_af={float(mi.e_af[idx]):.2f} e_ae={float(mi.e_ae[idx]):.2f} theta*={float(mi.theta[idx]):.5f} "
              f"l_m={np.array2string(lm, precision=7)} (min |l_m - 1| = {np.min(np.abs(lm - 1)):.2g})")
        for h in (1e-3, 1e-4, 1e-5, 1e-6):
            s = wj.stiffness(p, mi.theta[idx], mi.e_af[idx], mi.e_ae[idx], method="fd", fd_step=h)
            print(f"    fd h={h:.0e}: k_c={float(s['k_c']):.10f}   implicit {float(mi.k_c[idx]):.10f}")


if __name__ == "__main__":
    main()
