"""Plant forms of the stage (leaf module): user plants normalised to polynomials, ZOH
discretisation, plant perturbation, the state-space form of the nonlinear loop and its rest state.

Used by :mod:`pdilc_gym.stage` only; imports nothing of pdilc_gym.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np
import scipy.linalg
import scipy.signal


def _as_plant(plant: Any, ts_s: float, axis: str) -> tuple[np.ndarray, np.ndarray, bool]:
    """Normalise a user plant to (num, den, is_discrete) in descending powers of s or z.

    Accepts a ``(num, den)`` pair of coefficient sequences (continuous), or a python-control
    ``TransferFunction``/``StateSpace`` (continuous or discrete, SISO).
    """
    if isinstance(plant, tuple) and len(plant) == 2:
        num = np.atleast_1d(np.asarray(plant[0], dtype=float))
        den = np.atleast_1d(np.asarray(plant[1], dtype=float))
        discrete = False
    else:
        try:
            import control
        except ImportError as exc:  # pragma: no cover - control is a dependency
            raise TypeError("plant objects other than (num, den) need python-control") from exc
        if not isinstance(plant, (control.TransferFunction, control.StateSpace)):
            raise TypeError(
                f"plant_{axis} must be a (num, den) tuple or a python-control TransferFunction "
                f"or StateSpace, got {type(plant).__name__}"
            )
        if plant.ninputs != 1 or plant.noutputs != 1:
            raise ValueError(f"plant_{axis} must be SISO, got {plant.noutputs}x{plant.ninputs}")
        tf = control.tf(plant)
        num = np.atleast_1d(np.asarray(tf.num[0][0], dtype=float))
        den = np.atleast_1d(np.asarray(tf.den[0][0], dtype=float))
        dt = tf.dt
        discrete = dt not in (0, None)
        if discrete and dt is not True and not np.isclose(float(dt), ts_s, rtol=1e-9):
            raise ValueError(
                f"plant_{axis} is discrete with dt={dt} s but the stage samples at ts_s={ts_s} s"
            )
    if not (np.all(np.isfinite(num)) and np.all(np.isfinite(den))):
        raise ValueError(f"plant_{axis} has non-finite coefficients")
    num = np.trim_zeros(num, "f")
    den = np.trim_zeros(den, "f")
    if den.size == 0 or num.size == 0:
        raise ValueError(f"plant_{axis} has an empty numerator or denominator")
    if num.size > den.size:
        raise ValueError(f"plant_{axis} is improper (numerator degree > denominator degree)")
    if num.size == den.size:
        # a biproper plant puts an algebraic loop through the encoder and the actuator limit: the
        # sampled loop (and the compiled nonlinear loop, which has no D term) needs D = 0
        raise ValueError(
            f"plant_{axis} has direct feedthrough (numerator and denominator of equal degree, "
            f"{'discrete' if discrete else 'continuous'}); the stage needs a strictly proper plant "
            "(relative degree >= 1), e.g. add the actuator's or sensor's lag"
        )
    return num / den[0], den / den[0], discrete


def _tf2ss(num: np.ndarray, den: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``scipy.signal.tf2ss(num, den)`` of 1-D float64 polynomials (descending powers), the same arithmetic
    (controller canonical form) without the wrappers' conversions; scipy's own call for the cases it
    warns about or special-cases (a leading numerator coefficient of at most 1e-14 after normalising,
    a constant denominator, an improper or empty numerator). ``tests/test_stage.py`` compares the two
    bit for bit (a plant draw discretises, and its nonlinear loop converts, two of them per axis)."""
    den = np.trim_zeros(den, "f")
    if num.ndim != 1 or den.ndim != 1 or den.size < 2 or not 0 < num.size <= den.size:
        return scipy.signal.tf2ss(num, den)
    num, den = num / den[0], den / den[0]
    if abs(num[0]) <= 1e-14:  # scipy trims it (with a warning)
        return scipy.signal.tf2ss(num, den)
    k = den.size
    padded = np.zeros(k)
    padded[k - num.size :] = num
    a = np.zeros((k - 1, k - 1))
    a[0] = -den[1:]
    a[np.arange(1, k - 1), np.arange(k - 2)] = 1.0
    b = np.zeros((k - 1, 1))
    b[0, 0] = 1.0
    c = (padded[1:] - padded[0] * den[1:])[None, :]
    return a, b, c, padded[:1].reshape(1, 1)


def _zoh(num: np.ndarray, den: np.ndarray, ts_s: float) -> tuple[np.ndarray, np.ndarray]:
    """ZOH discretisation; returns (b, a) in powers of z^-1 aligned for lfilter (b[0] == 0).

    The operations of ``scipy.signal.cont2discrete((num, den), ts_s, method="zoh")``: ``tf2ss``, the
    matrix exponential of ``[[A, B], [0, 0]] ts_s``, then ``ss2tf``'s ``poly(Ad)`` and ``poly(Ad - Bd C)
    + (D - 1) poly(Ad)``, without the wrappers' checks around them (a perturbed plant is discretised at
    every draw; ``tests/test_stage.py`` compares the two)."""
    a, b, c, d = _tf2ss(num, den)
    n = a.shape[0]
    em = np.zeros((n + 1, n + 1))
    em[:n, :n] = a
    em[:n, n:] = b
    ms = scipy.linalg.expm(ts_s * em)[:n, :]
    a_d, b_d = ms[:, :n], ms[:, n:]
    ad = np.poly(a_d)
    bd = np.poly(a_d - np.dot(b_d, np.atleast_2d(c[0, :]))) + (d[0] - 1) * ad
    bd = np.atleast_1d(np.squeeze(bd))
    ad = np.atleast_1d(np.squeeze(ad))
    # cont2discrete returns numerator and denominator of equal length (descending powers of z),
    # which is exactly the z^-1 alignment lfilter needs; a strictly proper plant has bd[0] == 0.
    bd = np.concatenate([np.zeros(ad.size - bd.size), bd])
    bd[0] = 0.0 if abs(bd[0]) < 1e-14 * max(1.0, np.abs(bd).max()) else bd[0]
    return bd / ad[0], ad / ad[0]


def _align_discrete(num: np.ndarray, den: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Discrete (num, den) in descending powers of z -> z^-1 aligned (b, a) of equal length."""
    b = np.concatenate([np.zeros(den.size - num.size), num])
    return b / den[0], den / den[0]


def _perturb_continuous(
    num: np.ndarray, den: np.ndarray, spread: float, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Scale DC gain and pole magnitudes by independent ``1 + U(-spread, spread)`` factors."""
    zeros, poles, gain = _zpk(np.asarray(num, dtype=float).tobytes(), np.asarray(den, dtype=float).tobytes())
    new_poles = poles.astype(complex).copy()
    done = np.zeros(poles.size, dtype=bool)
    for i, p in enumerate(poles):
        if done[i]:
            continue
        factor = 1.0 + rng.uniform(-spread, spread)
        new_poles[i] = p * factor
        done[i] = True
        if abs(p.imag) > 0:
            # the conjugate partner gets the same factor, so the polynomial stays real
            c = np.conj(p)
            j = next(k for k in range(i + 1, poles.size) if not done[k] and abs(poles[k] - c) <= 1e-8 + 1e-5 * abs(c))
            new_poles[j] = np.conj(new_poles[i])
            done[j] = True
    gain_factor = 1.0 + rng.uniform(-spread, spread)
    # scipy.signal.zpk2tf(zeros, new_poles, 1.0): its polynomials of the roots (tests/test_stage.py)
    new_num = np.real(np.multiply(np.ones(1), _poly_of_roots(zeros)))
    new_den = np.real(np.atleast_1d(_poly_of_roots(new_poles)))
    # the values at s = 0: np.polyval(p, 0.0) is p[-1] but for the sign of a zero, which the branch below ignores
    dc_old = num[-1] / den[-1] if den[-1] != 0 else None
    dc_new = new_num[-1] / new_den[-1] if new_den[-1] != 0 else None
    if dc_old is None or dc_new is None or dc_new == 0:
        scale = gain * gain_factor  # integrating plant: scale the high-frequency gain instead
    else:
        scale = dc_old * gain_factor / dc_new
    return new_num * scale, new_den


def _poly_of_roots(roots: np.ndarray) -> np.ndarray:
    """The monic polynomial of the 1-D ``roots`` as ``scipy.signal.zpk2tf`` forms it (scipy's ``poly``):
    one convolution per root; real when the sorted imaginary parts equal their conjugates' (a 0-d 1.0
    for no roots)."""
    roots = np.asarray(roots)
    if roots.shape[0] == 0:
        return np.asarray(1.0, dtype=np.real(roots).dtype)
    a = np.ones((1,), dtype=roots.dtype)
    one = np.ones_like(roots[0])
    for zero in roots:
        a = np.convolve(a, np.stack((one, -zero)), mode="full")
    if np.iscomplexobj(a):
        im = np.asarray(roots, dtype=np.complex128).imag
        if np.all(np.sort(im) == np.sort(-im)):
            a = np.real(a).copy()
    return a


@functools.lru_cache(maxsize=16)
def _zpk(num_bytes: bytes, den_bytes: bytes) -> tuple[np.ndarray, np.ndarray, float]:
    """``scipy.signal.tf2zpk`` of float64 coefficients given as bytes, cached: every plant draw
    perturbs the same nominal plant (read-only arrays, so the cache cannot be altered)."""
    zeros, poles, gain = scipy.signal.tf2zpk(np.frombuffer(num_bytes), np.frombuffer(den_bytes))
    zeros.flags.writeable = False
    poles.flags.writeable = False
    return zeros, poles, gain


def _rest_state(a: np.ndarray, b: np.ndarray, c: np.ndarray, y0_mm: float, axis: str) -> tuple[np.ndarray, float]:
    """State and input of the plant at rest at output ``y0_mm``: ``x = A x + B u``, ``C x = y0``.

    One linear system (Rosenbrock's matrix at z = 1), right for integrating plants too (u = 0, x in
    the eigenspace of eigenvalue 1); singular only when the plant has a zero at z = 1 (DC gain 0),
    which cannot hold a position other than 0.
    """
    n = a.shape[0]
    if y0_mm == 0.0:
        return np.zeros(n), 0.0
    system = np.zeros((n + 1, n + 1))
    system[:n, :n] = np.eye(n) - a
    system[:n, n] = -b
    system[n, :n] = c
    rhs = np.zeros(n + 1)
    rhs[n] = y0_mm
    try:
        sol = np.linalg.solve(system, rhs)
    except np.linalg.LinAlgError:
        raise ValueError(
            f"the plant of axis {axis} has zero DC gain and cannot rest at {y0_mm} mm; "
            "start the contour at 0 on that axis or use another plant"
        ) from None
    return sol[:n], float(sol[n])


@functools.lru_cache(maxsize=64)
def _ss_cached(b: tuple, a: tuple) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    # (b, a) are z^-1 aligned with b[0] == 0: in descending powers of z the numerator is b[1:]
    num = np.trim_zeros(np.array(b), "f")
    am, bm, cm, dm = _tf2ss(num, np.array(a))
    return am, bm[:, 0], cm[0]


def _padded_ss(model: Any, order: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, C) of ``model.plant_b / model.plant_a``, zero-padded to ``order`` states."""
    a, b, c = _ss_cached(tuple(model.plant_b), tuple(model.plant_a))
    k = a.shape[0]
    if k == order:
        return a, b, c
    ap = np.zeros((order, order))
    ap[:k, :k] = a
    bp = np.zeros(order)
    bp[:k] = b
    cp = np.zeros(order)
    cp[:k] = c
    return ap, bp, cp
