"""Adding a law is one module: a toy P-type law registered from this file alone runs everywhere."""

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import pytest

from pdilc_gym.contours import make_contour
from pdilc_gym.ilc import ILCBatch, run_ilc
from pdilc_gym.laws import (
    LAWS,
    LearningLaw,
    gain_names,
    get_law,
    law_class,
    law_names,
    register_law,
    shifted,
    unregister_law,
)
from pdilc_gym.qfilters import QFilter
from pdilc_gym.stage import Stage

FIXED_GAIN = 0.2  # [V/mm]


@dataclass(frozen=True)
class FixedPType(LearningLaw):
    """du(k) = 0.2 e(k + lead) on each axis: no tunable gains."""

    name: str = "toy-fixed-p"
    gain_names: ClassVar[tuple[str, ...]] = ()

    def increment(self, gains, errors, measured_mm, contour, lead, ts_s):
        return FIXED_GAIN * shifted(errors, lead)


@pytest.fixture
def toy():
    register_law(FixedPType)
    try:
        yield FixedPType
    finally:
        unregister_law("toy-fixed-p")


def test_registry_lists_builtins_and_builds_them():
    assert LAWS == ("pdilc", "ccilc", "tdilc")
    assert law_names()[:3] == LAWS
    for name in LAWS:
        law = get_law(name)
        assert isinstance(law, LearningLaw) and law.name == name and law_class(name) is type(law)
        assert law.n_gains == len(gain_names(name)) and law.kernel_code is not None
    assert get_law("ccilc", coupling="circular").kernel_code != get_law("ccilc").kernel_code
    assert [get_law(n).uses_position_domain for n in LAWS] == [True, False, False]
    with pytest.raises(ValueError, match="unknown law 'nope'; valid: pdilc, ccilc, tdilc"):
        get_law("nope")
    with pytest.raises(ValueError, match="is the law 'tdilc'"):
        law_class("tdilc")(name="pdilc")


def test_register_refuses_bad_and_duplicate_laws(toy):
    with pytest.raises(TypeError, match="subclass of LearningLaw"):
        register_law(object)
    with pytest.raises(ValueError, match="already registered"):
        register_law(dataclass(frozen=True)(type("Other", (FixedPType,), {"__annotations__": {}})))
    assert "toy-fixed-p" in law_names()


def test_toy_law_runs_through_ilcbatch_and_run_ilc(toy):
    stage = Stage()
    contour = make_contour("sector")
    q = QFilter("butter", 0.5)
    batch = ILCBatch(stage, "toy-fixed-p", contour, 2, q, lead=1)
    assert batch.backend == "numpy"  # no kernel_code: the numpy reference path
    first = batch.reset()
    m = batch.step(np.zeros((2, 0)))
    # the update is exactly u1 = Q(0 + 0.2 e0(k + 1)), e0 the trial-0 axis errors (time domain)
    expected = q.operator(contour.n_samples, stage.ts_s).apply(FIXED_GAIN * shifted(first.learning_error_mm, 1))
    # (to rounding: the Q-filter's low-rank edge correction is a BLAS product, whose last bits depend on
    # the arrays' memory alignment)
    np.testing.assert_allclose(m.feedforward_v, expected, rtol=1e-9, atol=1e-14)
    np.testing.assert_allclose(first.learning_error_mm, first.axis_error_mm, atol=1e-12)
    curve = run_ilc(contour, "toy-fixed-p", {}, trials=5, q_filter=q)
    assert curve.law == "toy-fixed-p" and curve.contour_rms_um.shape == (6,)
    assert np.all(np.diff(curve.contour_rms_um) < 0)  # P-type learning with a low-pass Q: monotone here
    assert curve.contour_rms_um[-1] < 0.95 * curve.contour_rms_um[0]
    np.testing.assert_allclose(curve.contour_rms_um[1], m.contour_rms_um[0], rtol=1e-9)
    with pytest.raises(ValueError, match="no gains for law 'toy-fixed-p'"):
        run_ilc(contour, "toy-fixed-p", "paper", trials=1)
    with pytest.raises(ValueError, match="'toy-fixed-p' has no compiled kernel"):
        ILCBatch(stage, "toy-fixed-p", contour, backend="numba")
    with pytest.raises(NotImplementedError, match="no lifted operator"):
        FixedPType().lifted_learning(contour, np.zeros(0), 1, stage.ts_s)


def test_objects_without_the_protocol_are_refused():
    with pytest.raises(TypeError, match=r"law protocol \(LawProtocol\).*lacks \['gain_names', 'errors', 'increment'\]"):
        ILCBatch(Stage(), law=type("NotALaw", (), {"name": "x"})())


def test_toy_law_is_gone_after_unregister(toy):
    unregister_law("toy-fixed-p")
    with pytest.raises(ValueError, match="unknown law"):
        ILCBatch(Stage(), "toy-fixed-p")
    register_law(FixedPType)  # for the fixture's clean-up
