"""The learning-law protocol, the law registry and the pieces the PID-type laws share.

A learning law maps the last trial's feedforward and measured errors to the next feedforward,
batched over a leading axis with per-member gains:

.. math:: u_{j+1} = Q\\,[\\,u_j + \\Delta u_j\\,].

Every law is a frozen dataclass subclassing :class:`LearningLaw` and registered by name with
:func:`register_law`; ``LearningLaw("name", ...)`` builds the registered law of that name, so a
new law is one module (plus its tests) and nothing else in the package names it. What a law
provides (the protocol):

==========================  ===================================================================
``name``                    registry key (a dataclass field whose default is the law's name)
``gain_names``              names of its gains, in action order (class attribute)
``uses_position_domain``    True if a learning error is taken against the measured master
                            position (the contour must then give y as a function of x)
``kernel_code``             the compiled update kernel's code for it (:mod:`pdilc_gym._kernels`),
                            or None: :class:`pdilc_gym.ilc.ILCBatch` then runs the numpy path
``check_contour(c)``        raise ``ValueError`` if the law cannot learn on contour ``c``
``errors(c, measured)``     the errors it learns from, (B, 2, N) [mm]
``increment(...)``          Delta u before the Q-filter, (B, 2, N) [V]
``lifted_learning(...)``    its learning operator over one trial (:class:`LiftedLearning`), for
                            the lifted analysis of :mod:`pdilc_gym.lifted`
``learning_response(...)``  its time-invariant learning filter L(z) per axis (frequency check)
==========================  ===================================================================

The lifted and frequency-domain methods are optional (the base raises ``NotImplementedError``
naming the law).

>>> sorted(law_names())
['ccilc', 'pdilc', 'tdilc']
>>> type(LearningLaw("tdilc")).__name__
'TDILC'
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import ClassVar, Protocol, runtime_checkable

import numpy as np

from pdilc_gym._kernels import LAW_CCILC_CIRCULAR, LAW_CCILC_TANGENT, LAW_PDILC, LAW_TDILC
from pdilc_gym._overrides import defined_below, definer

__all__ = [
    "AXIS_GAINS", "DEFAULT_DX_FLOOR_MM", "DEFAULT_LEAD_SAMPLES", "LawProtocol", "LearningLaw", "PIDTypeLaw", "LiftedLearning",
    "PIDLearning",
    "ContourCoupling", "Shift", "register_law", "unregister_law", "get_law", "law_class", "law_names",
    "pid_learning_coefficients", "shifted", "pid_update",
]

#: PID learning gains of the two axes, in action order.
AXIS_GAINS = ("kp_x", "ki_x", "kd_x", "kp_y", "ki_y", "kd_y")

#: Floor on the master's per-sample increment |dx| [mm] in the position-domain law (D6): 2 µm per
#: sample (0.4 mm/s at Ts = 5 ms, about 5 % of the master's peak speed on the paper contours).
#: It bounds the kd/dx term while the master is at rest (start, corners, end).
DEFAULT_DX_FLOOR_MM = 2e-3

#: Default learning lead lambda [samples] (D5): 1, the relative degree of the sampled plant (its
#: first Markov parameter is 0), the smallest lead whose learning acts on the error it caused.
DEFAULT_LEAD_SAMPLES = 1

_REGISTRY: dict[str, type[LearningLaw]] = {}


# ------------------------------------------------------------------------------------ registry
def register_law(cls: type[LearningLaw], *, replace: bool = False) -> type[LearningLaw]:
    """Register a :class:`LearningLaw` subclass under its ``name`` (usable as a class decorator).

    Parameters
    ----------
    cls : type
        A frozen dataclass subclassing :class:`LearningLaw`; the default of its ``name`` field is
        the registry key, ``gain_names`` a tuple of str.
    replace : bool
        Allow replacing a law registered under the same name.

    Returns
    -------
    The class, unchanged.
    """
    if not (isinstance(cls, type) and issubclass(cls, LearningLaw)) or cls is LearningLaw:
        raise TypeError(f"register_law needs a subclass of LearningLaw, got {cls!r}")
    name = _default_name(cls)
    if not (isinstance(name, str) and name):
        raise TypeError(f"{cls.__name__} needs a non-empty default for its 'name' field")
    names = cls.gain_names
    if not (isinstance(names, tuple) and all(isinstance(n, str) for n in names) and len(set(names)) == len(names)):
        raise TypeError(f"{cls.__name__}.gain_names must be a tuple of distinct str, got {names!r}")
    own = vars(cls).get("name")
    if isinstance(own, str) and own != name:  # a class attribute the dataclass machinery never saw
        raise TypeError(f"{cls.__name__} sets name = {own!r} but is not a dataclass (its field default is still "
                        f"{name!r}): decorate it with @dataclass(frozen=True)")
    if name in _REGISTRY and _REGISTRY[name] is not cls and "name" not in vars(cls) and issubclass(cls, _REGISTRY[name]):
        raise TypeError(f"{cls.__name__} inherits the name {name!r} of {_REGISTRY[name].__name__}: give it its own, "
                        "name: str = '<its name>'")
    code = getattr(cls, "kernel_code", None)
    if isinstance(code, bool) or not isinstance(code, int):
        code = None  # (CCILC's depends on its coupling: a property)
    if code is not None and (code not in KERNEL_GAINS or KERNEL_GAINS[code] != len(names)):
        raise ValueError(f"{cls.__name__}.kernel_code={code!r}: the compiled update kernels are "
                         f"{', '.join(f'{c} ({n} gains)' for c, n in KERNEL_GAINS.items())}, and {cls.__name__} has "
                         f"{len(names)} gains; set kernel_code = None for its numpy update")
    if name in _REGISTRY and _REGISTRY[name] is not cls and not replace:
        raise ValueError(f"a law named {name!r} is already registered ({_REGISTRY[name].__name__}); "
                         "pass replace=True to replace it")
    _REGISTRY[name] = cls
    return cls


#: The methods a law's numbers come from: a class below the one that gives its ``kernel_code`` (or its
#: ``lifted_learning``) and that defines one of these changes the law that code (or operator) was written for.
_UPDATE_METHODS = ("errors", "increment", "_y_coefficients", "_extra_increment", "_step_hook")
_LIFTED_METHODS = ("lifted_learning", "_lifted_y", "_lifted_coupling")
_FREQUENCY_METHODS = ("learning_response", "_frequency_step")

#: Gains each compiled update kernel reads, by ``kernel_code`` (:mod:`pdilc_gym._kernels`): the axes' PID gains,
#: and for CCILC (both couplings) its two coupling gains after them.
KERNEL_GAINS = {LAW_PDILC: len(AXIS_GAINS), LAW_TDILC: len(AXIS_GAINS), LAW_CCILC_TANGENT: len(AXIS_GAINS) + 2,
                LAW_CCILC_CIRCULAR: len(AXIS_GAINS) + 2}


def compiled_update_code(law) -> int | None:
    """The law's ``kernel_code`` if the compiled update kernel computes its update, else None: a subclass that
    changes the update (:data:`_UPDATE_METHODS`) below the class giving the code runs its numpy update (a
    TDILC subclass with its own ``increment`` ran as TDILC on the compiled backend: a new-user trial)."""
    code = getattr(law, "kernel_code", None)
    if code is None or defined_below(type(law), ("kernel_code",), _UPDATE_METHODS):
        return None
    return code


def check_lifted(law) -> None:
    """Refuse the lifted analysis of a law whose update a subclass changed (:data:`_UPDATE_METHODS`, its learning
    errors included) below the class its lifted operator comes from (it would be the parent's operator), naming
    what to define."""
    _check_analysis(law, _LIFTED_METHODS, "lifted_learning", "lifted operator")


def check_frequency(law) -> None:
    """:func:`check_lifted` for the frequency check: the law's ``learning_response`` must be its own update's
    (``_extra_increment``, CCILC's time-varying contour term, is outside the check by its definition)."""
    _check_analysis(law, _FREQUENCY_METHODS, "learning_response", "learning filter",
                    tuple(m for m in _UPDATE_METHODS if m != "_extra_increment"))


def _check_analysis(law, methods: tuple[str, ...], method: str, what: str,
                    update_methods: tuple[str, ...] = _UPDATE_METHODS) -> None:
    changed = defined_below(type(law), methods, update_methods)  # below the analysis' last change
    if changed:
        owner = definer(type(law), (method,))
        # the base class's method only refuses: it has no operator that the law would get instead of its own
        why = (f", which has no {what} of its own" if owner is LearningLaw else f": its {what} would be that law's")
        raise NotImplementedError(f"law {law.name!r} changes its update ({', '.join(changed)}) but inherits "
                                  f"{method} from {owner.__name__}{why}; define {method} for it")


def check_coupling(law: str, coupling: str) -> None:
    """Refuse a ``coupling`` other than the default for a registered law it does not change
    (:attr:`LearningLaw.uses_coupling`): accepted, it had no effect (the envs' and ``run_ilc``'s check)."""
    if coupling != "tangent" and not law_class(law).uses_coupling:
        raise ValueError(f"coupling={coupling!r} sets CCILC's coupling gains; law={law!r} has none")


def unregister_law(name: str) -> None:
    """Remove a registered law (for tests and plug-ins); unknown names raise ``ValueError``."""
    law_class(name)
    del _REGISTRY[name]


def law_names() -> tuple[str, ...]:
    """Names of the registered laws, in registration order."""
    return tuple(_REGISTRY)


def law_class(name: str) -> type[LearningLaw]:
    """The registered class of law ``name``; unknown names raise ``ValueError`` listing the valid ones."""
    try:
        return _REGISTRY[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown law {name!r}; valid: {', '.join(_REGISTRY)}") from None


def get_law(name: str, **options) -> LearningLaw:
    """An instance of the registered law ``name`` with ``options`` (its dataclass fields)."""
    return law_class(name)(**options)


def _default_name(cls: type) -> object:
    f = getattr(cls, "__dataclass_fields__", {}).get("name")
    return None if f is None else f.default


# ------------------------------------------------------------------------------------ shared maths
def pid_learning_coefficients(kp, ki, kd, step):
    """alpha, beta of eq. 5 / eq. 6: ``alpha = kp + step ki/2 + kd/step``, ``beta = step ki/2 - kd/step``.

    ``step`` is Ts [s] for the time-domain law and the master increment dx [mm] for the
    position-domain law. Broadcasts.

    >>> pid_learning_coefficients(1.0, 2.0, 0.0, 0.5)
    (1.5, 0.5)
    """
    return kp + 0.5 * step * ki + kd / step, 0.5 * step * ki - kd / step


def shifted(signal: np.ndarray, lead: np.ndarray | int) -> np.ndarray:
    """``signal[..., clip(k + lead)]`` along the last axis; ``lead`` scalar or shape (B,).

    >>> shifted(np.arange(5.0), 2).tolist()
    [2.0, 3.0, 4.0, 4.0, 4.0]
    """
    n = signal.shape[-1]
    lead_arr = np.asarray(lead)
    if lead_arr.ndim == 0:
        return signal[..., _shift_index(n, int(lead_arr))]
    idx = np.clip(np.arange(n)[None, :] + lead_arr[:, None], 0, n - 1)  # (B, N)
    idx = idx.reshape(idx.shape[:1] + (1,) * (signal.ndim - 2) + idx.shape[1:])
    return np.take_along_axis(signal, np.broadcast_to(idx, signal.shape), axis=-1)


@functools.lru_cache(maxsize=256)
def _shift_index(n: int, lead: int) -> np.ndarray:
    """clip(arange(n) + lead, 0, n - 1), cached (read-only)."""
    idx = np.clip(np.arange(n) + lead, 0, n - 1)
    idx.flags.writeable = False
    return idx


def pid_update(err: np.ndarray, alpha, beta, lead) -> np.ndarray:
    """``alpha e(k+lead) + beta e(k+lead-1)``, err (B, N); alpha, beta (B, 1) or (B, N)."""
    lead_arr = np.asarray(lead)
    return alpha * shifted(err, lead_arr) + beta * shifted(err, lead_arr - 1)


# ------------------------------------------------------------------------------------ lifted pieces
class Shift:
    """Clamped shift (S e)(k) = e(clip(k + lead, 0, N - 1)) and its adjoint."""

    def __init__(self, n: int, lead: int) -> None:
        self.n = n
        self.idx = np.clip(np.arange(n) + lead, 0, n - 1)

    def mv(self, v: np.ndarray) -> np.ndarray:
        return v[self.idx]

    def rmv(self, v: np.ndarray) -> np.ndarray:
        return np.bincount(self.idx, weights=v, minlength=self.n)

    def dense(self) -> np.ndarray:
        s = np.zeros((self.n, self.n))
        s[np.arange(self.n), self.idx] = 1.0
        return s


class PIDLearning:
    """``alpha(k) e(k+lead) + beta(k) e(k+lead-1)`` over one trial (the lifted form of :func:`pid_update`)."""

    def __init__(self, n: int, alpha, beta, lead: int) -> None:
        self.a = np.broadcast_to(np.asarray(alpha, dtype=float), (n,))
        self.b = np.broadcast_to(np.asarray(beta, dtype=float), (n,))
        self.s1 = Shift(n, lead)
        self.s0 = Shift(n, lead - 1)

    def mv(self, v):
        return self.a * self.s1.mv(v) + self.b * self.s0.mv(v)

    def rmv(self, v):
        return self.s1.rmv(self.a * v) + self.s0.rmv(self.b * v)

    def dense(self):
        return self.a[:, None] * self.s1.dense() + self.b[:, None] * self.s0.dense()


@dataclass
class ContourCoupling:
    """A contour-error learning term: ``eps = -cx ex + cy ey``, ``du_x -= cx_out Lc eps``, ``du_y += cy_out Lc eps``."""

    cx: np.ndarray
    cy: np.ndarray
    lc: PIDLearning
    cx_out: np.ndarray
    cy_out: np.ndarray


class LiftedLearning:
    """A law's learning operator L T over one trial: axis errors (ex, ey) to (du_x, du_y).

    ``du_x = Lx ex (- cx_out Lc eps)``, ``du_y = Ly (ey - slope ex) (+ cy_out Lc eps)``: ``slope``
    is the linearised position-domain cross term (None for none), ``coupling`` an optional
    :class:`ContourCoupling`. :mod:`pdilc_gym.lifted` builds M = Q (I - L T G) from it.
    """

    def __init__(self, lx: PIDLearning, ly: PIDLearning, slope: np.ndarray | None = None,
                 coupling: ContourCoupling | None = None) -> None:
        self.lx, self.ly, self.slope, self.coupling = lx, ly, slope, coupling

    def mv(self, ex: np.ndarray, ey: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ty = ey if self.slope is None else ey - self.slope * ex
        dx = self.lx.mv(ex)
        dy = self.ly.mv(ty)
        c = self.coupling
        if c is not None:
            lc = c.lc.mv(-c.cx * ex + c.cy * ey)
            dx = dx - c.cx_out * lc
            dy = dy + c.cy_out * lc
        return dx, dy

    def rmv(self, vx: np.ndarray, vy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Adjoint of :meth:`mv`."""
        ex = self.lx.rmv(vx)
        ty = self.ly.rmv(vy)
        ey = ty.copy()
        if self.slope is not None:
            ex = ex - self.slope * ty
        c = self.coupling
        if c is not None:
            w = c.lc.rmv(-c.cx_out * vx + c.cy_out * vy)
            ex = ex - c.cx * w
            ey = ey + c.cy * w
        return ex, ey

    def dense(self) -> np.ndarray:
        """The 2N x 2N matrix, built from dense blocks (independent of :meth:`mv`; small N)."""
        lx, ly = self.lx.dense(), self.ly.dense()
        n = lx.shape[0]
        lt = np.zeros((2 * n, 2 * n))
        lt[:n, :n] = lx
        lt[n:, n:] = ly
        if self.slope is not None:
            lt[n:, :n] = -ly @ np.diag(self.slope)
        c = self.coupling
        if c is not None:
            row = np.hstack([-np.diag(c.cx), np.diag(c.cy)])  # eps = row @ e
            col = np.vstack([-np.diag(c.cx_out), np.diag(c.cy_out)])
            lt += col @ c.lc.dense() @ row
        return lt


# ------------------------------------------------------------------------------------ the protocol
@runtime_checkable
class LawProtocol(Protocol):
    """What :class:`pdilc_gym.ilc.ILCBatch` needs of a law (registered or not, e.g. the norm-optimal one).

    ``uses_position_domain``, ``kernel_code``, ``check_contour``, ``lifted_learning`` and
    ``learning_response`` are optional: missing, they mean False, None (numpy backend), no
    contour restriction, and no lifted or frequency-domain analysis.
    """

    name: str
    gain_names: tuple[str, ...]

    def errors(self, contour, measured_mm: np.ndarray) -> np.ndarray: ...

    def increment(self, gains: np.ndarray, errors: np.ndarray, measured_mm: np.ndarray, contour,
                  lead, ts_s: float) -> np.ndarray: ...


@dataclass(frozen=True)
class LearningLaw:
    """A learning law and its fixed options; ``LearningLaw("name", ...)`` builds the registered law.

    Parameters
    ----------
    name : str
        A registered law (:func:`law_names`): ``"pdilc"``, ``"ccilc"``, ``"tdilc"`` built in.
    dx_floor_mm : float
        Floor on the master's increment in the position-domain law [mm] (``pdilc`` only).
    coupling : str
        CCILC coupling gains: ``"tangent"`` (Koren) or ``"circular"`` (Koren and Lo).

    Subclasses keep these fields (every law accepts both options, laws that do not use one ignore
    it), set the default of ``name`` to their registry key, ``gain_names`` and, where they have
    them, ``kernel_code``, ``uses_position_domain`` and ``uses_coupling``, and implement :meth:`increment`.
    """

    name: str = "pdilc"
    dx_floor_mm: float = DEFAULT_DX_FLOOR_MM
    coupling: str = "tangent"

    gain_names: ClassVar[tuple[str, ...]] = ()
    uses_position_domain: ClassVar[bool] = False
    uses_coupling: ClassVar[bool] = False  #: whether ``coupling`` changes it (the envs refuse another for the rest)
    kernel_code: ClassVar[int | None] = None

    def __new__(cls, *args, **kwargs):
        if cls is LearningLaw:
            cls = law_class(args[0] if args else kwargs.get("name", "pdilc"))
        return object.__new__(cls)

    def __post_init__(self) -> None:
        own = _default_name(type(self))
        if self.name != own:
            raise ValueError(f"{type(self).__name__} is the law {own!r}, got name={self.name!r}")
        if not (isinstance(self.dx_floor_mm, (int, float, np.floating)) and np.isfinite(self.dx_floor_mm)
                and self.dx_floor_mm > 0):
            raise ValueError(f"dx_floor_mm must be a positive length in mm, got {self.dx_floor_mm!r}")
        if self.coupling not in ("tangent", "circular"):
            raise ValueError(f"coupling must be 'tangent' or 'circular', got {self.coupling!r}")

    @property
    def n_gains(self) -> int:
        """Number of gains."""
        return len(self.gain_names)

    def check_contour(self, contour) -> None:
        """Raise ``ValueError`` if this law cannot learn on ``contour`` (position-domain laws need y(x))."""
        if self.uses_position_domain and not contour.is_function_of_x:
            contour.y_ref_of_x_mm(contour.x_mm)  # raises the contour's own clear error

    def errors(self, contour, measured_mm: np.ndarray) -> np.ndarray:
        """The errors the law learns from, shape (B, 2, N) [mm]: ``reference - measured`` per axis."""
        ref = np.stack([contour.x_mm, contour.y_mm])
        return ref - measured_mm

    def increment(self, gains: np.ndarray, errors: np.ndarray, measured_mm: np.ndarray, contour,
                  lead: np.ndarray | int, ts_s: float) -> np.ndarray:
        """Delta u before the Q-filter, shape (B, 2, N) [V].

        Parameters
        ----------
        gains : ndarray, shape (B, n_gains)
            Per-member gains in :attr:`gain_names` order.
        errors : ndarray, shape (B, 2, N)
            From :meth:`errors` [mm].
        measured_mm : ndarray, shape (B, 2, N)
            Measured positions of the last trial (for dx of the position-domain law).
        contour : Contour
            The reference (tangent and curvature for CCILC).
        lead : int or ndarray (B,)
            Lead lambda in samples.
        ts_s : float
            Sample time [s].
        """
        raise NotImplementedError(f"law {self.name!r} does not implement increment()")

    def lifted_learning(self, contour, gains: np.ndarray, lead: int, ts_s: float) -> LiftedLearning:
        """The learning operator L T over one trial of ``contour`` (gains in :attr:`gain_names` order)."""
        raise NotImplementedError(f"law {self.name!r} has no lifted operator (lifted analysis unavailable)")

    def learning_response(self, gains: np.ndarray, axis: int, z: np.ndarray, lead: int, ts_s: float,
                          contour=None) -> np.ndarray:
        """The time-invariant learning filter L(z) of ``axis`` (0 x, 1 y) on the points ``z``."""
        raise NotImplementedError(f"law {self.name!r} has no frequency-domain learning filter")


@dataclass(frozen=True)
class PIDTypeLaw(LearningLaw):
    """Base of the PID-type laws: eq. 5 on each axis with the axis errors (the TDILC update).

    Subclasses change the y axis' coefficients (:meth:`_y_coefficients`, :meth:`_step_hook`) or
    add terms (:meth:`_extra_increment`, :meth:`_lifted_coupling`).
    """

    gain_names: ClassVar[tuple[str, ...]] = AXIS_GAINS

    def increment(self, gains, errors, measured_mm, contour, lead, ts_s):
        g = np.asarray(gains, dtype=float)
        kp_x, ki_x, kd_x = g[:, 0:1], g[:, 1:2], g[:, 2:3]
        du = np.empty_like(errors)
        ax, bx = pid_learning_coefficients(kp_x, ki_x, kd_x, ts_s)
        du[:, 0] = pid_update(errors[:, 0], ax, bx, lead)
        ay, by = self._y_coefficients(g, measured_mm, lead, ts_s)
        du[:, 1] = pid_update(errors[:, 1], ay, by, lead)
        self._extra_increment(du, g, errors, contour, lead, ts_s)
        return du

    def _y_coefficients(self, g, measured_mm, lead, ts_s):
        """alpha_y, beta_y, (B, 1) or (B, N)."""
        return pid_learning_coefficients(g[:, 3:4], g[:, 4:5], g[:, 5:6], ts_s)

    def _extra_increment(self, du, g, errors, contour, lead, ts_s) -> None:
        """Add further learning terms to ``du`` in place (none here)."""

    def lifted_learning(self, contour, gains, lead, ts_s):
        g = np.asarray(gains, dtype=float)
        n = contour.n_samples
        lead = int(lead)
        ax, bx = pid_learning_coefficients(g[0], g[1], g[2], ts_s)
        ay, by, slope = self._lifted_y(contour, g, lead, ts_s)
        return LiftedLearning(PIDLearning(n, ax, bx, lead), PIDLearning(n, ay, by, lead), slope,
                              self._lifted_coupling(contour, g, lead, ts_s))

    def _lifted_y(self, contour, g, lead, ts_s):
        """alpha_y, beta_y and the cross-term slope (None) of the lifted y learning."""
        ay, by = pid_learning_coefficients(g[3], g[4], g[5], ts_s)
        return ay, by, None

    def _lifted_coupling(self, contour, g, lead, ts_s) -> ContourCoupling | None:
        return None

    def learning_response(self, gains, axis, z, lead, ts_s, contour=None):
        g = np.asarray(gains, dtype=float)
        kp, ki, kd = g[3 * axis: 3 * axis + 3]
        alpha, beta = pid_learning_coefficients(kp, ki, kd, self._frequency_step(axis, contour, ts_s))
        return alpha * z**lead + beta * z ** (lead - 1)

    def _frequency_step(self, axis: int, contour, ts_s: float) -> float:
        """The step of eq. 5 / 6 on ``axis`` for the frequency check (Ts here)."""
        return ts_s
