"""Torque-speed envelope model: Table 5.2 check, contracts, smooth variant, eq. 4.6 limit."""

from __future__ import annotations

import math
import warnings

import casadi
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ecobench.errors import InputError
from ecobench.models.torque_limit import (
    active_lines,
    breakpoints_mps,
    envelope_nm,
    envelope_pieces,
    local_line,
    power_limited_torque_nm,
    section_breakpoints_mps,
    section_zero_torque_speed_mps,
    smooth_torque_limit_nm,
    torque_limit,
    torque_limit_nm,
    zero_torque_speed_mps,
)
from ecobench.params.presets import load_preset
from ecobench.params.schema import TorqueLimit
from ecobench.synth.torque_limit import TABLE_5_2

M, B = (np.array(c) for c in zip(*TABLE_5_2))


@pytest.fixture
def bench():
    return load_preset("test-bench").torque_limit


def test_table_5_2_uses_all_five_lines_with_the_published_breakpoints():
    assert sorted(active_lines(M, B, 98.0)) == [0, 1, 2, 3, 4]
    assert breakpoints_mps(M, B, 98.0) == pytest.approx([3.77, 4.61, 5.87, 7.96], abs=0.01)
    assert zero_torque_speed_mps(M, B) == pytest.approx(14.0, abs=0.01)


def test_table_5_2_pieces_in_speed_order(bench):
    pieces = envelope_pieces(M, B, 98.0)
    assert [p.kind for p in pieces] == ["torque_max"] + ["line"] * 5 + ["zero"]
    assert [p.line for p in pieces[1:6]] == [4, 3, 2, 1, 0]  # steepest line at the lowest speeds
    assert pieces[0].end_mps == pytest.approx((443.03 - 98.0) / 97.18)
    assert all(a.end_mps == c.start_mps for a, c in zip(pieces, pieces[1:]))
    assert section_breakpoints_mps(bench) == pytest.approx(breakpoints_mps(M, B, 98.0))
    assert section_zero_torque_speed_mps(bench) == pytest.approx(zero_torque_speed_mps(M, B))


def test_envelope_contract(bench):
    v = np.linspace(0, 20, 2001)
    t = torque_limit_nm(v, bench)
    assert t.shape == v.shape
    assert (t >= 0).all() and (t <= 98.0).all()
    assert (np.diff(t) <= 1e-12).all()  # never rises with speed
    assert t[0] == 98.0 and t[-1] == 0.0
    assert torque_limit_nm(np.full((3, 4), 5.0), bench).shape == (3, 4)
    assert float(torque_limit(5.0, load_preset("test-bench"))) == pytest.approx(-10.81 * 5 + 94.57)


def test_unused_line_is_reported_absent():
    m = np.append(M, -5.0)
    b = np.append(B, 20.0)  # below the envelope everywhere
    assert 5 not in active_lines(m, b, 98.0)
    assert envelope_nm([4.0, 9.0], m, b, 98.0) == pytest.approx(envelope_nm([4.0, 9.0], M, B, 98.0))


def test_zero_torque_speed_infinite_when_a_line_never_falls():
    assert math.isinf(zero_torque_speed_mps([-2.0, 0.5], [20.0, 1.0]))
    assert math.isinf(zero_torque_speed_mps([-2.0, 0.0], [20.0, 3.0]))
    assert zero_torque_speed_mps([-2.0, 0.0], [20.0, -3.0]) == pytest.approx(10.0)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.floats(-100, -0.5), st.floats(1, 400)), min_size=1, max_size=6), st.floats(10, 200))
def test_pieces_agree_with_the_envelope(lines, t_max):
    m, b = (np.array(c) for c in zip(*lines))
    for p in envelope_pieces(m, b, t_max):
        end = p.end_mps if math.isfinite(p.end_mps) else p.start_mps + 5.0
        mid = 0.5 * (p.start_mps + end)
        expected = {"torque_max": t_max, "zero": 0.0}.get(p.kind)
        if expected is None:
            expected = m[p.line] * mid + b[p.line]
        assert float(envelope_nm(mid, m, b, t_max)) == pytest.approx(expected, abs=1e-6 * max(1.0, t_max))


def test_smooth_variant_is_close_and_quiet_at_any_speed(bench):
    v = np.linspace(0, 500, 5001)
    k = 5.0
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        smooth = smooth_torque_limit_nm(v, bench, k)
    exact = torque_limit_nm(v, bench)
    assert np.isfinite(smooth).all()
    assert np.max(np.abs(smooth - exact)) <= (math.log(5) + 2 * math.log(2)) / k


def test_smooth_variant_in_casadi_has_the_right_gradient(bench):
    x = casadi.SX.sym("v")
    expr = smooth_torque_limit_nm(x, bench, 2.0, xp=casadi)
    f = casadi.Function("f", [x], [expr, casadi.gradient(expr, x)])
    for v in (2.0, 5.0, 9.0, 13.0, 40.0):
        val, grad = (float(a) for a in f(v))
        h = 1e-5
        fd = (float(smooth_torque_limit_nm(v + h, bench, 2.0)) - float(smooth_torque_limit_nm(v - h, bench, 2.0))) / (2 * h)
        assert val == pytest.approx(float(smooth_torque_limit_nm(v, bench, 2.0)))
        assert grad == pytest.approx(fd, rel=1e-4, abs=1e-6)
    assert float(f(9.0)[1]) == pytest.approx(-2.92, abs=0.05)


def test_empty_section_is_t_max():
    section = TorqueLimit(torque_max_nm=50.0, speed_max_mps=10.0)
    assert torque_limit_nm([1.0, 20.0], section) == pytest.approx([50.0, 50.0])
    assert float(smooth_torque_limit_nm(3.0, section)) == 50.0


def test_power_limit_is_shaft_torque_of_eq_4_6():
    # T = P * eta / omega, omega in rad/s: 1000 W at 300 rpm with eta 0.9 -> 900 / 31.416
    assert float(power_limited_torque_nm(300.0, 1000.0, 1.0, 1.0, 0.9)) == pytest.approx(900 / (300 * 2 * math.pi / 60))
    t = power_limited_torque_nm(np.array([0.0, 100.0, 200.0]), 1200.0, 0.95, 0.98, 0.9)
    assert math.isinf(t[0]) and t[1] == pytest.approx(2 * t[2])


@pytest.mark.parametrize("kwargs", [dict(eta_mot=90.0), dict(eta_bat=0.0), dict(power_max_w=-5.0)])
def test_power_limit_refuses_bad_inputs(kwargs):
    args = dict(power_max_w=1000.0, eta_bat=0.95, eta_inv=0.98, eta_mot=0.9) | kwargs
    with pytest.raises(InputError):
        power_limited_torque_nm(100.0, **args)
    with pytest.raises(InputError, match="negative"):
        power_limited_torque_nm(-1.0, 1000.0, 0.9, 0.9, 0.9)


def test_local_line_reproduces_the_envelope(bench):
    for v in (0.5, 3.6, 4.0, 5.0, 7.0, 10.0, 13.0, 20.0):
        m, b = local_line(v, bench)
        assert m * v + b == pytest.approx(float(torque_limit_nm(v, bench)))
    assert local_line(1.0, bench) == (0.0, 98.0) and local_line(20.0, bench) == (0.0, 0.0)
    # the wrong reading (every line as an upper bound) is infeasible at 5 m/s
    assert float(np.min(M * 5.0 + B)) < 0 < float(torque_limit_nm(5.0, bench))
