"""The compiled trial kernels (pdilc_gym._kernels via ILCBatch) agree with the numpy reference path."""

import numpy as np
import pytest

from pdilc_gym import ilc
from pdilc_gym.contours import make_contour
from pdilc_gym.ilc import ILCBatch, resolve_gains
from pdilc_gym.laws import LearningLaw, gains_to_array
from pdilc_gym.qfilters import QFilter
from pdilc_gym.stage import Stage, StageConfig
from pdilc_gym.trial import trial_stats

RTOL = 1e-9
TRIALS = 6
FIELDS = ("feedforward_v", "position_mm", "measured_mm", "contour_error_mm", "learning_error_mm", "axis_error_mm")


def _run(backend, stage, law, contours, batch, q=None, lead=None, cutoff=None, perturbed=False, trials=TRIALS,
         default_lead=1):
    b = ILCBatch(stage, law, contours, batch, q if q is not None else QFilter(), default_lead, backend=backend)
    plants = None
    if perturbed:
        prng = np.random.default_rng(11)
        plants = [stage.draw_plant(prng) for _ in range(batch)]
    rng = np.random.default_rng(5)
    out = [b.reset(plants=plants, rng=rng)]
    gains = dict(resolve_gains("paper", "sector", law.name))
    # the paper's kd_x and kd_y are 0: a small D term on each axis, so that the compiled path's D terms
    # (kd / Ts, and PDILC's kd_y / dx of the master's increment) are compared too
    gains.update({k: 2e-4 for k in ("kd_x", "kd_y") if k in gains})
    g = gains_to_array(gains, law.name)
    g = np.tile(g, (batch, 1)) * np.linspace(0.6, 1.4, batch)[:, None]
    for _ in range(trials):
        out.append(b.step(g, rng=rng, q_cutoff_hz=cutoff, lead=lead))
    return b, out


def _assert_agree(ref, fast):
    assert len(ref) == len(fast)
    for ma, mb in zip(ref, fast):
        assert ma.trial == mb.trial
        np.testing.assert_array_equal(ma.finite, mb.finite)
        np.testing.assert_allclose(mb.contour_rms_um, ma.contour_rms_um, rtol=RTOL, atol=0)
        # to the arrays' tolerance (relative to the largest): an axis with little error differs by more
        np.testing.assert_allclose(mb.axis_rms_um, ma.axis_rms_um, rtol=0, atol=RTOL * ma.axis_rms_um.max())
        np.testing.assert_allclose(mb.max_contour_error_um, ma.max_contour_error_um, rtol=0,
                                   atol=RTOL * ma.max_contour_error_um.max())
        for m in (ma, mb):  # each backend's running sums are those of its own error arrays
            np.testing.assert_allclose(m.stats, trial_stats(m.contour_error_mm, m.axis_error_mm), rtol=1e-12, atol=0)
        for name in FIELDS:
            x, y = getattr(ma, name), getattr(mb, name)
            assert x.shape == y.shape, name
            scale = max(np.abs(x).max(), 1e-300)
            assert np.abs(x - y).max() <= RTOL * scale, (name, np.abs(x - y).max() / scale)


def _compare(monkeypatch, stage, law, contours, batch, expect_kernels=True, **kw):
    monkeypatch.setattr(ilc, "USE_KERNELS", True)
    b_ref, ref = _run("numpy", stage, law, contours, batch, **kw)
    b_fast, fast = _run("auto", stage, law, contours, batch, **kw)
    assert b_ref.backend == "numpy"
    assert b_fast.backend == ("numba" if expect_kernels else "numpy")
    _assert_agree(ref, fast)
    return ref, fast


LAWS = [LearningLaw("pdilc"), LearningLaw("tdilc"), LearningLaw("ccilc"), LearningLaw("ccilc", coupling="circular")]


@pytest.mark.parametrize("law", LAWS, ids=lambda law: f"{law.name}-{law.coupling}")
@pytest.mark.parametrize("contour", ["sector", "parabola", "line", "polygon"])
def test_every_law_on_analytic_contours(monkeypatch, law, contour):
    _compare(monkeypatch, Stage(), law, contour, 2)


@pytest.mark.parametrize("law", LAWS[1:], ids=lambda law: f"{law.name}-{law.coupling}")
def test_time_domain_laws_on_a_full_circle(monkeypatch, law):
    _compare(monkeypatch, Stage(), law, "circle", 2)


@pytest.mark.parametrize("kind", ["none", "paper-eq17", "paper-eq17-dc", "butter"])
@pytest.mark.parametrize("law", [LAWS[0], LAWS[1]], ids=lambda law: law.name)
def test_every_q_kind(monkeypatch, kind, law):
    _compare(monkeypatch, Stage(), law, "sector", 2, q=QFilter(kind))


@pytest.mark.parametrize("law", LAWS, ids=lambda law: f"{law.name}-{law.coupling}")
def test_per_member_leads_and_butter_cutoffs(monkeypatch, law):
    _compare(monkeypatch, Stage(), law, "sector", 4, lead=np.array([0, 1, 3, 8]),
             cutoff=np.array([0.3, 0.9, 0.3, 2.7]))


def test_perturbed_plants(monkeypatch):
    stage = Stage(StageConfig(plant_perturbation=0.1))
    _compare(monkeypatch, stage, LearningLaw("pdilc"), "sector", 3, perturbed=True)
    _compare(monkeypatch, stage, LearningLaw("ccilc"), "parabola", 3, perturbed=True)


def test_nonlinear_stage_uses_kernels_for_update_and_errors(monkeypatch):
    stage = Stage(StageConfig(encoder_resolution_um=0.5, saturation_v=10.0, plant_perturbation=0.1))
    assert not stage.config.is_linear
    _compare(monkeypatch, stage, LearningLaw("pdilc"), "sector", 3, perturbed=True)


def test_mixed_contours_in_one_batch(monkeypatch):
    mixed = [make_contour("sector"), make_contour("parabola"), make_contour("sector")]
    _compare(monkeypatch, Stage(), LearningLaw("pdilc"), mixed, 3)
    mixed = [make_contour("polygon"), make_contour("circle"), make_contour("line"), make_contour("polygon")]
    _compare(monkeypatch, Stage(), LearningLaw("ccilc", coupling="circular"), mixed, 4,
             lead=np.array([2, 1, 0, 5]), cutoff=np.array([1.0, 0.5, 1.0, 0.5]))


@pytest.mark.parametrize("name", ["figure-eight"])
def test_parametric_contour_falls_back_to_numpy(monkeypatch, name):
    c = make_contour(name)
    assert c.kernel_geometry() is None
    law = LearningLaw("tdilc")
    ref, fast = _compare(monkeypatch, Stage(), law, c, 2, expect_kernels=False, trials=2)
    for ma, mb in zip(ref, fast):  # the same numpy path: bit for bit
        for name_ in FIELDS:
            np.testing.assert_array_equal(getattr(ma, name_), getattr(mb, name_))


def test_one_unsupported_contour_sends_the_whole_batch_to_numpy(monkeypatch):
    mixed = [make_contour("sector"), make_contour("figure-eight")]
    _compare(monkeypatch, Stage(), LearningLaw("tdilc"), mixed, 2, expect_kernels=False, trials=2)


def test_kernel_geometry_is_cached_and_describes_the_segments():
    c = make_contour("sector")
    geo = c.kernel_geometry()
    assert geo is c.kernel_geometry()
    types, params, start, stop, sin_t, cos_t, kappa, ref, aux, aux_start = geo
    assert types.tolist() == [0, 1, 0]
    assert params.shape == (3, 20)
    assert start.tolist() == [sl.start for sl in c.segment_slices]
    assert stop.tolist() == [sl.stop for sl in c.segment_slices]
    np.testing.assert_array_equal(ref, np.stack([c.x_mm, c.y_mm]))
    np.testing.assert_array_equal(sin_t, np.sin(c.tangent_rad))
    np.testing.assert_array_equal(kappa, c.curvature_per_mm)


def test_environment_variable_disables_kernels():
    import os
    import subprocess
    import sys

    code = ("import pdilc_gym.ilc as m; from pdilc_gym.stage import Stage; "
            "print(m.USE_KERNELS, m.ILCBatch(Stage()).backend, m.ILCBatch(Stage(), backend='numba').backend)")
    env = dict(os.environ, PDILC_GYM_NO_KERNELS="1")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False numpy numba"  # the variable steers "auto" only
    env["PDILC_GYM_NO_KERNELS"] = "maybe"
    bad = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert bad.returncode != 0 and "PDILC_GYM_NO_KERNELS must be one of 0, 1" in bad.stderr


def test_duck_typed_law_takes_the_numpy_path():
    from pdilc_gym.normopt import NormOptimalLaw

    stage = Stage()
    c = make_contour("sector")
    b = ILCBatch(stage, NormOptimalLaw(stage, c.n_samples), c, 1, QFilter("none"))
    assert b.backend == "numpy"
    with pytest.raises(ValueError, match="has no compiled kernel"):
        ILCBatch(stage, NormOptimalLaw(stage, c.n_samples), c, 1, QFilter("none"), backend="numba")
    b.reset()
    assert np.all(np.isfinite(b.step(np.zeros((1, 0))).contour_rms_um))


def test_backend_is_chosen_once_with_clear_errors(monkeypatch):
    with pytest.raises(ValueError, match="backend must be one of 'auto', 'numpy', 'numba'"):
        ILCBatch(Stage(), backend="fast")
    with pytest.raises(ValueError, match="'figure-eight' are not made of lines, arcs and parabolas"):
        ILCBatch(Stage(), "tdilc", "figure-eight", backend="numba")
    monkeypatch.setattr(ilc, "USE_KERNELS", True)
    b = ILCBatch(Stage(), "tdilc", "sector", backend="auto")
    assert b.backend == "numba"
    monkeypatch.setattr(ilc, "USE_KERNELS", False)
    b.reset()
    b.step(np.zeros(6))
    assert b.backend == "numba"  # the module switch does not change a built batch per call ...
    b.set_contours("parabola")  # ... only when the contours (and so the backend) are set again
    assert b.backend == "numpy"
    assert ILCBatch(Stage(), "tdilc", "sector", backend="numba").backend == "numba"


@pytest.mark.parametrize("lead", [0, 1, 100, 300])
@pytest.mark.parametrize("law", [LAWS[0], LAWS[2]], ids=lambda law: law.name)
def test_backends_agree_at_large_leads(monkeypatch, law, lead):
    """Lead is a first-class parameter: both backends agree from 0 to 300 samples (default and per member)."""
    stage = Stage()
    q = QFilter("butter", 2.0)
    ref = _run("numpy", stage, law, "sector", 2, q=q, default_lead=lead, trials=4)[1]
    fast = _run("numba", stage, law, "sector", 2, q=q, default_lead=lead, trials=4)[1]
    _assert_agree(ref, fast)
    per = np.array([lead, max(lead - 7, 0)])
    ref = _run("numpy", stage, law, "parabola", 2, q=q, lead=per, trials=3)[1]
    fast = _run("numba", stage, law, "parabola", 2, q=q, lead=per, trials=3)[1]
    _assert_agree(ref, fast)


@pytest.mark.parametrize("order", [1, 2, 3, 4])
def test_every_grid_cutoff_and_low_order_agrees(order):
    """The Q-cutoff grid of action_set="gains+filter" (56 cutoffs, 0.0955-5 Hz), one member per cutoff:
    the kernels' second-order-section passes (mode 3) agree with QOperator.apply per member to 1e-10,
    their (b, a) passes to RTOL. Exception, measured and bounded: where order 4's (b, a) form is
    within a factor 10 of its conditioning limit (BA_FORM_RTOL; 0.54-0.62 Hz), that form amplifies the
    rounding differences of the two backends' law arithmetic to 1.4e-9 over 3 trials (2e-9 over 6)."""
    from pdilc_gym.envs.features import Q_CUTOFF_GRID_HZ
    from pdilc_gym.qfilters import BA_FORM_RTOL, _ba_form_error

    cut = np.asarray(Q_CUTOFF_GRID_HZ, dtype=float)
    ops = [QFilter("butter", float(c), order).operator(2800, 0.005) for c in cut]
    forms = np.array([op.form for op in ops])
    assert set(forms) == ({"ba"} if order <= 2 else {"ba", "sos"})  # both kernel modes are exercised
    tol = np.where(forms == "sos", 1e-10, RTOL)
    for k, op in enumerate(ops):
        if order >= 4 and forms[k] == "ba" and _ba_form_error(*op.filter_ba, op.sos, 2800) > 0.1 * BA_FORM_RTOL:
            tol[k] = 3e-9
    q = QFilter("butter", 0.5, order)
    ref = _run("numpy", Stage(), LAWS[0], "sector", cut.size, q=q, cutoff=cut, trials=3)[1]
    fast = _run("numba", Stage(), LAWS[0], "sector", cut.size, q=q, cutoff=cut, trials=3)[1]
    for ma, mb in zip(ref, fast, strict=True):
        np.testing.assert_array_equal(ma.finite, mb.finite)
        for name in FIELDS:
            x, y = getattr(ma, name), getattr(mb, name)
            scale = np.maximum(np.abs(x).max(axis=tuple(range(1, x.ndim))), 1e-300)  # per member
            err = np.abs(x - y).max(axis=tuple(range(1, x.ndim))) / scale
            assert np.all(err <= tol), (name, cut[err > tol], err[err > tol])


def _brute_polyline_distance(vx, vy, px, py):
    """Distance from every point to every edge of a polyline (dense, no search)."""
    ex, ey = np.diff(vx), np.diff(vy)
    qx, qy = px[:, None] - vx[None, :-1], py[:, None] - vy[None, :-1]
    t = np.clip((qx * ex + qy * ey) / (ex * ex + ey * ey), 0.0, 1.0)
    return np.sqrt(((qx - t * ex) ** 2 + (qy - t * ey) ** 2).min(axis=1))


def _smooth_sample():
    from pdilc_gym.contours import sample_contour, split_contours

    rng = np.random.default_rng(21)
    return ([sample_contour(rng, family="smooth") for _ in range(3)] + list(split_contours("test", "smooth")[:3])
            + [make_contour("spline")])


def test_spline_rows_give_the_exact_polyline_distance_and_the_spline():
    """MONO rows: the kernel's distance equals a brute-force distance to every polyline edge and
    Contour.contour_error_mm (near the curve, far from it, beyond its ends, in both x directions);
    its y_ref(x) equals Contour.y_ref_of_x_mm, inside the x range and on the tangent-line extension."""
    from pdilc_gym import _kernels

    rng = np.random.default_rng(4)
    directions = set()
    for c in _smooth_sample():
        geo = c.kernel_geometry()
        assert geo is not None and geo[0].tolist() == [_kernels.MONO], c.name
        types, params, start, stop, _, _, _, ref, aux, aux_start = geo
        vx, vy = c.segments[0].polyline_mm()
        directions.add(bool(vx[-1] > vx[0]))
        k = rng.integers(0, c.n_samples, 600)
        scale = np.concatenate([np.full(200, 1e-3), np.full(200, 0.3), np.full(200, 8.0)])  # mm
        px = np.concatenate([ref[0, k] + scale * rng.normal(size=600), [vx.min() - 3.0, vx.max() + 2.0]])
        py = np.concatenate([ref[1, k] + scale * rng.normal(size=600), [0.0, -4.0]])
        out = np.empty(px.size)
        _kernels._contour_error_into(types, params, aux, aux_start, px, py, out)
        np.testing.assert_allclose(out, _brute_polyline_distance(vx, vy, px, py), rtol=1e-12, atol=1e-15)
        np.testing.assert_array_equal(out, c.contour_error_mm(px, py))  # the same edges, the same operations
        xs = np.linspace(vx.min() - 5.0, vx.max() + 5.0, c.n_samples)  # beyond both ends too
        ys = rng.normal(size=c.n_samples)
        got = np.empty(c.n_samples)
        _kernels._y_ref_into(types, params, aux, aux_start, start, stop, xs, ys, got)
        np.testing.assert_allclose(got, c.y_ref_of_x_mm(xs) - ys, rtol=0, atol=1e-12)
    assert directions == {True, False}  # the sample has splines run in both x directions


def test_parabola_box_skip_gives_the_minimum_over_every_segment_bit_for_bit():
    """The parabola distance is skipped where its bounding box is farther than the other segments: the
    result equals the minimum of each segment's distance computed alone (nothing skipped), bit for bit,
    for points on the curve, near it, far from it and on the boxes' edges."""
    from pdilc_gym import _kernels
    from pdilc_gym.contours import sample_contour, split_contours

    rng = np.random.default_rng(12)
    cs = [sample_contour(rng, family="mixed") for _ in range(6)] + list(split_contours("test", "mixed")[:3])
    cs = [c for c in cs if _kernels.PARA in c.kernel_geometry()[0]]
    assert len(cs) >= 5
    farther = 0
    for c in cs:
        types, params, _, _, _, _, _, ref, aux, aux_start = c.kernel_geometry()
        k = rng.integers(0, c.n_samples, 900)
        scale = np.repeat([1e-4, 1e-2, 0.3, 8.0], [300, 200, 200, 200])  # mm
        px = ref[0, k] + scale * rng.normal(size=k.size)
        py = ref[1, k] + scale * rng.normal(size=k.size)
        for s in np.flatnonzero(types == _kernels.PARA):  # points on each parabola's box corners
            a, xv, yv, x0, x1 = params[s, [0, 3, 4, 5, 6]]
            px = np.concatenate([px, xv + np.array([x0, x1, x0, x1])])
            py = np.concatenate([py, yv + np.array([a * x0 * x0, a * x1 * x1, 0.0, 0.0])])
        out = np.empty(px.size)
        _kernels._contour_error_into(types, params, aux, aux_start, px, py, out)
        alone = np.empty((types.size, px.size))
        for s in range(types.size):  # one segment at a time: nothing to skip against
            _kernels._contour_error_into(types[s : s + 1], params[s : s + 1], aux, aux_start[s : s + 1], px, py, alone[s])
        np.testing.assert_array_equal(out, alone.min(axis=0), err_msg=c.name)
        para = alone[types == _kernels.PARA].min(axis=0)
        farther += int(np.sum(para > alone[types != _kernels.PARA].min(axis=0)))
    assert farther > 1000  # where the skip can apply: most points are nearer another segment than a parabola


@pytest.mark.parametrize("family", ["smooth", "polyline", "arcs", "mixed"])
def test_every_procedural_family_runs_on_the_kernels(monkeypatch, family):
    """A sample of train and test contours of each family (one per member): numba agrees with numpy at
    RTOL, on the linear stage and on the benchmark's (0.5 µm encoder and noise, perturbed plants)."""
    from pdilc_gym.contours import sample_contour, split_contours

    rng = np.random.default_rng(8)
    cs = [sample_contour(rng, family=family) for _ in range(2)] + list(split_contours("test", family)[5:7])
    _compare(monkeypatch, Stage(), LAWS[0], cs, len(cs), trials=3)
    bench = Stage(StageConfig(encoder_resolution_um=0.5, noise_std_um=0.5, plant_perturbation=0.2))
    _compare(monkeypatch, bench, LAWS[0], cs, len(cs), perturbed=True, trials=3,
             cutoff=np.array([0.0955, 0.5, 1.3, 4.6]), lead=np.array([0, 40, 150, 300]))
    _compare(monkeypatch, Stage(), LAWS[2], cs, len(cs), trials=2)


# ---------------------------------------------------------------------- threads (kapi.run_tasks)
def _threaded_run(monkeypatch, threads, stage, contours, batch, **kw):
    from pdilc_gym import _kernel_api as kapi

    monkeypatch.setattr(ilc, "USE_KERNELS", True)
    monkeypatch.setattr(kapi, "kernel_threads", lambda: threads)
    calls = []
    monkeypatch.setattr(kapi, "_workers", lambda n, real=kapi.__dict__["_workers"]: calls.append(n) or real(n))
    b, out = _run("numba", stage, LearningLaw("pdilc"), contours, batch, **kw)
    monkeypatch.undo()
    return out, calls


@pytest.mark.parametrize("nonlinear", [False, True], ids=["linear", "nonlinear"])
def test_members_on_threads_give_the_serial_results_bit_for_bit(monkeypatch, nonlinear):
    cfg = (StageConfig(encoder_resolution_um=0.5, noise_std_um=0.5, saturation_v=10.0, plant_perturbation=0.1)
           if nonlinear else StageConfig(plant_perturbation=0.1))
    stage = Stage(cfg)
    batch = 13  # uneven chunks; two contours and three cutoffs: several tasks per step
    contours = [make_contour("sector") if i % 3 else make_contour("parabola") for i in range(batch)]
    kw = dict(perturbed=True, lead=np.arange(batch) % 4, cutoff=np.array([0.3, 0.9, 2.7] * 4 + [0.9]),
              q=QFilter("butter"))
    serial, serial_calls = _threaded_run(monkeypatch, 1, stage, contours, batch, **kw)
    threaded, threaded_calls = _threaded_run(monkeypatch, 3, stage, contours, batch, **kw)
    assert serial_calls == [] and threaded_calls and set(threaded_calls) == {2}  # 3 threads: 2 pool workers
    for ma, mb in zip(serial, threaded, strict=True):
        np.testing.assert_array_equal(ma.finite, mb.finite)
        for name in FIELDS:
            np.testing.assert_array_equal(getattr(ma, name), getattr(mb, name), err_msg=name)


def test_run_tasks_covers_every_member_once_and_keeps_small_batches_serial(monkeypatch):
    import threading

    from pdilc_gym import _kernel_api as kapi

    seen, where = [], set()
    other_thread = threading.Event()
    hold = [True]

    def record(members, tag):
        seen.extend((tag, int(i)) for i in members)
        where.add(threading.get_ident())
        if not hold[0]:
            return
        if len(where) == 1:  # the threads take calls from a shared list: hold this one until another thread took one
            assert other_thread.wait(timeout=30), "no second thread took a call"
        else:
            other_thread.set()

    monkeypatch.setattr(kapi, "kernel_threads", lambda: 2)
    tasks = [(record, np.arange(0, 11, dtype=np.int64), ("a",)), (record, np.array([11, 12], dtype=np.int64), ("b",))]
    kapi.run_tasks(tasks)
    assert sorted(seen) == sorted([("a", i) for i in range(11)] + [("b", 11), ("b", 12)])
    assert len(where) == 2  # 13 members >= 2 x MIN_MEMBERS_PER_THREAD: two threads
    seen.clear(), where.clear()
    hold[0] = False
    small = kapi.MIN_MEMBERS_PER_THREAD * 2 - 1
    kapi.run_tasks([(record, np.arange(small, dtype=np.int64), ("c",))])
    assert sorted(seen) == [("c", i) for i in range(small)] and where == {threading.get_ident()}

    def boom(members):
        raise RuntimeError("kernel failed")

    with pytest.raises(RuntimeError, match="kernel failed"):
        kapi.run_tasks([(boom, np.arange(8, dtype=np.int64), ())])


def test_run_tasks_threads_take_calls_from_a_shared_list(monkeypatch):
    """A slow call does not hold back calls dealt in advance to its thread: the other thread takes them all."""
    import threading

    from pdilc_gym import _kernel_api as kapi

    ran, fast_done = {}, []
    all_fast = threading.Event()

    def work(members, slow):
        ran[int(members[0])] = threading.get_ident()
        if slow:  # held until the seven others are done: only another thread can have run them
            assert all_fast.wait(timeout=30), "the fast calls did not run while the slow one was held"
            return
        fast_done.append(int(members[0]))
        if len(fast_done) == 7:
            all_fast.set()

    monkeypatch.setattr(kapi, "kernel_threads", lambda: 2)
    # eight one-member calls (two threads' worth of members): the first slow, the other seven fast
    tasks = [(work, np.array([i], dtype=np.int64), (i == 0,)) for i in range(8)]
    kapi.run_tasks(tasks)
    assert sorted(ran) == list(range(8))
    assert all(ran[i] != ran[0] for i in range(1, 8))  # fixed lanes would have given the slow call's thread 3 more


def test_second_order_loop_in_registers_matches_the_generic_loop_bit_for_bit():
    """simulate_members' order-2 lane against the generic lane (the plant padded with a zero state)."""
    from pdilc_gym import _kernels

    stage = Stage(StageConfig(encoder_resolution_um=0.5, saturation_v=0.2, plant_perturbation=0.2))
    rng = np.random.default_rng(3)
    c = make_contour("sector")
    batch = 3
    plants = [stage.draw_plant(rng) for _ in range(batch)]
    ref = np.broadcast_to(np.stack([c.x_mm, c.y_mm]), (batch, 2, c.n_samples))
    a, b, cv, x0, hold, pid = stage._nonlinear_setup(ref[:, :, 0], plants)
    assert a.shape[2] == 2
    u = rng.standard_normal((batch, 2, c.n_samples))
    noise = 5e-4 * rng.standard_normal((batch, 2, c.n_samples))
    pad = np.zeros((batch, 2, 3, 3))
    pad[:, :, :2, :2] = a

    def grow(v):
        return np.concatenate([v, np.zeros(v.shape[:-1] + (1,))], axis=-1)

    fast = _kernels.simulate_loop(a, b, cv, x0, hold, pid, stage.ts_s, ref, u, noise, 5e-4, 0.2)
    generic = _kernels.simulate_loop(pad, grow(b), grow(cv), grow(x0), hold, pid, stage.ts_s, ref, u, noise, 5e-4, 0.2)
    assert 0 < np.mean(np.abs(fast[2]) >= 0.2) < 1  # the actuator limit is active part of the time
    for f, g in zip(fast, generic, strict=True):
        np.testing.assert_array_equal(f, g)


def test_nonlinear_setup_reuses_lanes_and_equals_a_fresh_setup():
    """Stage._nonlinear_setup caches each lane by (plant draw, start point): after a member gets a new
    plant and another a new start point, the batch's arrays equal those of a fresh stage bit for bit."""
    config = StageConfig(encoder_resolution_um=0.5, plant_perturbation=0.2)
    stage = Stage(config)
    rng = np.random.default_rng(12)
    plants = [stage.draw_plant(rng) for _ in range(5)]
    start = rng.uniform(-5.0, 5.0, (5, 2))
    stage._nonlinear_setup(start, plants)
    plants[1] = stage.draw_plant(rng)
    start[3] = (0.5, -2.0)
    got = stage._nonlinear_setup(start, plants)
    fresh = Stage(config)._nonlinear_setup(start.copy(), list(plants))
    assert len(stage._lane_setup_cache) == 7  # 5 lanes, then one new plant and one new start point
    for g, f in zip(got, fresh, strict=True):
        assert g.flags.c_contiguous
        np.testing.assert_array_equal(g, f)
    assert stage._nonlinear_setup(start, plants) is got  # the whole batch again: the batch cache


@pytest.mark.parametrize("threads", [1, 2])
def test_per_member_noise_is_each_generators_normal_draw(monkeypatch, threads):
    """With one generator per member, member i's noise is rng_i.normal(0, sd, (2, N)) whether it is
    drawn serially or in a thread's task (kapi.simulate_noisy): the same trial as the kernel given
    those draws, bit for bit."""
    from pdilc_gym import _kernel_api as kapi
    from pdilc_gym import _kernels

    monkeypatch.setattr(kapi, "kernel_threads", lambda: threads)
    stage = Stage(StageConfig(encoder_resolution_um=0.5, noise_std_um=0.7, saturation_v=10.0))
    c = make_contour("sector")
    batch = 9
    ref = np.broadcast_to(np.stack([c.x_mm, c.y_mm]), (batch, 2, c.n_samples))
    u = 0.05 * np.random.default_rng(2).standard_normal((batch, 2, c.n_samples))
    res = stage.simulate(ref, u, rng=[np.random.default_rng(40 + i) for i in range(batch)])
    noise = np.stack([np.random.default_rng(40 + i).normal(0.0, 0.7e-3, size=(2, c.n_samples)) for i in range(batch)])
    setup = stage._nonlinear_setup(np.ascontiguousarray(ref[:, :, 0]), [stage.nominal] * batch)
    pos, meas, _ = _kernels.simulate_loop(*setup, stage.ts_s, np.ascontiguousarray(ref), u, noise, 0.5e-3, 10.0)
    np.testing.assert_array_equal(res.position_mm, pos)
    np.testing.assert_array_equal(res.measured_mm, meas)
    assert np.std(meas - pos) > 0.3e-3  # the noise is in the measurement
    # one generator shared by several members: drawn in member order, as before threads
    shared = np.random.default_rng(7)
    gens = [shared, np.random.default_rng(8), shared] * 3
    res = stage.simulate(ref, u, rng=gens)
    shared, other = np.random.default_rng(7), np.random.default_rng(8)
    noise = np.stack([(shared, other, shared)[i % 3].normal(0.0, 0.7e-3, size=(2, c.n_samples)) for i in range(batch)])
    pos, meas, _ = _kernels.simulate_loop(*setup, stage.ts_s, np.ascontiguousarray(ref), u, noise, 0.5e-3, 10.0)
    np.testing.assert_array_equal(res.measured_mm, meas)


@pytest.mark.skipif(not hasattr(__import__("os"), "fork"), reason="needs os.fork")
def test_threads_work_in_a_forked_child(monkeypatch):
    """A child forked after the pool started (SB3's SubprocVecEnv with fork) makes its own pool."""
    import multiprocessing

    from pdilc_gym import _kernel_api as kapi

    monkeypatch.setattr(kapi, "kernel_threads", lambda: 2)
    ran = []
    kapi.run_tasks([(lambda m: ran.append(m.size), np.arange(8, dtype=np.int64), ())])
    assert ran == [4, 4] and kapi._pool is not None  # the parent's pool exists
    ctx = multiprocessing.get_context("fork")
    with ctx.Pool(1) as pool:
        assert pool.apply_async(_child_threads, ()).get(timeout=120) == [4, 4]  # a hang would be a dead pool


def _child_threads():
    from pdilc_gym import _kernel_api as kapi

    kapi.kernel_threads = lambda: 2
    ran = []
    kapi.run_tasks([(lambda m: ran.append(m.size), np.arange(8, dtype=np.int64), ())])
    return sorted(ran)


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_trial_sums_follow_the_stepped_members_and_their_arrays(backend):
    """The scalar metrics come from the sums the core accumulates (TrialMetrics.stats): after a step of
    some members, theirs are the sums of their new error arrays and the others' are unchanged, and the
    RMS and peak are the ones computed from the arrays."""
    b = ILCBatch(Stage(StageConfig(encoder_resolution_um=0.5, noise_std_um=0.5)), "pdilc", "sector", 3,
                 backend=backend)
    rng = np.random.default_rng(3)
    m0 = b.reset(rng=rng)
    g = gains_to_array(resolve_gains("paper", "sector", "pdilc"), "pdilc")
    m1 = b.step(g, rng=rng, members=[1])
    np.testing.assert_array_equal(m1.stats[[0, 2]], m0.stats[[0, 2]])
    assert not np.array_equal(m1.stats[1], m0.stats[1])
    np.testing.assert_allclose(m1.stats, trial_stats(m1.contour_error_mm, m1.axis_error_mm), rtol=1e-12, atol=0)
    ce, ax = m1.contour_error_mm, m1.axis_error_mm
    np.testing.assert_allclose(m1.contour_rms_um, 1e3 * np.sqrt(np.mean(ce**2, axis=-1)), rtol=1e-12)
    np.testing.assert_allclose(m1.axis_rms_um, 1e3 * np.sqrt(np.mean(ax**2, axis=-1)), rtol=1e-12)
    np.testing.assert_array_equal(m1.max_contour_error_um, 1e3 * ce.max(axis=-1))


def test_kernel_sums_propagate_nan_like_numpy():
    """A non-finite position gives non-finite sums and peak, the same as numpy's sum and max of the arrays
    (the distance of a NaN point is inf, its axis error NaN), never a finite number from the other samples."""
    from pdilc_gym import _kernel_api as kapi

    b = ILCBatch(Stage(), "pdilc", "sector", 2, backend="numba")
    m = b.reset()
    pos = np.array(m.position_mm)
    pos[1, 0, 700] = np.nan
    n = pos.shape[-1]
    out = kapi.TrialBuffers(pos, pos, np.empty((2, n)), np.empty((2, 2, n)), np.empty((2, 2, n)), np.empty((2, 4)))
    kapi.metrics(np.arange(2, dtype=np.int64), b._kernel_law, b._kernel_geo[0], out)
    want = trial_stats(out.contour_error_mm, out.axis_error_mm)
    assert not np.isfinite(want[1, [0, 1, 2]]).any() and np.isnan(want[1, 2]) and np.isfinite(want[0]).all()
    np.testing.assert_allclose(out.stats, want, rtol=1e-12, atol=0)  # NaN where numpy has NaN
    np.testing.assert_allclose(out.stats[0], m.stats[0], rtol=1e-12)


def _noise_rngs(form, seed):
    """The three forms of a batch's noise source: one generator per member, one for all, one shared by two."""
    if form == "one":
        return np.random.default_rng(seed)
    gens = [np.random.default_rng(seed + s) for s in range(3)]
    return gens if form == "distinct" else [gens[0], gens[0], gens[2]]


@pytest.mark.parametrize("form", ["distinct", "one", "shared"])
@pytest.mark.parametrize("members", [None, [0, 2]], ids=["all", "partial"])
def test_fused_nonlinear_step_equals_update_then_stage_simulate_then_metrics(members, form):
    """ILCBatch's nonlinear step (kapi.step_nonlinear: update, the nonlinear loop and the metrics in one
    compiled pass per member) gives bit for bit what the three parts give one after the other: kapi.update,
    the public Stage.simulate (its own noise draw, from each form of noise source) and kapi.metrics."""
    from pdilc_gym import _kernel_api as kapi
    from pdilc_gym.contours import sample_contour
    from pdilc_gym.divergence import MAX_FEEDFORWARD_V

    stage = Stage(StageConfig(encoder_resolution_um=0.5, noise_std_um=0.5, saturation_v=10.0, plant_perturbation=0.2))
    contours = [make_contour("sector"), sample_contour(np.random.default_rng(2), "smooth"), make_contour("sector")]
    b = ILCBatch(stage, "pdilc", contours, 3, QFilter("butter"), backend="numba")
    prng = np.random.default_rng(11)
    plants = [stage.draw_plant(prng) for _ in range(3)]
    b.reset(plants=plants, rng=[np.random.default_rng(s) for s in range(3)])
    g = np.tile(gains_to_array(resolve_gains("paper", "sector", "pdilc"), "pdilc"), (3, 1)) * [[0.7], [1.0], [1.3]]
    lead, cut = np.array([1, 40, 7]), np.array([0.5, 1.3, 0.5])
    b.step(g, rng=[np.random.default_rng(10 + s) for s in range(3)], q_cutoff_hz=cut, lead=lead)
    last, u = b.last, b.feedforward_v.copy()
    before = [np.array(a) for a in (last.measured_mm, last.learning_error_mm)]
    idx = np.arange(3) if members is None else np.array(members)
    fused = b.step(g, rng=_noise_rngs(form, 20), q_cutoff_hz=cut, lead=lead, members=members)
    copies = _noise_rngs(form, 20)

    state = kapi.LearningState(g, lead, u, before[0], before[1], stage.ts_s)
    new_u, finite = u.copy(), np.zeros(3, dtype=bool)
    for i in idx:
        kapi.update(np.array([i]), b._kernel_law, state, b._kernel_geo[b._member_group[i]], b._q_args(cut[i]),
                    MAX_FEEDFORWARD_V, new_u, finite)
    rng = copies if form == "one" else [copies[i] for i in idx]
    res = stage.simulate(b.reference_mm[idx], new_u[idx], [plants[i] for i in idx], rng=rng)
    n = u.shape[-1]
    out = kapi.TrialBuffers(res.position_mm, res.measured_mm, np.empty((idx.size, n)), np.empty((idx.size, 2, n)),
                            np.empty((idx.size, 2, n)), np.empty((idx.size, 4)))
    for j, i in enumerate(idx):
        kapi.metrics(np.array([j]), b._kernel_law, b._kernel_geo[b._member_group[i]], out)
    np.testing.assert_array_equal(fused.feedforward_v[idx], new_u[idx])
    np.testing.assert_array_equal(fused.finite[idx], finite[idx])
    for name, want in (("position_mm", out.position_mm), ("measured_mm", out.measured_mm),
                       ("contour_error_mm", out.contour_error_mm), ("learning_error_mm", out.learning_error_mm),
                       ("axis_error_mm", out.axis_error_mm), ("stats", out.stats)):
        np.testing.assert_array_equal(getattr(fused, name)[idx], want, err_msg=name)


def test_a_noise_source_that_is_not_a_generator_is_refused_before_any_work():
    """A legacy RandomState (or anything else) among the members' noise sources: a ValueError naming it,
    and the batch's last trial, feedforward and trial count unchanged (the env overwrites the last
    trial's arrays in place: nothing may be written before the error)."""
    stage = Stage(StageConfig(encoder_resolution_um=0.5, noise_std_um=0.5))
    b = ILCBatch(stage, "pdilc", "sector", 2, backend="numba", overwrite_last=True)
    before = b.reset(rng=np.random.default_rng(0))
    kept = [np.array(a) for a in (before.position_mm, before.contour_error_mm, b.feedforward_v)]
    g = np.tile(gains_to_array(resolve_gains("paper", "sector", "pdilc"), "pdilc"), (2, 1))
    with pytest.raises(ValueError, match="numpy.random.Generator objects .* got RandomState"):
        b.step(g, rng=[np.random.default_rng(1), np.random.RandomState(2)])
    assert b.trial == 0 and b.last is before
    for a, k in zip((before.position_mm, before.contour_error_mm, b.feedforward_v), kept, strict=True):
        np.testing.assert_array_equal(a, k)
    with pytest.raises(ValueError, match="numpy.random.Generator objects"):
        stage.simulate(b.reference_mm, np.zeros((2, 2, b.n_samples)), rng=[np.random.default_rng(1), None])


def test_a_pickled_stage_leaves_its_set_up_caches_out():
    """Stage's set-up caches (one entry per plant draw a batch has met) do not travel in a pickle, and
    the unpickled stage sets up the same arrays."""
    import pickle

    stage = Stage(StageConfig(encoder_resolution_um=0.5, plant_perturbation=0.2))
    rng = np.random.default_rng(1)
    plants = [stage.draw_plant(rng) for _ in range(40)]
    start = rng.uniform(-5.0, 5.0, (40, 2))
    got = stage._nonlinear_setup(start, plants)
    assert len(stage._lane_setup_cache) == 40
    copy = pickle.loads(pickle.dumps(stage))
    assert "_lane_setup_cache" not in copy.__dict__ and "_setup_cache" not in copy.__dict__
    assert len(pickle.dumps(stage)) < len(pickle.dumps(plants)) / 4  # the draws are not in it
    for a, b in zip(got, copy._nonlinear_setup(start, pickle.loads(pickle.dumps(plants))), strict=True):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("r_mm", [1.0, 1e-151])  # r^2 = 1e-302: every h of the arc is below the slope's floor
@pytest.mark.parametrize("end", [0.5, 1.0])  # the arc's x range: half the circle's, or to its vertical tangents
def test_arc_y_ref_takes_one_root_with_the_slope_floor(r_mm, end):
    """The arc's y_ref(x) reuses the height's root in the slope: bit for bit the two roots of the reference
    formula, y = cy + up sqrt(max(h, 0)) and slope = -dx / (up sqrt(max(h, 1e-300))), h = r^2 - dx^2,
    inside the arc, at its ends (h = 0 at a vertical tangent), below the floor and on the tangent-line
    extension beyond the ends (where the slope counts)."""
    from pdilc_gym import _kernels

    cx, cy = 0.0, 0.0  # (an offset would absorb the extension of the tiny circle)
    for up in (1.0, -1.0):
        p = np.zeros((1, _kernels.N_PARAMS))
        p[0, [0, 1, 2, 13, 18, 19]] = cx, cy, r_mm, up, cx - end * r_mm, cx + end * r_mm
        xs = cx + r_mm * np.concatenate([np.linspace(-1.5, 1.5, 301), [-end, end, -end + 1e-15, end - 1e-15]])
        ys = r_mm * np.linspace(-1.0, 1.0, xs.size)
        got = np.empty(xs.size)
        _kernels._y_ref_into(np.array([_kernels.ARC]), p, np.zeros(0), np.zeros(1, dtype=np.int64),
                             np.array([0]), np.array([xs.size]), xs, ys, got)
        xc = np.clip(xs, cx - end * r_mm, cx + end * r_mm)
        dx = xc - cx
        h = r_mm * r_mm - dx * dx
        y = cy + up * np.sqrt(np.maximum(h, 0.0))
        slope = -dx / (up * np.sqrt(np.maximum(h, 1e-300)))
        np.testing.assert_array_equal(got, (y + slope * (xs - xc)) - ys)
        assert np.isfinite(got).all()
        beyond = xs != xc
        assert np.any(beyond & (h == 0.0)) if end == 1.0 else np.any(beyond & (0 < h) & ((h < 1e-300) == (r_mm < 1)))


def test_nonlinear_lanes_of_two_members_in_one_loop_are_each_members_alone():
    """Second-order plants: the compiled nonlinear trial runs two members' lanes in one loop (_lane2_quad);
    each member's position, measurement and voltage are bit for bit those of the member run alone (its
    own lanes' loop), with perturbed plants, start points, encoder, noise and saturation that clips."""
    from pdilc_gym import _kernel_api as kapi

    stage = Stage(StageConfig(encoder_resolution_um=0.5, noise_std_um=0.5, saturation_v=0.3, plant_perturbation=0.2))
    rng = np.random.default_rng(3)
    plants = [stage.draw_plant(rng) for _ in range(5)]
    ref = np.stack([np.stack([c.x_mm, c.y_mm]) for c in map(make_contour, ["sector", "parabola"] * 2 + ["sector"])])
    loop = stage._nonlinear_loop(ref, plants)
    assert loop.a_mat.shape[2] == 2  # the paper's plants: second order
    u = 0.5 * rng.standard_normal(ref.shape)  # beyond the 0.3 V limit: the saturation clips
    noise = 5e-4 * rng.standard_normal(ref.shape)

    def run(groups):
        out = [np.full(ref.shape, np.nan) for _ in range(3)]
        for g in groups:
            kapi.simulate(np.array(g, dtype=np.int64), loop.a_mat, loop.b_vec, loop.c_vec, loop.x0, loop.u_hold, loop.pid,
                          stage.ts_s, ref, u, noise, loop.resolution_mm, 0.3, *out)
        return out

    together, alone = run([[0, 1, 2, 3, 4]]), run([[i] for i in range(5)])
    for a, b in zip(together, alone, strict=True):
        assert np.isfinite(a).all()
        np.testing.assert_array_equal(a, b)
    assert np.any(np.abs(together[2]) == 0.3)  # the voltage clipped
