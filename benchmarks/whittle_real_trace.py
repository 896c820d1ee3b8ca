"""The real watch trace: load_imu -> detect_episodes -> Whittle drive fit -> spectrum check (issue 14 item 4).

Run:  ``python benchmarks/whittle_real_trace.py [variant] [max_offset_hz] [free]``  (default ``full``, 0.75 and
the no-FES default free names; ``free`` a comma-separated list, e.g. ``drive_f0,drive_half_width,drive_rms,gyro_noise,b_p``)
from the repository root, beside ``../shared/data/paradigma_ppp_watch/``; writes
``benchmarks/results/whittle_real_trace_<variant>.json`` and ``whittle_real_trace_<variant>.png``.

No FES in the recording: the muscle parameters are the defaults, J held, the wrist linearised at the rest
equilibrium with zero excitation (u_h = 0, no descending tone); free: the drive's f0, half-width, rms and the
gyroscope noise.  The flexion-extension rate is the principal axis of the 3-8 Hz band over the detected
episodes (:meth:`wristjax.ImuRecording.with_axis`).  The drive is stationary by assumption, but the
patient's peak moves between 3 and 6.5 Hz from episode to episode; the fit pools the episodes whose peak
frequency lies within ``max_offset_hz`` of the median frame peak of the frequency distribution (the
dominant tremor state), each episode one segment of the one (no-FES) condition.  Likelihood band 3-12 Hz:
the episodes keep voluntary-movement power below 3 Hz (the detector only asks that half the power be in
3-8 Hz), which a tremor drive does not model.
"""

from __future__ import annotations

import json
import sys
import time
import warnings
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

from wristjax.backend import prepare_cpu_backend  # noqa: E402

prepare_cpu_backend()  # before JAX starts its backend (wristjax.backend)


import wristjax as wj  # noqa: E402
from wristjax.inference.whittle_fit import dominant_episodes  # noqa: E402
from wristjax.plotting import plot_whittle_spectrum  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
REAL = ROOT / "data" / "paradigma_ppp_watch" / "gyroscope_0_365s.csv"
OUT = Path(__file__).resolve().parent / "results"


BAND = (3.0, 12.0)


def main(variant="full", max_offset=0.75, free=None):
    t0 = time.time()
    imu = wj.load_imu(REAL)
    eps = wj.detect_episodes(imu.t, imu.rate)
    imu = imu.with_axis("pca", spans=[(e.t_start_s, e.t_end_s) for e in eps.episodes])
    eps = wj.detect_episodes(imu.t, imu.rate)
    keep, used = dominant_episodes(eps, max_offset_hz=max_offset)
    med = used["median_frame_peak_hz"]
    segs = wj.episode_segments(keep)
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        res = wj.fit_whittle(imu, segments=segs, variant=variant, band=BAND, progress=print, free=free)
    chk = wj.spectrum_check(res, imu.t, imu.rate)
    OUT.mkdir(parents=True, exist_ok=True)
    tag = variant + ("" if free is None else "_" + "_".join(n for n in free if not n.startswith(("drive", "gyro"))))
    plot_whittle_spectrum(chk, title=f"paradigma_ppp_watch: {len(segs)} tremor episodes, variant {variant}",
                          path=OUT / f"whittle_real_trace_{tag}.png")
    out = dict(variant=variant, free=list(res.names), axis=dict(label=imu.axis.label, tremor_power_fraction=imu.axis.tremor_power_fraction),
               episodes=[dict(t_start_s=e.t_start_s, t_end_s=e.t_end_s, peak_frequency_hz=e.peak_frequency_hz,
                              rms_rad_s=e.rms_rad_s) for e in eps.episodes],
               median_frame_peak_hz=med, max_offset_hz=max_offset, band_hz=list(BAND),
               used=[dict(t_start_s=s.t_start, t_end_s=s.t_end) for s in segs], selection=used,
               n_segments=len(segs), fit=res.to_dict(), table=res.table(),
               peak_measured_hz=chk["peak_measured_hz"], peak_model_hz=chk["peak_model_hz"],
               peak_difference_hz=chk["peak_model_hz"] - chk["peak_measured_hz"],
               band_power_measured=chk["band_power_measured"], band_power_model=chk["band_power_model"],
               band_power_ratio=chk["band_power_ratio"], welch_segment_s=chk["segment_s"],
               warnings=[str(x.message) for x in w], wall_s=time.time() - t0, fit_wall_s=res.wall_time,
               first_step_s=res.first_step_time, stderr_by_method={k: dict(zip(res.names, map(float, v)))
                                                                   for k, v in res.extra["stderr_by_method"].items()})
    (OUT / f"whittle_real_trace_{tag}.json").write_text(json.dumps(out, indent=1, default=float))
    print(res.summary())
    print(res.table())
    print(json.dumps({k: out[k] for k in ("peak_measured_hz", "peak_model_hz", "band_power_ratio", "wall_s")}))


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "full", float(sys.argv[2]) if len(sys.argv) > 2 else 0.75,
         sys.argv[3].split(",") if len(sys.argv) > 3 else None)
