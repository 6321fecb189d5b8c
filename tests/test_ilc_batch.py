"""ILCBatch's pipeline: members= steps only those members, lead 0..N-1, degenerate trial 0, run_ilc's rules."""

import numpy as np
import pytest

from pdilc_gym import ilc
from pdilc_gym.contours import from_samples, line, make_contour
from pdilc_gym.divergence import MAX_FEEDFORWARD_V
from pdilc_gym.ilc import ILCBatch, run_ilc
from pdilc_gym.laws import gains_to_array, paper_gains
from pdilc_gym.qfilters import QFilter
from pdilc_gym.stage import Stage, StageConfig

FIELDS = ("feedforward_v", "position_mm", "measured_mm", "contour_error_mm", "learning_error_mm", "axis_error_mm",
          "finite")
G = gains_to_array(paper_gains("sector", "pdilc"), "pdilc")
BACKENDS = ["numpy", "numba"]
NOISY = StageConfig(encoder_resolution_um=0.5, noise_std_um=0.5)


def _snapshot(m, i):
    return {f: np.array(getattr(m, f)[i], copy=True) for f in FIELDS}


def _rng_state(g):
    return g.bit_generator.state["state"]["state"]


def test_max_feedforward_is_the_divergence_modules():
    assert ilc.MAX_FEEDFORWARD_V is MAX_FEEDFORWARD_V


@pytest.mark.parametrize("config", [StageConfig(), NOISY], ids=["linear", "noisy"])
@pytest.mark.parametrize("backend", BACKENDS)
def test_step_members_simulates_only_those(backend, config):
    stage = Stage(config)
    rngs = [np.random.default_rng(s) for s in range(3)]
    batch = ILCBatch(stage, "pdilc", "sector", 3, backend=backend)
    batch.reset(rng=rngs)
    batch.step(G, rng=rngs)
    held = _snapshot(batch.last, 1)
    held_u = batch.feedforward_v[1]
    state1 = _rng_state(rngs[1])
    for _ in range(3):
        m = batch.step(np.tile(G, (3, 1)) * [[1.0], [50.0], [1.0]], rng=rngs, members=[2, 0])
    for f in FIELDS:  # member 1: not simulated at all (no zero-gain trial, no noise drawn)
        np.testing.assert_array_equal(getattr(m, f)[1], held[f], err_msg=f)
    np.testing.assert_array_equal(batch.feedforward_v[1], held_u)
    assert _rng_state(rngs[1]) == state1
    # members 0 and 2 are what a batch of 1 gives after 4 steps with the same generator
    single_rng = np.random.default_rng(0)
    single = ILCBatch(stage, "pdilc", "sector", 1, backend=backend)
    single.reset(rng=[single_rng])
    for _ in range(4):
        s = single.step(G, rng=[single_rng])
    np.testing.assert_allclose(m.contour_rms_um[0], s.contour_rms_um[0], rtol=1e-12)
    np.testing.assert_allclose(m.feedforward_v[0], s.feedforward_v[0], rtol=1e-12, atol=1e-15)
    # and member 1 carries on from its own state when stepped again
    m = batch.step(G, rng=rngs, members=[1])
    assert not np.array_equal(m.feedforward_v[1], held_u)


@pytest.mark.parametrize("backend", BACKENDS)
def test_reset_members_keeps_the_others_bit_for_bit(backend):
    stage = Stage(NOISY)
    rngs = [np.random.default_rng(s) for s in range(2)]
    batch = ILCBatch(stage, "tdilc", "sector", 2, backend=backend)
    first = batch.reset(rng=rngs)
    batch.step(G, rng=rngs)
    m = batch.step(G, rng=rngs)
    held = _snapshot(m, 0)
    state0 = _rng_state(rngs[0])
    fresh_rng = [rngs[0], np.random.default_rng(1)]
    merged = batch.reset(rng=fresh_rng, members=[1])
    for f in FIELDS:
        np.testing.assert_array_equal(getattr(merged, f)[0], held[f], err_msg=f)
    assert _rng_state(rngs[0]) == state0
    np.testing.assert_array_equal(batch.feedforward_v[1], 0.0)
    np.testing.assert_array_equal(merged.position_mm[1], first.position_mm[1])  # the same noise as the first reset


@pytest.mark.parametrize("backend", BACKENDS)
def test_set_contours_takes_effect_at_the_next_reset(backend):
    batch = ILCBatch(Stage(), "tdilc", "sector", 2, backend=backend)
    batch.reset()
    batch.set_contours(["sector", "parabola"])
    assert np.all(np.isfinite(batch.step(G).contour_rms_um))  # no crash in between
    m = batch.reset(members=[1])  # the partial reset recomputes the reference responses of the changed members
    fresh = ILCBatch(Stage(), "tdilc", "parabola", 1, backend=backend).reset()
    np.testing.assert_allclose(m.contour_rms_um[1], fresh.contour_rms_um[0], rtol=1e-12)


@pytest.mark.parametrize("backend", BACKENDS)
def test_set_contours_updates_only_the_members_with_a_new_contour(backend):
    """A new contour for one member (the vector env's autoreset): the references, extents and reference
    responses after its partial reset equal those of a batch built with the new contours, bit for bit,
    and the other members' trial is kept; a contour sampled at another ts_s is refused, state unchanged."""
    stage = Stage(StageConfig(plant_perturbation=0.2))
    rng = np.random.default_rng(6)
    plants = [stage.draw_plant(rng) for _ in range(3)]
    names = ["sector", "parabola", "test/arcs/001"]
    batch = ILCBatch(stage, "pdilc", names, 3, backend=backend)
    batch.reset(plants=plants)
    held = _snapshot(batch.step(G), 2)
    new = [batch.contours[0], make_contour("test/polyline/004"), batch.contours[2]]  # member 1 gets a new one
    batch.set_contours(new)
    assert batch._ref_stale.tolist() == [False, True, False]
    m = batch.reset(members=[1])
    fresh = ILCBatch(stage, "pdilc", new, 3, backend=backend)
    first = fresh.reset(plants=plants)
    np.testing.assert_array_equal(batch.reference_mm, fresh.reference_mm)
    np.testing.assert_array_equal(batch._extent_mm, fresh._extent_mm)
    np.testing.assert_array_equal(batch._ref_resp, fresh._ref_resp)
    np.testing.assert_array_equal(m.contour_error_mm[1], first.contour_error_mm[1])
    for f in FIELDS:
        np.testing.assert_array_equal(getattr(m, f)[2], held[f], err_msg=f)
    coarse = make_contour("sector", ts_s=0.01)
    with pytest.raises(ValueError, match="sampled at 0.01 s"):
        batch.set_contours([coarse, new[1], new[2]])  # a new contour object is checked
    assert batch.contours[1] is new[1] and batch._ref_stale.tolist() == [False, False, False]


def test_nonlinear_setup_kept_between_steps_is_never_stale():
    """The stage keeps the last nonlinear set-up for the same reference and plants objects (an ILC batch's,
    step after step): through member resets with new plants and new contours, the trials equal those of a
    batch whose stage builds every set-up again at every step, bit for bit."""
    from pdilc_gym.stage import _STAGE_CACHES

    config = StageConfig(plant_perturbation=0.2, encoder_resolution_um=0.5, noise_std_um=0.5, saturation_v=10.0)
    prng = np.random.default_rng(4)
    plants = [Stage(config).draw_plant(prng) for _ in range(3)]
    kept, fresh = (ILCBatch(Stage(config), "pdilc", ["sector", "parabola", "sector"], 3, backend="numba")
                   for _ in range(2))
    rngs = {id(b): [np.random.default_rng(s) for s in range(3)] for b in (kept, fresh)}

    def both(action, *args, **kw):
        for cache in _STAGE_CACHES:  # set up again from the current plants and references
            fresh.stage.__dict__.pop(cache, None)
        a, b = (getattr(x, action)(*args, rng=rngs[id(x)], **kw) for x in (kept, fresh))
        for f in FIELDS:
            np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f)

    both("reset", plants=plants)
    both("step", G)
    both("step", G)
    new_plants = [plants[0], kept.stage.draw_plant(prng), plants[2]]
    both("reset", plants=new_plants, members=[1])
    both("step", G)
    for batch in (kept, fresh):
        batch.set_contours([batch.contours[0], make_contour("test/polyline/004"), batch.contours[2]])
    both("step", G)  # the new references before the reset that starts member 1 over
    both("reset", members=[1])
    both("step", G, members=[1, 2])
    both("step", G)
    assert kept.stage._last_loop[0] is kept._reference and kept.stage._last_loop[1] is kept.plants


def test_members_and_lead_arguments_are_checked():
    batch = ILCBatch(Stage(), "tdilc", "sector", 2)
    batch.reset()
    for bad in ([], [2], [-1], [0, 0], [[0]], [0.5]):
        with pytest.raises(ValueError, match="members"):
            batch.step(G, members=bad)
    n = batch.n_samples
    ILCBatch(Stage(), "tdilc", "sector", 1, lead=n - 1)
    with pytest.raises(ValueError, match=rf"from 0 to N - 1 = {n - 1} \(the trial length\), got {n}$"):
        ILCBatch(Stage(), "tdilc", "sector", 1, lead=n)  # one lead: shown as the number given (not [2800])
    for bad in (-1, 1.0, True, "1"):
        with pytest.raises(ValueError, match="lead"):
            ILCBatch(Stage(), "tdilc", "sector", 1, lead=bad)
    with pytest.raises(ValueError, match=f"N - 1 = {n - 1}"):
        batch.step(G, lead=np.array([1, n]))
    with pytest.raises(ValueError, match="lead must be integers"):
        batch.step(G, lead=np.array([1.0, 2.0]))
    with pytest.raises(ValueError, match="lead"):
        run_ilc("sector", "tdilc", "paper", trials=1, lead=n + 5)


@pytest.mark.parametrize("backend", BACKENDS)
def test_phase_lead_golden_values_of_issue_9(backend):
    """kp = 3 on both axes, Q 2 Hz: lead 100 learns 40x further than lead 1, lead 150 diverges."""
    g = dict(kp_x=3, ki_x=0, kd_x=0, kp_y=3, ki_y=0, kd_y=0)
    q2 = QFilter("butter", 2.0)
    for law, q, lead, final_um, rel in (("tdilc", QFilter(), 1, 45.0, 2e-3), ("tdilc", q2, 100, 1.04, 5e-3),
                                        ("pdilc", q2, 100, 3.27, 5e-3)):
        curve = run_ilc("sector", law, g, 20, q, lead, backend=backend)
        assert curve.contour_rms_um[-1] == pytest.approx(final_um, rel=rel), (law, lead)
    far = run_ilc("sector", "tdilc", g, 60, q2, 150, divergence_factor=None, backend=backend)
    # None: only the numerical blow-up (|u| >= MAX_FEEDFORWARD_V) ends the run, that trial left out
    assert far.diverged and 40 < far.contour_rms_um.size - 1 < 60 and far.contour_rms_um[-1] > 1e6
    cut = run_ilc("sector", "tdilc", g, 60, q2, 150, backend=backend)  # default: the envs' rule, factor 10
    assert cut.diverged and cut.contour_rms_um.size < far.contour_rms_um.size
    assert cut.contour_rms_um[-1] > 10 * cut.contour_rms_um[0]
    assert np.all(cut.contour_rms_um[:-1] <= 10 * cut.contour_rms_um[0])
    np.testing.assert_allclose(cut.contour_rms_um, far.contour_rms_um[: cut.contour_rms_um.size], rtol=1e-12)


def test_run_ilc_stops_by_the_rule_of_the_cli_and_envs_by_default():
    """kp = 30 grows 12x in one trial: run_ilc, like ``python -m pdilc_gym run``, stops it as diverged there
    (it used to run on to 1.2 m with diverged=False unless a factor was given)."""
    g = dict(kp_x=30, ki_x=0, kd_x=0, kp_y=30, ki_y=0, kd_y=0)
    curve = run_ilc("sector", "pdilc", g, trials=3)
    assert curve.diverged and curve.contour_rms_um.size == 2 and curve.contour_rms_um[1] > 10 * curve.contour_rms_um[0]
    full = run_ilc("sector", "pdilc", g, trials=3, divergence_factor=None)
    assert not full.diverged and full.contour_rms_um.size == 4 and full.contour_rms_um[-1] > 1e6  # > 1 m
    np.testing.assert_array_equal(full.contour_rms_um[:2], curve.contour_rms_um)


def test_run_ilc_divergence_factor_is_checked_first():
    with pytest.raises(ValueError, match="factor must be a finite number > 1"):
        run_ilc("sector", "pdilc", "paper", trials=1, divergence_factor=0.5)


@pytest.mark.parametrize("backend", BACKENDS)
def test_stage_that_cannot_move_is_refused(backend):
    stage = Stage(StageConfig(saturation_v=1e-9))
    batch = ILCBatch(stage, "pdilc", "sector", 1, backend=backend)
    with pytest.raises(ValueError, match=r"stage moved .* cannot follow the reference 'sector' \(.* mm in 14 s, 2800 "
                                         r"samples; saturation_v=1e-09\): raise saturation_v"):
        batch.reset()
    with pytest.raises(RuntimeError, match="reset"):  # nothing half-done
        batch.step(G)
    with pytest.raises(ValueError, match="raise saturation_v"):
        run_ilc("sector", "pdilc", "paper", trials=2, stage=stage)
    # a real limit is fine
    ILCBatch(Stage(StageConfig(saturation_v=3.0)), "pdilc", "sector", 1, backend=backend).reset()
    if backend == "numba":
        return  # a timed trajectory (below) runs on the numpy path only
    # an unlimited actuator behind a reference too fast to follow: the message says to slow it down (no Q: a
    # third-order Q needs 6 samples, refused before trial 0)
    fast = from_samples(np.linspace(0.0, 10.0, 5), np.linspace(0.0, 4.0, 5), name="fast")
    with pytest.raises(ValueError, match=r"cannot follow the reference 'fast' \(10.8 mm in 0.02 s, 5 samples; "
                                         r"saturation_v=None\): the actuator is unlimited \(saturation_v=None\): "
                                         r"slow the reference down"):
        ILCBatch(Stage(StageConfig(saturation_v=None)), "pdilc", fast, 1, QFilter("none"), backend=backend).reset()


@pytest.mark.parametrize("angle", [0.0, 90.0])
@pytest.mark.parametrize("backend", BACKENDS)
def test_contour_along_one_axis_is_refused(backend, angle):
    c = line(angle_deg=angle)
    with pytest.raises(ValueError, match="runs along one axis"):
        ILCBatch(Stage(), "tdilc", c, 1, backend=backend).reset()
    # in a partial reset the other members keep their state
    batch = ILCBatch(Stage(), "tdilc", [make_contour("sector"), c], 2, backend=backend)
    with pytest.raises(ValueError, match="member 1 on contour"):
        batch.reset()
    batch.set_contours([make_contour("sector"), make_contour("parabola")])
    m = batch.reset()
    held = _snapshot(batch.step(G), 0)
    batch.set_contours([batch.contours[0], c])
    with pytest.raises(ValueError, match="runs along one axis"):
        batch.reset(members=[1])
    for f in FIELDS:
        np.testing.assert_array_equal(getattr(batch.last, f)[0], held[f])
    assert m.contour_rms_um[0] > 100  # the sector itself is fine


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_trials_feedforward_is_read_only_and_kept_by_later_steps(backend):
    batch = ILCBatch(Stage(), "pdilc", make_contour("sector", duration_s=2.0), 3, backend=backend)
    first = batch.reset()
    m1 = batch.step(G)
    kept = m1.feedforward_v.copy()
    with pytest.raises(ValueError, match="read-only"):
        m1.feedforward_v[0, 0, 0] = 1.0
    batch.step(G, members=[1])
    batch.step(G)
    batch.run_feedforward(np.zeros_like(kept))
    batch.reset(members=[0])
    np.testing.assert_array_equal(m1.feedforward_v, kept)
    np.testing.assert_array_equal(first.feedforward_v, 0.0)
    np.testing.assert_array_equal(batch.feedforward_v[1:], 0.0)  # run_feedforward's zeros, then a reset of 0


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("nonlinear", [False, True], ids=["linear", "nonlinear"])
def test_run_feedforward_refuses_a_bad_feedforward_before_any_work(backend, nonlinear):
    """The same error on every backend and stage (the compiled linear trial would have returned NaN
    positions), and the batch's state is unchanged."""
    stage = Stage(StageConfig(encoder_resolution_um=0.5, saturation_v=10.0) if nonlinear else None)
    batch = ILCBatch(stage, "pdilc", make_contour("sector", duration_s=2.0), 2, backend=backend)
    before = batch.reset()
    u = np.zeros_like(before.feedforward_v)
    u[1, 0, 7] = np.nan
    with pytest.raises(ValueError, match=r"feedforward_v must be finite .*non-finite values \(NaN or inf\)"):
        batch.run_feedforward(u)
    with pytest.raises(ValueError, match=r"feedforward_v must be finite with shape \(2, 2, \d+\), got shape \(2, 2, 3\)"):
        batch.run_feedforward(np.zeros((2, 2, 3)))
    assert batch.last is before and batch.trial == 0


def _frozen(m):
    return {f: np.array(getattr(m, f), copy=True) for f in FIELDS + ("stats",)}


@pytest.mark.parametrize("config", [StageConfig(), NOISY], ids=["linear", "noisy"])
@pytest.mark.parametrize("backend", BACKENDS)
def test_overwrite_last_gives_the_same_trials_and_restores_a_refused_reset(backend, config):
    """overwrite_last=True (the environments') writes partial steps and resets into the last trial's arrays:
    every trial equals the default batch's bit for bit, a partial step reuses the arrays (no copy of the
    batch), and a partial reset refused for a degenerate trial 0 leaves every array as it was."""
    runs = []
    for overwrite in (False, True):
        stage = Stage(config)
        rngs = [np.random.default_rng(20 + i) for i in range(3)]
        batch = ILCBatch(stage, "pdilc", ["sector", "parabola", "sector"], 3, backend=backend,
                         overwrite_last=overwrite)
        seen = [_frozen(batch.reset(rng=rngs))]
        m = batch.step(G, rng=rngs)
        seen.append(_frozen(m))
        m2 = batch.step(G, rng=rngs, members=[0, 2])
        assert (m2.contour_error_mm is m.contour_error_mm) == overwrite
        seen.append(_frozen(m2))
        seen.append(_frozen(batch.reset(rng=rngs, members=[1])))
        seen.append(_frozen(batch.step(G, rng=rngs, members=[1])))
        if config.is_linear:  # noise gives a line along x a contour error: only the linear stage refuses it
            before = _frozen(batch.last)
            batch.set_contours([batch.contours[0], line(angle_deg=0.0), batch.contours[2]])
            with pytest.raises(ValueError, match="runs along one axis"):
                batch.reset(rng=rngs, members=[1])
            after = _frozen(batch.last)
            for f in before:
                np.testing.assert_array_equal(after[f], before[f], err_msg=f)
        runs.append(seen)
    for a, b in zip(*runs, strict=True):
        for f in a:
            np.testing.assert_array_equal(a[f], b[f], err_msg=f)


def test_set_contours_twice_before_a_reset_keeps_every_member_stale():
    """A change of N marks every member's reference response stale; a second set_contours with that N
    before the reset keeps them all stale (the reset recomputes every member, no shape clash); a
    partial reset across the change of N is refused with the fix."""
    batch = ILCBatch(Stage(), "pdilc", "sector", 2)
    batch.reset()
    short = [make_contour("sector", duration_s=2.0), make_contour("parabola", duration_s=2.0)]
    batch.set_contours([short[0], short[0]])
    batch.set_contours([short[0], short[1]])
    assert batch._ref_stale is None
    with pytest.raises(ValueError, match="now have 400 samples, the batch's trials 2800: reset every member"):
        batch.reset(members=[1])
    with pytest.raises(RuntimeError, match="call reset"):
        batch.step(G)
    m = batch.reset()
    fresh = ILCBatch(Stage(), "pdilc", short, 2).reset()
    np.testing.assert_array_equal(m.contour_error_mm, fresh.contour_error_mm)
