"""Bad input gets a ValueError that names the argument (checked before anything is traced or compiled)."""

import dataclasses
import math

import jax.numpy as jnp
import numpy as np
import pytest

import wristjax as wj


@pytest.fixture(scope="module")
def inp3():
    return wj.make_inputs(3, e_af=0.2, e_ae=0.2, M_e=wj.sinusoid(0.1, 5.0))


def _sim(p, inp, **kw):
    kw = {"duration": 0.01, **kw}
    return wj.simulate(p, inp, **kw)


# ------------------------------------------------------------------ parameters
_BAD_VALUES = [(f, v, "NaN or infinite") for f, v in
               (("F0", math.nan), ("l_sh", math.nan), ("J", math.nan), ("k_p", math.inf))] + [
    (f, v, "must be") for f, v in (("F0", -400.0), ("l0", -0.06), ("T_en", 0.0), ("J", -0.003),
                                   ("k_rfs", -1.0), ("tau_d", -0.02), ("b_p", -0.01), ("v_vm", 0.0))]


@pytest.mark.parametrize("field,value,msg", _BAD_VALUES)
def test_nan_and_out_of_range_parameters(p3, inp3, field, value, msg):
    bad = p3.replace(**{field: value})
    with pytest.raises(ValueError, match=rf"\.{field}\b.*{msg}"):
        wj.validate_params(bad)
    with pytest.raises(ValueError, match=rf"\.{field}\b"):
        _sim(bad, inp3)


def test_single_bad_muscle_entry_is_found(p3):
    F0 = np.asarray(p3.muscles.F0).copy()
    F0[1] = np.nan
    with pytest.raises(ValueError, match=r"F0"):
        wj.validate_params(p3.replace(F0=F0))


def test_other_parameter_constraints(p3):
    with pytest.raises(ValueError, match="phi_if"):
        wj.validate_params(p3.replace(phi_if=1.2))
    with pytest.raises(ValueError, match="theta_min"):
        wj.validate_params(p3.replace(theta_min=1.5))
    with pytest.raises(ValueError, match="unknown parameter name 'Fmax'"):
        p3.replace(Fmax=1.0)


def test_mismatched_parameter_shapes(p3):
    mp = dataclasses.replace(p3.muscles, F0=jnp.ones(2))
    with pytest.raises(ValueError, match=r"params\.muscles\.F0: expected trailing shape \(3,\)"):
        wj.validate_params(wj.Params(mp, p3.joint))
    mp = dataclasses.replace(p3.muscles, lmt_coef=jnp.ones((3, 5)))
    with pytest.raises(ValueError, match=r"lmt_coef"):
        wj.validate_params(wj.Params(mp, p3.joint))


def test_unknown_muscle_names(p3):
    with pytest.raises(ValueError, match=r"unknown muscle name 'FDS'"):
        wj.default_params(("FCR", "FDS"))
    with pytest.raises(ValueError, match=r"repeated"):
        wj.default_params(("FCR", "FCR"))
    with pytest.raises(ValueError, match=r"muscles"):
        wj.default_params("FCR")
    with pytest.raises(ValueError, match=r"muscle 'PL' is not in this parameter set"):
        p3.muscle_index("PL")


# ------------------------------------------------------------------ inputs
@pytest.mark.parametrize("kw,name", [
    (dict(e_af=1.5), "e_af"), (dict(e_ae=-0.1), "e_ae"), (dict(u_h=1.01), "u_h"),
    (dict(u_h=[0.1, -0.2, 0.0]), "u_h"), (dict(e_ae=wj.sinusoid(0.3, 5.0, offset=0.8)), "e_ae"),
    (dict(e_af=math.nan), "e_af"), (dict(M_e=math.nan), "M_e"),
])
def test_excitations_outside_unit_interval_or_nan(kw, name):
    with pytest.raises(ValueError, match=rf"^{name}"):
        wj.make_inputs(3, **kw)


def test_mismatched_input_shapes(p5, inp3):
    with pytest.raises(ValueError, match=r"^u_h: expected a scalar, shape \(3,\)"):
        wj.make_inputs(3, u_h=[0.1, 0.2])
    with pytest.raises(ValueError, match=r"^M_e: signal has dimension 2"):
        wj.make_inputs(3, M_e=wj.sinusoid(0.1, 5.0, dim=2))
    with pytest.raises(ValueError, match=r"inputs\.u_h has dimension 3 but params has 5 muscles"):
        _sim(p5, inp3, dt=1e-4)
    with pytest.raises(ValueError, match=r"^sampled: t must be 1-D with one entry per row"):
        wj.sampled(np.linspace(0, 1, 5), np.zeros(4))
    with pytest.raises(ValueError, match=r"^sampled: t must be strictly increasing and uniformly spaced"):
        wj.sampled([0.0, 0.1, 0.3], [0.0, 1.0, 2.0])


def test_bad_pulse_trains(p3):
    with pytest.raises(ValueError, match=r"pulses is missing 'frequency'"):
        wj.make_inputs(3, pulses=dict(amplitude=0.02, pulse_width=250e-6))
    with pytest.raises(ValueError, match=r"pulses\['amplitude'\]"):
        wj.make_inputs(3, pulses=dict(amplitude=-0.02, pulse_width=250e-6, frequency=40.0))
    with pytest.raises(ValueError, match=r"pulses\['pulse_width'\]"):
        wj.make_inputs(3, pulses=dict(amplitude=0.02, pulse_width=-1e-4, frequency=40.0))
    inp = wj.make_inputs(3, pulses=dict(amplitude=0.02, pulse_width=250e-6, frequency=500.0))
    with pytest.raises(ValueError, match=r"pulses\['frequency'\].*max_frequency"):
        _sim(p3, inp)
    inp = wj.make_inputs(3, pulses=dict(amplitude=0.02, pulse_width=0.008, frequency=150.0))
    with pytest.raises(ValueError, match=r"pulses\['pulse_width'\] must be shorter than the pulse period"):
        _sim(p3, inp)


# ------------------------------------------------------------------ simulation settings
@pytest.mark.parametrize("dt", [0.0, -2e-4, math.nan, math.inf])
def test_dt_not_positive(p3, inp3, dt):
    with pytest.raises(ValueError, match=r"^dt must be a positive number of seconds"):
        _sim(p3, inp3, dt=dt)


@pytest.mark.parametrize("dt", [0.0259, 0.05])
def test_dt_longer_than_the_shortest_delay(p3, inp3, dt):
    # any dt up to min tau_d works (the delay line is read at a fractional position); a longer one
    # would read the reflex within the step that produces it
    with pytest.raises(ValueError, match=r"^dt = .* s is longer than the shortest reflex delay"):
        _sim(p3, inp3, dt=dt)


@pytest.mark.parametrize("kw,match", [
    (dict(duration=0.0), r"^duration must be"), (dict(duration=-1.0), r"^duration must be"),
    (dict(variant="rigid"), r"^variant must be one of"), (dict(save_every=0), r"^save_every must be"),
    (dict(n_buffer=10), r"^n_buffer = 10 is shorter than the longest delay"),
    (dict(variant="reduced"), r"reduced_stiffness"),
])
def test_other_bad_settings(p3, inp3, kw, match):
    with pytest.raises(ValueError, match=match):
        _sim(p3, inp3, **kw)


def test_inputs_must_come_from_make_inputs(p3):
    with pytest.raises(ValueError, match=r"^inputs must be built with wristjax.make_inputs"):
        _sim(p3, {"u_h": 0.0})
