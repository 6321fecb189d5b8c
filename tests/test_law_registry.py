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
    with pytest.raises(TypeError, match="Other inherits the name 'toy-fixed-p' of FixedPType: give it its own"):
        register_law(dataclass(frozen=True)(type("Other", (FixedPType,), {"__annotations__": {}})))

    @dataclass(frozen=True)
    class Clash(LearningLaw):  # another law of the same name
        name: str = "toy-fixed-p"

    with pytest.raises(ValueError, match="a law named 'toy-fixed-p' is already registered"):
        register_law(Clash)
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


def test_run_ilc_runs_a_law_object_that_is_not_registered():
    """ILCBatch ran an unregistered law object, and run_ilc refused it as "unknown law" (it looked its gains up in
    the registry by name): a new-user trial. The run equals ILCBatch's, trial by trial."""
    from pdilc_gym.normopt import NormOptimalLaw

    assert "toy-fixed-p" not in law_names()
    contour = make_contour("sector")
    for law in (FixedPType(), NormOptimalLaw(Stage(), contour.n_samples)):
        curve = run_ilc(contour, law, {}, trials=2).contour_rms_um
        batch = ILCBatch(Stage(), law, contour)
        want = [batch.reset().contour_rms_um[0]] + [batch.step(np.zeros((1, 0))).contour_rms_um[0] for _ in range(2)]
        np.testing.assert_allclose(curve, want, rtol=1e-12)
        assert curve[-1] < curve[0]  # it learns
        with pytest.raises(ValueError, match=rf"gains='paper': the paper gives no gains for law '{law.name}' \(not a "
                                             r"registered law\); pass a dict of its gains: \[\]"):
            run_ilc(contour, law, trials=1)
        with pytest.raises(ValueError, match=rf"gains for {law.name} must name exactly ; unknown: \['kp'\]"):
            run_ilc(contour, law, {"kp": 1.0}, trials=1)


def test_objects_without_the_protocol_are_refused():
    with pytest.raises(TypeError, match=r"law protocol \(LawProtocol\).*lacks \['gain_names', 'errors', 'increment'\]"):
        ILCBatch(Stage(), law=type("NotALaw", (), {"name": "x"})())


def test_toy_law_is_gone_after_unregister(toy):
    unregister_law("toy-fixed-p")
    with pytest.raises(ValueError, match="unknown law"):
        ILCBatch(Stage(), "toy-fixed-p")
    register_law(FixedPType)  # for the fixture's clean-up


# ---------------------------------------------------------------------- extending a built-in law (a new-user trial)
def test_a_subclass_that_changes_the_update_runs_its_own_not_its_parents_kernel():
    """A TDILC subclass with its own increment ran as TDILC on the compiled backend, and its lifted operator was
    TDILC's, without a word: it now runs its numpy update, equal to TDILC at half the gains, and the lifted
    analysis asks for its operator."""
    from pdilc_gym.laws import TDILC
    from pdilc_gym.laws.base import compiled_update_code
    from pdilc_gym.lifted import LiftedModel

    @dataclass(frozen=True)
    class HalfTD(TDILC):
        name: str = "toy-half-td"

        def increment(self, *args):
            return 0.5 * super().increment(*args)

    register_law(HalfTD)
    try:
        g = dict(kp_x=0.2, ki_x=0.1, kd_x=0.0, kp_y=0.2, ki_y=0.1, kd_y=0.0)
        half = {k: v / 2 for k, v in g.items()}
        curve = run_ilc("sector", "toy-half-td", g, trials=3).contour_rms_um
        np.testing.assert_allclose(curve, run_ilc("sector", "tdilc", half, trials=3).contour_rms_um, rtol=1e-9)
        assert compiled_update_code(HalfTD()) is None and compiled_update_code(TDILC()) == TDILC.kernel_code
        with pytest.raises(ValueError, match="it changes the update of the law whose kernel_code=1 it inherits"):
            run_ilc("sector", "toy-half-td", g, trials=1, backend="numba")
        with pytest.raises(NotImplementedError, match=r"changes its update \(HalfTD.increment\) but inherits "
                                                      r"lifted_learning from PIDTypeLaw"):
            LiftedModel(Stage(), make_contour("sector"), "toy-half-td", g)
    finally:
        unregister_law("toy-half-td")


def test_a_subclass_that_changes_the_learning_errors_runs_them_on_every_backend_and_analysis_refuses_it():
    """A TDILC subclass with its own errors() gave TDILC's numbers on the compiled backend (and TDILC's lifted
    operator and learning filter), a new-user trial: errors is an update method. Halving the errors of a linear
    law is halving its gains, so the run must equal TDILC at half the gains on both backends."""
    from pdilc_gym.laws import TDILC
    from pdilc_gym.laws.base import compiled_update_code
    from pdilc_gym.lifted import LiftedModel, frequency_check

    @dataclass(frozen=True)
    class HalfErr(TDILC):
        name: str = "toy-half-err"

        def errors(self, contour, measured_mm):
            return 0.5 * super().errors(contour, measured_mm)

    register_law(HalfErr)
    try:
        g = dict(kp_x=0.2, ki_x=0.1, kd_x=0.0, kp_y=0.2, ki_y=0.1, kd_y=0.0)
        want = run_ilc("sector", "tdilc", {k: v / 2 for k, v in g.items()}, trials=3).contour_rms_um
        assert compiled_update_code(HalfErr()) is None
        for backend in ("auto", "numpy"):
            curve = run_ilc("sector", "toy-half-err", g, trials=3, backend=backend).contour_rms_um
            np.testing.assert_allclose(curve, want, rtol=1e-9)
        assert not np.allclose(want, run_ilc("sector", "tdilc", g, trials=3).contour_rms_um, rtol=1e-3)
        with pytest.raises(NotImplementedError, match=r"changes its update \(HalfErr.errors\) but inherits lifted_learning"):
            LiftedModel(Stage(), make_contour("sector"), "toy-half-err", g)
        with pytest.raises(NotImplementedError, match=r"changes its update \(HalfErr.errors\) but inherits "
                                                      r"learning_response from PIDTypeLaw: its learning filter"):
            frequency_check(Stage(), HalfErr(), g)
    finally:
        unregister_law("toy-half-err")


def test_registration_refuses_a_kernel_code_of_other_gains_and_a_name_it_did_not_set():
    from pdilc_gym._kernels import LAW_CCILC_TANGENT
    from pdilc_gym.laws import TDILC
    from pdilc_gym.laws.base import PIDTypeLaw

    @dataclass(frozen=True)
    class K2(PIDTypeLaw):  # 6 gains, the CCILC kernel reads 8: out of bounds before
        name: str = "toy-k2"
        kernel_code: ClassVar[int] = LAW_CCILC_TANGENT

    with pytest.raises(ValueError, match=r"K2.kernel_code=2: the compiled update kernels are 0 \(6 gains\).* and K2 has "
                                         r"6 gains; set kernel_code = None"):
        register_law(K2)

    class NoDataclass(TDILC):
        name = "toy-no-dc"

    with pytest.raises(TypeError, match="NoDataclass sets name = 'toy-no-dc' but is not a dataclass"):
        register_law(NoDataclass)

    @dataclass(frozen=True)
    class NoName(TDILC):
        pass

    with pytest.raises(TypeError, match="NoName inherits the name 'tdilc' of TDILC: give it its own"):
        register_law(NoName)
    assert law_names()[:3] == LAWS and "toy-k2" not in law_names()


def test_a_registered_law_runs_in_the_envs_and_a_new_gain_needs_its_range(toy):
    """The envs checked the law against the registry of their import (refusing every registered law); a gain
    without an action range gave a KeyError."""
    import gymnasium as gym

    from pdilc_gym.laws import TDILC

    @dataclass(frozen=True)
    class Copy(TDILC):
        name: str = "toy-td-copy"

    @dataclass(frozen=True)
    class NewGain(LearningLaw):
        name: str = "toy-new-gain"
        gain_names: ClassVar[tuple[str, ...]] = ("w",)

        def increment(self, gains, errors, measured_mm, contour, lead, ts_s):
            return gains[:, :1, None] * shifted(errors, lead)

    for cls in (Copy, NewGain):
        register_law(cls)
    try:
        env = gym.make("PDILCStage-v0", law="toy-td-copy", max_trials=2)
        ref = gym.make("PDILCStage-v0", law="tdilc", max_trials=2)
        assert np.array_equal(env.reset(seed=0)[0], ref.reset(seed=0)[0])
        a = np.full(env.action_space.shape, 0.3, dtype=np.float32)
        assert np.array_equal(env.step(a)[0], ref.step(a)[0]) and env.unwrapped.action_names == ref.unwrapped.action_names
        with pytest.raises(ValueError, match=r"gain\(s\) w of law 'toy-new-gain' have no action range in "
                                             r"gain_ranges='standard': add them to .*GAIN_RANGE_SETS\['standard'\]"):
            gym.make("PDILCStage-v0", law="toy-new-gain")
    finally:
        for name in ("toy-td-copy", "toy-new-gain"):
            unregister_law(name)


def test_a_law_whose_increment_has_another_shape_is_refused(toy):
    """An increment of shape (B, N) broadcast onto both axes and ran (a new-user trial)."""

    @dataclass(frozen=True)
    class XOnly(LearningLaw):
        name: str = "toy-x-only"
        gain_names: ClassVar[tuple[str, ...]] = ()

        def increment(self, gains, errors, measured_mm, contour, lead, ts_s):
            return FIXED_GAIN * shifted(errors, lead)[:, 0]

    register_law(XOnly)
    try:
        with pytest.raises(ValueError, match=r"law 'toy-x-only': increment\(\) returned shape \(1, \d+\) for 1 members; "
                                             r"it must be \(members, 2, N\)"):
            run_ilc("sector", "toy-x-only", {}, trials=1)
    finally:
        unregister_law("toy-x-only")


def test_contour_names_that_make_contour_cannot_look_up_are_refused():
    from pdilc_gym.contours.catalog import register_contour

    with pytest.raises(ValueError, match=r"contour name 'my_line' cannot be looked up .*use 'my-line'"):
        register_contour("my_line")
    for name in ("random", "random:mine", "a/b/c"):
        with pytest.raises(ValueError, match="is read as a procedural contour"):
            register_contour(name)


def test_a_contour_factory_must_take_the_timing_and_return_a_contour():
    """A factory without ts_s failed at its first use with "valid: " and nothing after; one returning a list gave an
    AttributeError (a new-user trial)."""
    from pdilc_gym.contours import CONTOURS, make_contour
    from pdilc_gym.contours.catalog import register_contour

    with pytest.raises(TypeError, match="the factory of contour 'toy-no-ts' must take the keyword arguments ts_s and "
                                        "duration_s .* it lacks ts_s"):
        register_contour("toy-no-ts")(lambda duration_s=1.0: None)
    register_contour("toy-list")(lambda ts_s=0.005, duration_s=1.0: [1, 2])
    try:
        with pytest.raises(TypeError, match=r"the factory of contour 'toy-list' \('<lambda>'\) returned a list, not a "
                                            r"Contour"):
            make_contour("toy-list")
    finally:
        del CONTOURS["toy-list"]


def test_coupling_is_the_option_of_the_laws_it_changes(toy):
    """The envs and run_ilc ask the law (``uses_coupling``) instead of naming CCILC."""
    import gymnasium as gym

    assert [law_class(n).uses_coupling for n in LAWS] == [False, True, False]
    with pytest.raises(ValueError, match="coupling='circular' sets CCILC's coupling gains; law='toy-fixed-p' has none"):
        gym.make("PDILCStage-v0", law="toy-fixed-p", coupling="circular")
    with pytest.raises(ValueError, match="law='toy-fixed-p' has none"):
        run_ilc("sector", "toy-fixed-p", {}, trials=1, coupling="circular")


def test_a_registered_law_is_listed_by_the_contour_table():
    """contour_info() named the three built-in laws by hand: a registered law never appeared (a contributor trial)."""
    from pdilc_gym.contours import contour_info
    from pdilc_gym.laws import PDILC, register_law, unregister_law

    @dataclass(frozen=True)
    class ToyPosition(PDILC):
        name: str = "toy-position"

    register_law(ToyPosition)
    try:
        rows = {r.name: r for r in contour_info()}
        assert "toy-position" in rows["sector"].laws and "toy-position" not in rows["circle"].laws
    finally:
        unregister_law("toy-position")
    assert "toy-position" not in {r.name: r for r in contour_info()}["sector"].laws


def test_a_law_written_from_scratch_is_refused_by_the_analysis_without_a_parents_operator():
    """A law subclassing LearningLaw directly was told its lifted operator "would be that law's" (a new-user
    trial): LearningLaw has no operator; the message says so and names what to define."""
    from pdilc_gym.laws.base import LearningLaw
    from pdilc_gym.lifted import LiftedModel

    @dataclass(frozen=True)
    class PLaw(LearningLaw):
        name: str = "toy-p-scratch"
        gain_names = ("k",)
        uses_position_domain = False

        def increment(self, gains, e, ts_s, lead, **kw):
            return gains["k"] * e

    with pytest.raises(NotImplementedError, match=r"inherits lifted_learning from LearningLaw, which has no lifted "
                                                  r"operator of its own; define lifted_learning for it"):
        LiftedModel(Stage(), make_contour("sector"), PLaw(), {"k": 0.3})
