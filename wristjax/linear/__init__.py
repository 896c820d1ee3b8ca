"""Exact small-signal linearisation of the wrist about a solved equilibrium (issue 13).

The model's right-hand side (:func:`wristjax.model.state_rates`) is differentiated by
forward-mode autodiff (``jax.jacfwd``) at the steady state of a solved equilibrium.  The
delayed stretch reflex is kept exact: with u_rf = g(x) the spindle output of the current
state and u_rf,k(t - τ_k) the delayed input of muscle k,

    δx' = A0 δx + Σ_k A_k δx(t - τ_k) + b δM_e,    A_k = B_d[:, k] G[k, :],

a linear delay-differential equation (B_d = ∂f/∂u_rf,del, G = ∂g/∂x), so the transfer
function from the tremor moment M_e to θ and ω is

    H(s) = C (s I - A0 - B_d diag(e^{-s τ}) G)^{-1} b.

**Kinks.**  The steady state sits exactly on kinks of the model: the force-velocity curve at
v = 0 (eccentric slope 2× the concentric one), the activation rate at e_m = a (T_act rising,
T_deact falling) and, for a slack passive spindle, the passive force at l_if = 1.  There the
small-signal response is positively homogeneous (it scales with the tremor amplitude) but not
linear, and a one-sided derivative would depend on rounding.  :func:`linearise` takes the
Jacobians at x* ± η d (d a fixed generic direction, η = 1e-7 in state units), sorts each row
into its two one-sided slopes and averages them: arithmetically (the describing-function gain
of a kink driven by a sinusoid, f = ½(c₊ + c₋) x + ½(c₊ - c₋)|x|, |x| of a sinusoid having even
harmonics only), except on the rows of a solved CE velocity (compliant tendon), where the
damping rather than its inverse is averaged (harmonic mean of the slopes).  Where the
right-hand side is smooth both are the Jacobian to O(η²).  This linearisation is within about
2 % / 1° of simulations at small amplitude (tests/test_impedance.py); the exact small-signal
fundamental including the kinks' harmonics is :func:`describing_response` (harmonic balance of
the piecewise-linear limit of the model's own right-hand side), within 0.2 % / 0.2° of
simulations at A = 1 mN·m.  The spindle threshold max(ε_if, 0) and the reflex clip max(·, 0)
are off their kinks at rest with the MODEL.md §8 convention (a slack passive spindle rests at
l_if = 1, ε_if = (l_m - 1)/φ < 0: reflex silent; a taut one has u_rf = k_rfs ε_if > 0, clip
inactive, and its dynamic term k_rfd ε̇ enters through the velocities of the current state).
A spindle that rests *near* its threshold is switched on and off by a random tremor; for a
Gaussian drive :func:`statistical_reflex` replaces its one-sided gain by Φ(z*/σ_z) of it
(statistical linearisation; smooth in the parameters where the kink average jumps).

**FES.**  Stimulation given as excitation (``e_af``/``e_ae``, as in every map) has no
pulse state; the linearisation is about the constant-excitation steady state.

**Variants.**  "full": θ, ω and per muscle e_n, a, l_m, l_if, a_if (2 + 5M states, the
reflex delay line exact); "simplified" and "no_muscle": θ, ω (the excitation and
activation states are constant there: nothing feeds back into them); "reduced": the
joint with the muscles replaced by the spring k_c (eqs. (13)-(14)), linearised about θ = 0.

**Characteristic roots** (:func:`characteristic_roots`): the infinitesimal generator of the
delay system is discretised by Chebyshev collocation on [-τ_max, 0] (Breda, Maset &
Vermiglio, SIAM J. Sci. Comput. 27 (2005) 482; the rightmost eigenvalues of the n(N+1)
matrix converge spectrally to the rightmost characteristic roots), and each of the rightmost
eigenvalues is polished by Newton's method on det Δ(s) (step 1 / tr(Δ(s)^{-1} Δ'(s))).

**Layout.**  :mod:`.system` (:class:`LinearSystem`, :func:`linearise`), :mod:`.response` (Δ(s), H(f),
:func:`statistical_reflex`, :func:`joint_impedance`), :mod:`.roots` (:func:`characteristic_roots`),
:mod:`.harmonic` (:func:`describing_response`).
"""

from .harmonic import HB_STEP, HB_TOL, describing_response
from .response import characteristic_matrix, frequency_response, joint_impedance, statistical_reflex
from .roots import ROOT_TOL, characteristic_roots
from .system import KINK_STEP, LINEAR_VARIANTS, LinearSystem, linearise

__all__ = ["LINEAR_VARIANTS", "LinearSystem", "linearise", "frequency_response", "statistical_reflex",
           "joint_impedance", "characteristic_matrix", "characteristic_roots", "describing_response", "KINK_STEP",
           "ROOT_TOL", "HB_STEP", "HB_TOL"]
