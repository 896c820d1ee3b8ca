"""Suite entry for the integrator study (``benchmarks/integrator_study.py``; protocol in benchmarks/README.md)."""

from __future__ import annotations


def run(quick: bool = False) -> dict:
    from benchmarks.integrator_study import run as _run  # noqa: PLC0415

    return _run(quick)
