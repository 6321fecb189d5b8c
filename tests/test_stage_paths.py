"""Every simulation path of the stage agrees with python-control on every plant the stage accepts.

A family of user plants (python-control TF and SS, continuous and discrete, orders 1-4, relative
degree 1-3, integrating, non-minimum phase, lightly damped, several PID gains) is run through

* the linear path (``Stage.simulate`` on an ideal stage: two ``lfilter`` calls per axis), checked
  against ``control.forced_response`` of the discrete closed loops built by python-control, and
* the nonlinear path (the compiled per-sample loop), forced on with nonlinearities that have no
  effect (saturation 1e9 V, ideal encoder, zero noise), checked against the linear path,

both to 1e-9 relative, from a start at rest away from the origin. Plants the loop cannot simulate
are refused when the stage is built (direct feedthrough), and so are loops whose transfer-function form
is numerically unsound (``closed_loop_tf_error`` above 1e-7); the loops accepted near that limit meet
forced_response to 1e-7.
"""

import numpy as np
import pytest

from pdilc_gym.stage import PIDGains, Stage, StageConfig, pid_polynomials

control = pytest.importorskip("control")

TS = 0.005
N = 2000
RTOL = 1e-9
s = control.tf("s")


def _dz(num, den):
    return control.tf(num, den, TS)


#: (name, plant, PID gains): every one is accepted by the stage (stable closed loop, strictly proper).
FAMILY = [
    ("tf1-first-order", 50 / (s + 5), PIDGains(0.3, 2.0, 0.0)),
    ("tf2-integrator", 20 / (s * (s + 10)), PIDGains(2.0, 0.0, 0.1)),
    ("tf2-lightly-damped", 400 / (s**2 + 0.4 * s + 400), PIDGains(0.1, 2.0, 0.2)),
    ("tf2-nmp-reldeg1", 10 * (-s + 5) / ((s + 2) * (s + 10)), PIDGains(0.3, 2.0, 0.0)),
    ("tf3-reldeg3", 1000 / ((s + 10) * (s**2 + 6 * s + 100)), PIDGains(1.0, 3.0, 0.01)),
    ("tf3-reldeg2-zero", 200 * (s + 4) / ((s + 1) * (s + 8) * (s + 20)), PIDGains(3.0, 0.8, 0.05)),
    ("tf4-reldeg4", 2.4e6 / ((s + 10) * (s + 20) * (s + 30) * (s + 40)), PIDGains(0.3, 1.0, 0.0)),
    ("tf3-double-integrator-lead", 50 * (s + 2) / (s**2 * (s + 20)), PIDGains(2.0, 0.0, 0.5)),
    ("ss2-continuous", control.ss([[0, 1], [-40, -3]], [[0], [1]], [[80, 0]], [[0]]), PIDGains(0.5, 2.0, 0.0)),
    ("ss3-continuous-modal", control.ss(np.diag([-1.0, -7.0, -30.0]), [[1], [2], [3]], [[5, -2, 40]], [[0]]),
     PIDGains(0.01, 2.0, 0.005)),
    ("dtf1", _dz([0.02], [1, -0.98]), PIDGains(3.0, 0.8, 0.05)),
    ("dtf2-reldeg2", _dz([0.0, 0.0, 0.002], [1, -1.85, 0.86]), PIDGains(1.0, 1.0, 0.0)),
    ("dtf3-reldeg1", _dz([0.01, 0.005, -0.002], [1, -2.5, 2.09, -0.585]), PIDGains(0.5, 0.5, 0.0)),
    ("dss2", control.ss([[0.9, 0.1], [0.0, 0.8]], [[0], [0.1]], [[1, 0.5]], [[0]], TS), PIDGains(2.0, 1.0, 0.0)),
    ("dtf2-integrator", _dz([0.0, 0.001, 0.0009], [1, -1.9, 0.9]), PIDGains(1.0, 0.0, 0.02)),
    ("paper-x-as-tf", None, PIDGains(3.0, 0.8, 0.05)),
]


def _closed_loops(plant, pid, ts=TS):
    """Discrete closed loops reference -> position and feedforward -> position, built by python-control
    in state space (ZOH by the matrix exponential), so no high-order polynomial is formed."""
    pd = control.ss(plant)
    if pd.dt in (0, None):
        pd = control.c2d(pd, ts, "zoh")
    b, _ = pid_polynomials(pid, ts)
    c = control.ss(control.tf(b, [1.0, -1.0, 0.0], ts))  # (b0 z^2 + b1 z + b2) / (z^2 - z)
    return control.feedback(pd * c, 1), control.feedback(pd, c)


def _inputs():
    t = np.arange(N) * TS
    ref_dev = 2.0 * (1 - np.cos(2 * np.pi * 0.3 * t)) + 0.2 * t
    u_ff = 0.05 * np.sin(2 * np.pi * 1.3 * t) + 0.02 * np.random.default_rng(3).normal(size=N)
    return t, ref_dev, u_ff


def _stage(plant, pid, **kw):
    if plant is None:
        from pdilc_gym.stage import PAPER_PLANT_X

        plant = control.tf(*PAPER_PLANT_X)
    return Stage(StageConfig(plant_x=plant, pid_x=pid, **kw)), plant


def _rel_err(a, b):
    return np.abs(a - b).max() / max(np.abs(b).max(), 1e-300)


@pytest.mark.parametrize("name,plant,pid", FAMILY, ids=[f[0] for f in FAMILY])
def test_linear_path_matches_forced_response(name, plant, pid):
    stage, plant = _stage(plant, pid)
    t, ref_dev, u_ff = _inputs()
    t_ref, t_ff = _closed_loops(plant, pid)
    expected = (control.forced_response(t_ref, T=t, U=ref_dev).outputs
                + control.forced_response(t_ff, T=t, U=u_ff).outputs)
    ref = np.zeros((1, 2, N))
    ref[0, 0] = 5.0 + ref_dev  # starts at rest at 5 mm
    ref[0, 1] = -3.0
    uu = np.zeros((1, 2, N))
    uu[0, 0] = u_ff
    with np.errstate(all="raise"):
        pos = stage.simulate(ref, uu).position_mm
    assert _rel_err(pos[0, 0] - 5.0, expected) <= RTOL
    np.testing.assert_allclose(pos[0, 1], -3.0, atol=1e-12)


@pytest.mark.parametrize("name,plant,pid", FAMILY, ids=[f[0] for f in FAMILY])
def test_nonlinear_path_with_inactive_nonlinearities_equals_linear_path(name, plant, pid):
    _, ref_dev, u_ff = _inputs()
    ref = np.zeros((2, 2, N))
    ref[:, 0] = 5.0 + ref_dev
    ref[:, 1] = -3.0 + 0.5 * ref_dev[::-1] - 0.5 * ref_dev[-1]
    uu = np.zeros((2, 2, N))
    uu[0, 0] = u_ff
    uu[1, 1] = -u_ff
    lin_stage, _ = _stage(plant, pid)
    lin = lin_stage.simulate(ref, uu).position_mm
    for kw in ({"saturation_v": 1e9}, {"saturation_v": 1e9, "noise_std_um": 0.0, "encoder_resolution_um": 0.0}):
        nl_stage, _ = _stage(plant, pid, **kw)
        assert not nl_stage.config.is_linear
        with np.errstate(all="raise"):
            nl = nl_stage.simulate(ref, uu)
        for ax in range(2):
            assert _rel_err(nl.position_mm[:, ax] - ref[:, ax, :1], lin[:, ax] - ref[:, ax, :1]) <= RTOL, (name, ax)
        np.testing.assert_array_equal(nl.measured_mm, nl.position_mm)


def test_nonlinear_path_with_zero_noise_through_a_generator_equals_linear_path():
    """noise_std_um > 0 is needed to draw; a tiny noise changes the result by about its size only."""
    _, ref_dev, u_ff = _inputs()
    ref = np.stack([5.0 + ref_dev, -3.0 + 0 * ref_dev])[None]
    uu = np.stack([u_ff, -u_ff])[None]
    lin = Stage().simulate(ref, uu).position_mm
    nl = Stage(StageConfig(noise_std_um=1e-9)).simulate(ref, uu, rng=np.random.default_rng(0)).position_mm
    assert np.abs(nl - lin).max() < 1e-8  # 1e-12 mm noise through the loop


@pytest.mark.parametrize("plant", [
    (s + 3) / (s + 1),
    control.ss([[-2.0]], [[1.0]], [[1.0]], [[0.5]]),
    control.tf([0.5, 0.1], [1, -0.9], TS),
], ids=["continuous-tf-biproper", "continuous-ss-with-D", "discrete-tf-biproper"])
def test_plants_with_direct_feedthrough_are_refused(plant):
    with pytest.raises(ValueError, match="direct feedthrough"):
        Stage(StageConfig(plant_x=plant))


#: (name, plant, PID gains, ts_s): loops the stage refuses, their sampled closed loop too ill-conditioned
#: as a transfer function (the form the linear path and the compiled trial filter with): its error
#: against the state-space form (``closed_loop_tf_error``) is 4e-5, 2e-6 and 6e-6 relative, above the
#: limit 1e-7. At Ts = 5 ms, the first and third read 2.4e-8 and 1.6e-9: accepted, and the linear path
#: meets forced_response there to 1e-7 relative.
UNSOUND = [
    ("tf4-lightly-damped-1ms", 4e4 / ((s**2 + 0.8 * s + 100) * (s**2 + 4 * s + 400)), PIDGains(0.01, 0.8, 0.005), 0.001),
    ("tf4-reldeg1-nmp", 30 * (s + 3) * (s**2 - s + 9) / ((s + 1) * (s + 5) * (s**2 + 2 * s + 50)),
     PIDGains(0.05, 0.5, 0.0), TS),
    ("tf4-reldeg2-nmp-1ms", 2e3 * (-s + 30) * (s + 6) / ((s + 5) * (s + 15) * (s**2 + 20 * s + 400)),
     PIDGains(0.03, 0.5, 0.0), 0.001),
]


@pytest.mark.parametrize("name,plant,pid,ts", UNSOUND, ids=[f[0] for f in UNSOUND])
def test_numerically_unsound_closed_loops_are_refused_at_config(name, plant, pid, ts):
    with pytest.raises(ValueError, match=r"plant_x under pid_x = .* is numerically unsound: .* differs from its "
                                         r"state-space form by [0-9.e-]+ relative \(limit 1e-07\)"):
        StageConfig(plant_x=plant, pid_x=pid, ts_s=ts)


@pytest.mark.parametrize("name,ts", [("tf4-lightly-damped", TS), ("tf4-reldeg2-nmp", TS), ("paper", 0.001),
                                     ("paper", 0.002)])
def test_sound_loops_near_the_limit_meet_forced_response(name, ts):
    """Loops accepted below the limit (the paper's stage sampled at 1 kHz and 500 Hz, the two fourth-order
    plants at 5 ms): the linear path meets python-control's state-space closed loops to 1e-7 relative."""
    from pdilc_gym.stage import PAPER_PLANT_X

    plant, pid = {"tf4-lightly-damped": UNSOUND[0][1:3], "tf4-reldeg2-nmp": UNSOUND[2][1:3],
                  "paper": (control.tf(*PAPER_PLANT_X), PIDGains(3.0, 0.8, 0.05))}[name]
    stage = Stage(StageConfig(plant_x=plant, pid_x=pid, ts_s=ts))
    n = int(round(N * TS / ts))
    t = np.arange(n) * ts
    ref_dev = 2.0 * (1 - np.cos(2 * np.pi * 0.3 * t)) + 0.2 * t
    u_ff = 0.05 * np.sin(2 * np.pi * 1.3 * t)
    t_ref, t_ff = _closed_loops(plant, pid, ts)
    expected = (control.forced_response(t_ref, T=t, U=ref_dev).outputs
                + control.forced_response(t_ff, T=t, U=u_ff).outputs)
    ref = np.zeros((1, 2, n))
    ref[0, 0] = 5.0 + ref_dev
    uu = np.zeros((1, 2, n))
    uu[0, 0] = u_ff
    pos = stage.simulate(ref, uu).position_mm
    assert _rel_err(pos[0, 0] - 5.0, expected) <= 1e-7


def test_pd_controller_is_not_refused_as_unstable():
    """ki = 0: the PID's integrator pole at z = 1 cancels its numerator zero; kept, the loop had a
    closed-loop pole on the unit circle and every PD controller was refused as unstable."""
    stage = Stage(StageConfig(plant_x=20 / (s * (s + 10)), pid_x=PIDGains(2.0, 0.0, 0.1)))
    assert np.abs(stage.axes[0].closed_loop_poles).max() < 0.999
    assert stage.axes[0].markov_pid(3).tolist() == pytest.approx([2.0 + 0.1 / TS, -0.1 / TS, 0.0])


def test_integrating_plant_starts_at_rest_off_the_origin():
    """The nonlinear path's start state: before, the least-norm state with output y0 (not an equilibrium
    for a double integrator: the stage drifted by 37 % of the motion); now the rest state."""
    stage = Stage(StageConfig(plant_x=50 * (s + 2) / (s**2 * (s + 20)), pid_x=PIDGains(2.0, 0.0, 0.5),
                              saturation_v=1e9))
    ref = np.zeros((1, 2, 400))
    ref[0, 0] = 7.0
    res = stage.simulate(ref, np.zeros((1, 2, 400)))
    np.testing.assert_allclose(res.position_mm[0, 0], 7.0, atol=1e-12)
    np.testing.assert_allclose(res.voltage_v[0, 0], 0.0, atol=1e-9)  # no holding voltage for an integrator
