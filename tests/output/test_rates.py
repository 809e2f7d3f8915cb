"""The written-out conversion of offboard/output/rates.py against the vector form it replaced, bit for bit.

``PiRateSetpoint.rate_values`` (with :class:`DeadTimePredictor`) and ``TorqueTrim.step`` are plain float
arithmetic on the control cycle's hot path (docs/cpu.md). The reference below is the previous implementation,
kept verbatim in its operations: generator ``_finite`` checks, ``RateSetpointModel.rate_setpoint`` through
``_mat_vec`` / ``_cross``, the builtins ``min`` / ``max``, a copy of the deque per axis. Every result must keep its
bits (``float.hex``), over random inertias (full 3 × 3), dead times, limits, clipping and external torques.
"""

from __future__ import annotations

import math
from collections import deque

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from offboard.output.rates import PiRateSetpoint, RateSetpointModel, TorqueTrim
from offboard.output.thrust import SetpointError, ThrustModel


# ------------------------------------------------------------------------------------------ the reference
def _finite(values):
    out = tuple(float(v) for v in values)
    if not all(math.isfinite(v) for v in out):
        raise SetpointError("non-finite")
    return out


def _mv(M, v):
    return (M[0][0] * v[0] + M[0][1] * v[1] + M[0][2] * v[2], M[1][0] * v[0] + M[1][1] * v[1] + M[1][2] * v[2],
            M[2][0] * v[0] + M[2][1] * v[1] + M[2][2] * v[2])


def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


class _RefPredictor:
    def __init__(self, d, tc):
        self.dead_times, self.time_constants, self.active, self.sent = d, tc, max(d) > 0.0, deque()

    def record(self, t, sp, off):
        sent = self.sent
        if sent and t < sent[-1][0]:
            sent.clear()
        sent.append((float(t), tuple(float(x) for x in sp), tuple(float(x) for x in off)))
        while len(sent) > 1 and sent[1][0] <= t - max(self.dead_times):
            sent.popleft()

    def predict(self, t, rates, bias):
        out = [float(r) for r in rates]
        sent = self.sent
        if not self.active or not sent:
            return tuple(out)
        for i in range(3):
            d, tau = self.dead_times[i], self.time_constants[i]
            if d <= 0.0:
                continue
            start, k = t - d, 0
            while k + 1 < len(sent) and sent[k + 1][0] <= start:
                k += 1
            if sent[k][0] > start:
                continue
            b = 0.0 if bias is None else float(bias[i])
            w, s = out[i], t
            cur = sent[k][1][i] if bias is None else sent[k][1][i] + sent[k][2][i] + b
            for tk, uk, ok in list(sent)[k + 1:]:
                if tk >= t:
                    break
                sw = tk + d
                w = cur + (w - cur) * math.exp(-(sw - s) / tau)
                s, cur = sw, (uk[i] if bias is None else uk[i] + ok[i] + b)
            out[i] = cur + (w - cur) * math.exp(-(t + d - s) / tau)
        return tuple(out)


class _RefPi:
    def __init__(self, model, conv):
        self.m, self.c = model, conv  # the model's constants, the converter's (zoh, inv_ti, e_limit)
        self.pred = _RefPredictor(conv.predictor.dead_times, model.time_constants)
        self.integral, self._t, self._last_e = [0.0, 0.0, 0.0], None, (0.0, 0.0, 0.0)

    def _model(self, torque, rates):
        tq, w = _finite(torque), _finite(rates)
        c = _cross(w, _mv(self.m.inertia, w))
        a = _mv(self.m._Jinv, (tq[0] - c[0], tq[1] - c[1], tq[2] - c[2]))
        req = [w[i] + self.m.time_constants[i] * a[i] for i in range(3)]
        out = [min(max(req[i], -self.m.max_rate[i]), self.m.max_rate[i]) for i in range(3)]
        if not all(math.isfinite(v) for v in req):
            raise SetpointError("overflow")
        return out, [req[i] - out[i] for i in range(3)]

    def rate_setpoint(self, torque, rates, t, ext):
        if self._t is not None:
            dt = min(max(t - self._t, 0.0), 0.1)
            for i in range(3):
                lim = self.c.e_limit[i]
                self.integral[i] = min(max(self.integral[i] + self._last_e[i] * dt, -lim), lim)
        self._t = t
        transit = None
        if self.pred.active:
            bias = None
            if ext is not None:
                a_e = _mv(self.m._Jinv, _finite(ext))
                tr, dd = self.m.time_constants, self.pred.dead_times
                bias = tuple((tr[i] + dd[i]) * a_e[i] for i in range(3))
                transit = tuple(-dd[i] * a_e[i] for i in range(3))
            rates = self.pred.predict(t, _finite(rates), bias)
        w_loop = tuple(float(x) for x in rates)
        if transit is not None:
            rates = tuple(w_loop[i] + transit[i] for i in range(3))
        b_out, b_clip = self._model(torque, rates)
        w = rates if transit is not None else w_loop
        z, inv_ti, mr = self.c.zoh, self.c.inv_ti, self.m.max_rate
        req = [w[i] + z[i] * (b_out[i] + b_clip[i] - w[i]) - self.integral[i] * inv_ti[i] for i in range(3)]
        out = [min(max(req[i], -mr[i]), mr[i]) for i in range(3)]
        if not all(math.isfinite(v) for v in req):
            raise SetpointError("overflow")
        self._last_e = tuple(out[i] - w_loop[i] for i in range(3))
        if self.pred.active:
            self.pred.record(t, out, tuple(self.integral[i] * inv_ti[i] for i in range(3)))
        return tuple(out), tuple(req)


class _RefTrim:
    def __init__(self, J, d, gain, bw, lim):
        self.J, self.d, self.gain, self.bw, self.lim = J, d, gain, bw, lim
        self.reset()
        self.p, self.drive = [0.0, 0.0, 0.0], (0.0, 0.0, 0.0)

    def reset(self):
        self.trim, self.residual, self._t, self.asked = [0.0, 0.0, 0.0], (0.0, 0.0, 0.0), None, deque()

    def _asked_at(self, t, i):
        v = self.asked[0][1][i]
        for tk, a in self.asked:
            if tk > t:
                break
            v = a[i]
        return v

    def step(self, t, torque, rates, ext, hold):
        tq, w, te = _finite(torque), _finite(rates), _finite(ext)
        h = _mv(self.J, w)
        if self._t is None or t < self._t:
            self.reset()
            self.p = list(h)
        else:
            dt = min(t - self._t, 0.1)
            r0 = self.residual
            for i in range(3):
                self.p[i] += (self.drive[i] + self._asked_at(t - self.d[i], i) + r0[i]) * dt
            r = tuple(self.bw * (h[i] - self.p[i]) for i in range(3))
            if not hold:
                for i in range(3):
                    self.trim[i] = min(max(self.trim[i] - self.gain * r[i] * dt, -self.lim), self.lim)
            self.residual = r
        self._t = t
        g = _cross(w, h)
        self.drive = (te[0] - g[0], te[1] - g[1], te[2] - g[2])
        self.asked.append((t, tq))
        while len(self.asked) > 1 and self.asked[1][0] <= t - max(self.d):
            self.asked.popleft()
        return tuple(tq[i] + self.trim[i] for i in range(3))


# ------------------------------------------------------------------------------------------ the properties
def _bits(values):
    return [float(v).hex() for v in values]


_small = st.floats(-3.0, 3.0, allow_nan=False, allow_infinity=False)
_vec = st.tuples(_small, _small, _small)


@st.composite
def _inertia(draw):
    """A symmetric positive definite J [kg m²] (diagonally dominant), full 3 × 3 or diagonal."""
    d = [draw(st.floats(0.01, 0.2)) for _ in range(3)]
    if draw(st.booleans()):
        return ((d[0], 0.0, 0.0), (0.0, d[1], 0.0), (0.0, 0.0, d[2]))
    o = [draw(st.floats(-0.003, 0.003)) for _ in range(3)]
    return ((d[0], o[0], o[1]), (o[0], d[1], o[2]), (o[1], o[2], d[2]))


@settings(max_examples=60, deadline=None)
@given(J=_inertia(), dead=st.tuples(*[st.sampled_from([0.0, 0.008, 0.02, 0.033])] * 3),
       ti=st.one_of(st.none(), st.tuples(*[st.floats(0.05, 2.0)] * 3)), limit=st.sampled_from([None, 0.05, 0.3]),
       max_rate=st.sampled_from([(3.8, 3.8, 3.5), (0.4, 0.4, 0.3)]), sensed=st.booleans(),
       tc=st.sampled_from([(0.03, 0.035, 0.1), (0.045, 0.045, 0.35), (0.05, 0.05, 0.05)]),
       steps=st.lists(st.tuples(_vec, _vec, _vec, st.one_of(st.floats(0.0, 0.012), st.just(0.2))), min_size=1,
                      max_size=25))
def test_rate_values_keep_the_bits_of_the_vector_form(J, dead, ti, limit, max_rate, sensed, tc, steps):
    model = RateSetpointModel(J, tc, max_rate)
    conv = PiRateSetpoint(model, ti, 0.004, limit, dead)
    ref = _RefPi(model, conv)
    t = 1.0
    for torque, rates, ext, dt in steps:
        t += dt
        e = ext if sensed else None
        out, req = ref.rate_setpoint(torque, rates, t, e)
        got = conv.rate_values(torque, rates, t, e)
        assert _bits(got) == _bits(out + req)
    # the wrapped form: the same rates, and the clip reported as the reference's requested minus sent
    conv2 = PiRateSetpoint(model, ti, 0.004, limit, dead)
    ref2 = _RefPi(model, PiRateSetpoint(model, ti, 0.004, limit, dead))
    t = 1.0
    for torque, rates, ext, dt in steps:
        t += dt
        e = ext if sensed else None
        out, req = ref2.rate_setpoint(torque, rates, t, e)
        r = conv2.rate_setpoint(torque, rates, t, e)
        assert _bits(r.rates) == _bits(out)
        assert _bits(r.clipped) == _bits(tuple(req[i] - out[i] for i in range(3)))
        assert r.saturated == any(req[i] - out[i] != 0.0 for i in range(3))


@settings(max_examples=40, deadline=None)
@given(J=_inertia(), ti=st.one_of(st.none(), st.tuples(*[st.floats(0.05, 2.0)] * 3)),
       steps=st.lists(st.tuples(_vec, _vec, st.floats(0.0, 0.012)), min_size=1, max_size=15))
def test_unit_rate_gains_keep_the_bits_of_no_gains(J, ti, steps):
    model = RateSetpointModel(J, (0.045, 0.05, 0.35))
    plain = PiRateSetpoint(model, ti, 0.004, 0.3, (0.03, 0.03, 0.05))
    ones = PiRateSetpoint(model, ti, 0.004, 0.3, (0.03, 0.03, 0.05), (1.0, 1.0, 1.0))
    t = 1.0
    for torque, rates, dt in steps:
        t += dt
        assert _bits(ones.rate_values(torque, rates, t)) == _bits(plain.rate_values(torque, rates, t))


@pytest.mark.parametrize("gain", [0.6, 0.93, 1.4])
def test_a_rate_loop_of_gain_g_realises_the_asked_acceleration_when_told_g(gain):
    # the loop: ω̇ = g (ω_sp − ω) / T_r (its proportional gain g J/T_r), no integrator, no hold (h = 0)
    J, tr = ((0.025, 0.0, 0.0), (0.0, 0.025, 0.0), (0.0, 0.0, 0.03)), (0.045, 0.05, 0.35)
    torque, rates = (0.01, -0.02, 0.004), (0.0, 0.0, 0.0)
    asked = [torque[i] / J[i][i] for i in range(3)]  # ω = 0: no gyroscopic term
    for gains, want in (((1.0, 1.0, 1.0), [gain * a for a in asked]), ((gain,) * 3, asked)):
        conv = PiRateSetpoint(RateSetpointModel(J, tr, (50.0, 50.0, 50.0)), None, 0.0, None, None, gains)
        sp = conv.rate_values(torque, rates, 1.0)[:3]
        realised = [gain * (sp[i] - rates[i]) / tr[i] for i in range(3)]
        assert realised == pytest.approx(want, rel=1e-12)


@pytest.mark.parametrize("g", [0.8, 1.25])
def test_rate_gains_divide_the_hold_factor_and_the_clamp_not_the_integrator_term(g):
    # the factors against their formulas, written out here (not the converter's own constants)
    J, tr, ti, h, lim = ((0.025, 0.0, 0.0), (0.0, 0.025, 0.0), (0.0, 0.0, 0.03)), (0.045, 0.05, 0.35), \
        (0.45, 0.5, 3.5), 0.004, 0.3
    model = RateSetpointModel(J, tr, (50.0, 50.0, 50.0))
    conv = PiRateSetpoint(model, ti, h, lim, None, (g, g, g))
    for i in range(3):
        hold = (h / tr[i]) / (1.0 - math.exp(-h / tr[i]))
        assert conv.zoh[i] == pytest.approx(hold / g, rel=1e-15)
        assert conv.e_limit[i] == pytest.approx(lim * tr[i] * ti[i] / J[i][i] / g, rel=1e-15)
    # at rest the asked error is the hold's T_r J⁻¹τ̄ divided by g; the replica's E/T_i is subtracted unscaled
    torque = (0.004, -0.002, 0.003)
    sp = conv.rate_values(torque, (0.0, 0.0, 0.0), 1.0)[:3]
    for i in range(3):
        assert sp[i] == pytest.approx(conv.zoh[i] * tr[i] * torque[i] / J[i][i], rel=1e-12)
    conv.integral = [0.01, -0.02, 0.03]  # E [rad], as after some flight; the next cycle at the same instant adds none
    conv._last_e = (0.0, 0.0, 0.0)
    sp2 = conv.rate_values(torque, (0.0, 0.0, 0.0), 1.0)[:3]
    for i in range(3):
        assert sp2[i] == pytest.approx(sp[i] - conv.integral[i] / ti[i], rel=1e-12)


@pytest.mark.parametrize("gains", [(1.0, 0.4, 1.0), (1.0, 1.0, 2.5), (1.0, math.nan, 1.0), (1.0, 1.0)])
def test_rate_gains_outside_their_range_are_refused(gains):
    from offboard.physics.params import ParameterError

    with pytest.raises(ParameterError, match="rate-loop gains"):
        PiRateSetpoint(RateSetpointModel(((0.025, 0, 0), (0, 0.025, 0), (0, 0, 0.03)), (0.05, 0.05, 0.3)), None,
                       0.004, None, None, gains)


@settings(max_examples=60, deadline=None)
@given(J=_inertia(), dead=st.tuples(*[st.sampled_from([0.0, 0.008, 0.02, 0.033])] * 3),
       steps=st.lists(st.tuples(_vec, _vec, _vec, st.one_of(st.floats(-0.002, 0.012), st.just(0.2)), st.booleans()),
                      min_size=1,
                      max_size=25))
def test_torque_trim_keeps_the_bits_of_the_vector_form(J, dead, steps):
    trim, ref = TorqueTrim(J, dead, 8.0, 10.0, 0.05), _RefTrim(J, dead, 8.0, 10.0, 0.05)
    t = 1.0
    for torque, rates, ext, dt, hold in steps:
        t += dt  # now and then backwards: a reset
        assert _bits(trim.step(t, torque, rates, ext, hold)) == _bits(ref.step(t, torque, rates, ext, hold))
        assert _bits(trim.residual) == _bits(ref.residual)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_a_non_finite_input_is_refused_with_its_name(bad):
    model = RateSetpointModel(((0.03, 0.0, 0.0), (0.0, 0.03, 0.0), (0.0, 0.0, 0.05)), (0.03, 0.03, 0.1))
    conv = PiRateSetpoint(model, (0.5, 0.5, 1.0), 0.004, 0.3, (0.02, 0.02, 0.02))
    conv.rate_values((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0)
    for args, name in ((((bad, 0.0, 0.0), (0.0, 0.0, 0.0), 0.004, None), "torque"),
                       (((0.0, 0.0, 0.0), (0.0, bad, 0.0), 0.004, None), "body rates"),
                       (((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.004, (0.0, 0.0, bad)), "external torque")):
        with pytest.raises(SetpointError, match=f"non-finite {name}"):
            conv.rate_values(*args)
    with pytest.raises(SetpointError, match="overflowed"):
        conv.rate_values((1e308, 0.0, 0.0), (0.0, 0.0, 0.0), 0.008)
    trim = TorqueTrim(model.inertia, (0.02, 0.02, 0.02))
    with pytest.raises(SetpointError, match="non-finite external torque"):
        trim.step(0.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (bad, 0.0, 0.0))
    with pytest.raises(SetpointError, match="non-finite thrust"):
        ThrustModel(6.0, 0.3, 4).command(bad)


@given(thrust=st.floats(-10.0, 40.0), factor=st.sampled_from([0.0, 0.3, 1.0]))
def test_thrust_command_is_normalize(thrust, factor):
    m = ThrustModel(6.0, factor, 4)
    sp = m.normalize(thrust)
    x, sat = m.command(thrust)
    assert (x.hex(), sat) == (sp.normalized.hex(), sp.saturated)
