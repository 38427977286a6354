"""Plain-Python implementation of the paper's closed loop: the benchmark baseline.

Written independently of ``bsrtrack.kernels`` (floats, lists and ``math``,
no numpy in the loop, no numba), with the same algorithm and update order,
so that it reproduces ``bsrtrack.simulate`` to rounding and serves both as
the speed baseline and as an independent check of the kernels.  It reads
its numbers from a ``bsrtrack.Scenario``.

The controller is functional on a flat list state, so python-control can
wrap it (``bench/pycontrol.py``).
"""

import math

MASK = (1 << 64) - 1
GOLDEN = 0x9E3779B97F4A7C15


def mix64(z):
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & MASK
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & MASK
    return z ^ (z >> 31)


def rand01(key, counter):
    return (mix64((key + (counter + 1) * GOLDEN) & MASK) >> 11) * (1.0 / 9007199254740992.0)


def wrap(a):
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def sgn(x):
    return 1.0 if x > 0 else (-1.0 if x < 0 else 0.0)


def fhan(x1, x2, r, h0):
    d = r * h0 * h0
    a0 = h0 * x2
    y = x1 + a0
    a1 = math.sqrt(d * (d + 8.0 * abs(y)))
    a2 = a0 + sgn(y) * (a1 - d) / 2.0
    sy = (sgn(y + d) - sgn(y - d)) / 2.0
    a = (a0 + y - a2) * sy + a2
    sa = (sgn(a + d) - sgn(a - d)) / 2.0
    return -r * (a / d - sgn(a)) * sa - r * sgn(a)


class Params:
    """Controller numbers read once from a Scenario (units converted)."""

    def __init__(self, sc):
        deg = math.pi / 180.0
        self.h = sc.simulation.period
        self.zoh = sc.controller.eso == "zoh"
        self.los = sc.controller.yaw_reference == "los"
        self.kb = sc.controller.los_gain
        self.applied = sc.controller.eso_input == "applied"
        self.feedforward = sc.controller.feedforward
        self.sideslip = sc.controller.sideslip
        self.yaw_ff = sc.controller.yaw_feedforward
        self.gate = sc.controller.surge_gate
        self.speed_margin = sc.controller.speed_margin
        self.yaw_priority = sc.controller.yaw_priority
        if sc.controller.target_rate > 0:
            raise NotImplementedError("the baseline does not implement target_rate")
        self.yaw_brake = sc.controller.yaw_brake
        self.yaw_accel_ff = sc.controller.yaw_accel_feedforward
        self.slip_rate_ff = sc.controller.slip_rate_feedforward
        self.slip_filter = sc.controller.slip_filter
        self.hold_radius = sc.controller.hold_radius
        self.speed_gate = sc.controller.speed_gate
        self.prog_d = sc.controller.progress_distance
        self.prog_e = sc.controller.progress_heading
        self.prog_t = sc.controller.progress_catchup
        self.prog_max = sc.controller.progress_max
        self.preview = round(sc.controller.yaw_preview / self.h)  # rows ahead
        self.app_d = sc.controller.approach_distance
        self.app_brake, self.app_margin = sc.controller.approach_brake, sc.controller.approach_margin
        self.app_once = sc.controller.approach_once
        self.hold_est = sc.controller.hold_estimate
        self.reverse = sc.controller.reverse
        self.app_e = sc.controller.approach_heading
        self.yaw_pd = sc.controller.yaw.feedback == "pd"
        # ADRC+ current observer (only with the LOS reference).
        self.current = self.los and sc.controller.current_gain > 0
        self.c_gain, self.c_max = sc.controller.current_gain, sc.controller.current_max
        self.sway_time, self.c_filter = sc.controller.sway_time, sc.controller.current_filter
        self.channels = []
        for g in (sc.controller.x, sc.controller.y, sc.controller.yaw):
            k = deg if g.units == "deg" else 1.0
            if self.zoh:
                b = math.exp(-g.wo * self.h)
                gains = (1 - b ** 3, 1.5 / self.h * (1 - b) ** 2 * (1 + b), (1 - b) ** 3 / self.h ** 2)
            else:
                gains = (3 * g.wo * self.h, 3 * g.wo ** 2 * self.h, g.wo ** 3 * self.h)
            self.channels.append((g.r0 * k, g.h0, self.h if g.h is None else g.h, g.v_max * k, g.kp, g.kd, g.b0 * k, gains))
        t = sc.thrusters
        self.a, self.fs, self.fmin, self.fmax = t.a, t.f_static, t.f_min, t.f_max


def yaw_ref(P, x, y, xr, yr, vxr, vyr, *_, cur=(0.0, 0.0)):
    if P.los:
        return math.atan2(vyr + P.kb * (yr - y) - cur[1], vxr + P.kb * (xr - x) - cur[0])
    return math.atan2(yr - y, xr - x)


def yaw_target(P, s, x, y, ref):
    cur = (s[23], s[24]) if P.current else (0.0, 0.0)
    tail = s[29]  # pi: travelling tail-first
    if P.hold_est and math.hypot(ref[2], ref[3]) < 0.01:  # at a point: the ESOs' estimates
        x, y = s[2], s[7]
    if P.hold_radius > 0 and math.hypot(ref[2], ref[3]) < 0.01:  # station keeping
        kb = P.kb if P.los else 1.0
        if math.hypot(kb * (ref[0] - x) - cur[0], kb * (ref[1] - y) - cur[1]) < kb * P.hold_radius:
            return wrap(ref[6] + tail) if tail else ref[6]
    r = yaw_ref(P, x, y, *ref, cur=cur)
    if tail:
        r = wrap(r + tail)
    vx, vy = s[3] - cur[0], s[8] - cur[1]  # the X and Y ESOs' velocity, through the water
    if P.sideslip and vx * vx + vy * vy > 1e-6:
        slip = min(max(wrap(math.atan2(vy, vx) - s[18] - tail), -0.3), 0.3)
        if P.slip_filter > 0:  # quasi-steady slip -sway_time rr, corrected slowly
            model = -P.sway_time * ref[7]
            s[28] += P.h / (P.slip_filter + P.h) * (slip - model - s[28])
            slip = min(max(model + s[28], -0.3), 0.3)
        r = wrap(r - slip)
    return r


def controller_reset(P, pose, ref):
    """Flat state: 3 x [v1, v2, z1, z2, z3], ref_last, ref_acc, psi_last, psi_acc, ux, uy, ur,
    rr_last (the path heading rate of the last step);
    cx, cy, cx', cy', e_f (the current observer); the sideslip filter's correction.

    ``ref`` is ``(xr, yr, vxr, vyr, axr, ayr, psir, rr)``.
    """
    x, y, psi = pose
    r = yaw_ref(P, x, y, *ref)  # ESO velocities are zero at the start: no sideslip
    course = r if math.hypot(ref[2], ref[3]) >= 0.01 else ref[6]  # at rest: the path heading
    tail = math.pi if P.reverse and abs(wrap(course - psi)) > 0.5 * math.pi else 0.0
    if tail:  # the course lies behind the heading: tail-first for the whole run
        r = wrap(r + tail)
    w = approach_weight(P, math.hypot(ref[0] - x, ref[1] - y), wrap(r - psi)) if P.app_d else 0.0
    s = []
    for m in (x, y, psi):
        s += [m, 0.0, m, 0.0, 0.0]
    # ... then the current estimate, its last change per second, the filtered innovation,
    # the sideslip filter, the travel direction's heading offset, the approach weight.
    return s + [r, psi + wrap(r - psi), psi, psi, 0.0, 0.0, 0.0, ref[7], 0.0, 0.0, 0.0, 0.0, 0.0,
                0.0, tail, w]


def _current(P, s, psi):
    """Current estimate: the body-frame sway through the water that -(m11/d22) u r misses."""
    c, sn = math.cos(psi), math.sin(psi)
    wx, wy = s[3] - s[23], s[8] - s[24]
    surge, sway = c * wx + sn * wy, -sn * wx + c * wy
    s[27] += P.h / (P.c_filter + P.h) * (sway + P.sway_time * surge * s[13] - s[27])
    nx, ny = s[23] - P.h * P.c_gain * s[27] * sn, s[24] + P.h * P.c_gain * s[27] * c
    size = math.hypot(nx, ny)
    if size > P.c_max:
        nx, ny = nx * P.c_max / size, ny * P.c_max / size
    s[25], s[26] = (nx - s[23]) / P.h, (ny - s[24]) / P.h
    s[23], s[24] = nx, ny


def _yaw_rate_ref(P, s, ref):
    """Path heading rate, or the rate of the on-path water course atan2(v_r - v_c)."""
    if not P.current:
        return ref[7]
    def turn(cx, cy, dcx, dcy):
        wx, wy = ref[2] - cx, ref[3] - cy
        return (wx * (ref[5] - dcy) - wy * (ref[4] - dcx)) / max(wx * wx + wy * wy, 0.003 ** 2)

    return ref[7] + turn(s[23], s[24], s[25], s[26]) - turn(0.0, 0.0, 0.0, 0.0)


def _observe(P, s, i, meas, u_prev):
    r0, h0, htd, vmax, kp, kd, b0, (l1, l2, l3) = P.channels[i]
    h = P.h
    o = 5 * i
    v1, v2, z1, z2, z3 = s[o:o + 5]
    if P.zoh:
        acc = z3 + b0 * u_prev
        p1 = z1 + h * z2 + 0.5 * h * h * acc
        p2 = z2 + h * acc
        e = meas - p1
        z1, z2, z3 = p1 + l1 * e, p2 + l2 * e, z3 + l3 * e
    else:
        e = meas - z1
        z1, z2, z3 = z1 + h * z2 + l1 * e, z2 + h * (z3 + b0 * u_prev) + l2 * e, z3 + l3 * e
    s[o + 2:o + 5] = [z1, z2, z3]


def _feedforward(P, s, i, pos, vel, acc, angle):
    _, _, _, _, kp, kd, b0, _ = P.channels[i]
    z1, z2, z3 = s[5 * i + 2:5 * i + 5]
    e1 = wrap(pos - z1) if angle else pos - z1
    return (kp * e1 + kd * (vel - z2) + acc - z3) / b0


def _braked_yaw(P, s, target, rate, acc, a_brake):
    """Yaw PD whose closing rate is capped by the braking curve sqrt(2 a_brake |e|)."""
    _, _, _, _, kp, kd, b0, _ = P.channels[2]
    z1, z2, z3 = s[12:15]
    e = wrap(target - z1)
    toward = math.sqrt(2 * a_brake * abs(e))
    if rate * e < 0:  # the target turns toward the heading: cap the heading's own rate
        toward += abs(rate)
    close = min(kp / kd * abs(e), toward)
    return (kd * (rate + math.copysign(close, e) - z2) + acc - z3) / b0


def _channel(P, s, i, target, angle):
    r0, h0, htd, vmax, kp, kd, b0, _ = P.channels[i]
    o = 5 * i
    v1, v2, z1, z2, z3 = s[o:o + 5]
    f = fhan(v1 - target, v2, r0, h0)
    v1, v2 = v1 + htd * v2, v2 + htd * f
    if vmax > 0:
        v2 = min(max(v2, -vmax), vmax)
    s[o:o + 5] = [v1, v2, z1, z2, z3]
    e1 = v1 - z1
    if angle:
        e1 = wrap(e1)
    return (kp * e1 + kd * (v2 - z2) - z3) / b0


def controller_step(P, s, pose, ref, yref=None):
    """One control period: updates ``s`` in place, returns the four forces and the wrench.

    ``yref``: the row the yaw channel steers by (``yaw_preview``; default ``ref``)."""
    yref = ref if yref is None else yref
    x, y, psi = pose
    s[18] += wrap(psi - s[17])
    s[17] = psi
    brake, speed_margin = P.yaw_brake, P.speed_margin
    if P.app_d > 0:  # approach phase: 0 within half the distance, 1 beyond it
        w = approach_weight(P, math.hypot(ref[0] - x, ref[1] - y), wrap(s[16] - s[18]))
        if P.app_once:  # the weight never rises again
            w = min(w, s[30])
        s[30] = w
        brake += w * (P.app_brake - brake)
        speed_margin += w * (P.app_margin - speed_margin)
    _observe(P, s, 0, x, s[19])
    _observe(P, s, 1, y, s[20])
    _observe(P, s, 2, s[18], s[21])
    if P.current:
        _current(P, s, s[18])
    r = yaw_target(P, s, x, y, yref)
    s[16] += wrap(r - s[15])
    s[15] = r
    if P.feedforward:
        tx = _feedforward(P, s, 0, ref[0], ref[2], ref[4], False)
        ty = _feedforward(P, s, 1, ref[1], ref[3], ref[5], False)
    else:
        tx = _channel(P, s, 0, ref[0], False)
        ty = _channel(P, s, 1, ref[1], False)
    margin = min(P.fmax - P.fs, P.fs - P.fmin)
    if P.yaw_ff:
        rate_ref = _yaw_rate_ref(P, s, yref)
        authority = abs(P.channels[2][6]) * 4 * margin * P.a  # b0 * largest yaw moment
        if P.slip_rate_ff and P.sideslip:  # heading target = course + sway_time r
            rate_ref += P.sway_time * min(max((yref[7] - s[22]) / P.h, -authority), authority)
        acc = (yref[7] - s[22]) / P.h
        acc = min(max(acc, -authority), authority) if P.yaw_accel_ff else 0.0
        if P.yaw_brake > 0 and P.yaw_pd and math.hypot(ref[2], ref[3]) > 0.01:
            tr = _braked_yaw(P, s, s[16], rate_ref, acc, brake * authority)
        else:
            tr = _feedforward(P, s, 2, s[16], rate_ref, acc, True)
    else:
        tr = _channel(P, s, 2, s[16], True)
    s[22] = yref[7]
    c, sn = math.cos(psi), math.sin(psi)
    fwd = -1.0 if s[29] else 1.0  # the travel direction's surge sign
    tu = fwd * (tx * c + ty * sn)
    # ADRC+ surge shaping: gate on the heading error, cap above the reference speed.
    if tu > 0 and P.gate > 0:
        tu *= max(math.cos(wrap(r - s[18])), 0.0) ** P.gate
    if P.speed_gate > 0 and P.speed_margin > 0:  # gated cap, kept by braking on the excess
        u = fwd * (s[3] * c + s[8] * sn)
        cap = (math.hypot(ref[2], ref[3]) + speed_margin) * max(math.cos(wrap(r - s[18])), 0.0) ** P.speed_gate
        if u > cap:
            tu = min(tu, P.channels[0][5] * (cap - u) / abs(P.channels[0][6]))
    elif tu > 0 and P.speed_margin > 0 and fwd * (s[3] * c + s[8] * sn) > math.hypot(ref[2], ref[3]) + speed_margin:
        tu = 0.0
    tu *= fwd
    if P.yaw_priority:
        tr = min(max(tr, -4 * margin * P.a), 4 * margin * P.a)
        room = 4 * margin - abs(tr) / P.a
        tu = min(max(tu, -room), room)
    p, q = 0.25 * tu, 0.25 * tr / P.a
    need = abs(p) + abs(q)
    if need > margin:
        p *= margin / need
        q *= margin / need
    f = [P.fs - p - q, P.fs + p + q, P.fs + p - q, P.fs - p + q]
    f = [min(max(v, P.fmin), P.fmax) for v in f]
    tu_a = -f[0] + f[1] + f[2] - f[3]
    tr_a = (-f[0] + f[1] - f[2] + f[3]) * P.a
    if P.applied:
        s[19], s[20], s[21] = c * tu_a, sn * tu_a, tr_a
    else:
        s[19], s[20], s[21] = tx, ty, tr
    return f, tu_a, tr_a


def plant_deriv(st, tau, m):
    _, _, psi, u, v, r = st
    m11, m22, m33, d11, d22, d33 = m
    c, s = math.cos(psi), math.sin(psi)
    return [c * u - s * v, s * u + c * v, r,
            (tau[0] + m22 * v * r - d11 * u) / m11,
            (tau[1] - m11 * u * r - d22 * v) / m22,
            (tau[2] - (m22 - m11) * u * v - d33 * r) / m33]


def rk4(st, tau, m, dt):
    k1 = plant_deriv(st, tau, m)
    k2 = plant_deriv([a + 0.5 * dt * b for a, b in zip(st, k1, strict=False)], tau, m)
    k3 = plant_deriv([a + 0.5 * dt * b for a, b in zip(st, k2, strict=False)], tau, m)
    k4 = plant_deriv([a + dt * b for a, b in zip(st, k3, strict=False)], tau, m)
    return [a + dt / 6.0 * (b + 2.0 * c + 2.0 * d + e) for a, b, c, d, e in zip(st, k1, k2, k3, k4, strict=False)]


def reference(sc, t):
    """``(xr, yr, vxr, vyr, axr, ayr, psir, rr)``, written out for the paper's two paths
    and the figure-eight (x = a sin wt, y = (a/2) sin 2wt about its centre)."""
    tr = sc.trajectory
    if hasattr(tr, "radius"):
        ang = tr.omega * t + tr.phase
        c, s, R, w = math.cos(ang), math.sin(ang), tr.radius, tr.omega
        vx, vy = -R * w * s, R * w * c
        return (tr.center[0] + R * c, tr.center[1] + R * s, vx, vy, -R * w * w * c,
                -R * w * w * s, math.atan2(vy, vx), w)
    if hasattr(tr, "size"):
        a, w = tr.size, tr.omega
        vx, vy = a * w * math.cos(w * t), a * w * math.cos(2 * w * t)
        ax, ay = -a * w * w * math.sin(w * t), -2 * a * w * w * math.sin(2 * w * t)
        return (tr.center[0] + a * math.sin(w * t), tr.center[1] + 0.5 * a * math.sin(2 * w * t),
                vx, vy, ax, ay, math.atan2(vy, vx), (vx * ay - vy * ax) / (vx * vx + vy * vy))
    vx, vy = tr.speed * math.cos(tr.heading), tr.speed * math.sin(tr.heading)
    return tr.start[0] + vx * t, tr.start[1] + vy * t, vx, vy, 0.0, 0.0, math.atan2(vy, vx), 0.0


def ramp(v, limit):
    return min(max(2.0 - 2.0 * v / limit, 0.0), 1.0)


def approach_weight(P, dist, heading_error):
    """0 on track .. 1 far (distance), or pointing away (heading error to the target)."""
    w = 1.0 - ramp(dist, P.app_d)
    return max(w, 1.0 - ramp(abs(heading_error), P.app_e)) if P.app_e > 0 else w


def progress_reference(P, g, sc, k, n, pose, s):
    """The reference at the governed path time ``k h - lag``: linear between the rows of
    the clock's grid, speed scaled by the chain rule; ``g = [lag, sigma]`` updated in place."""
    h, (lag, sig) = P.h, g
    pos = min(max(k - lag / h, 0.0), n - 1.0)
    i0 = min(int(math.floor(pos)), max(n - 2, 0))
    i1 = min(i0 + 1, n - 1)
    f = pos - i0
    r0, r1 = reference(sc, i0 * h), reference(sc, i1 * h)
    row = [a + f * (b - a) for a, b in zip(r0, r1, strict=True)]
    row[6] = r0[6] + f * wrap(r1[6] - r0[6])
    gain = ramp(math.hypot(row[0] - pose[0], row[1] - pose[1]), P.prog_d)
    if P.prog_e > 0:
        heading = s[18] + wrap(pose[2] - s[17])  # this step's unwrapped heading
        gain *= ramp(abs(wrap(s[16] - heading)), P.prog_e)
    catch = 1.0 + lag / P.prog_t if P.prog_t > 0 else 1.0
    goal = 0.2 + gain * (min(catch, P.prog_max) - 0.2)
    new = sig + h / (1.0 + h) * (goal - sig)
    dsig = (new - sig) / h
    g[0], g[1] = max(lag + h * (1.0 - new), 0.0), new
    vx, vy = row[2], row[3]
    row[2], row[3] = sig * vx, sig * vy
    row[4], row[5] = sig * sig * row[4] + dsig * vx, sig * sig * row[5] + dsig * vy
    row[7] *= sig
    return tuple(row)


def disturbance(sc, key, k):
    d = sc.disturbance
    if d.kind == "none":
        return 0.0, 0.0, 0.0
    j = k // d.hold
    return (d.tau_u * (rand01(key, 3 * j) - 0.5), d.tau_v * (rand01(key, 3 * j + 1) - 0.5),
            d.tau_r * (rand01(key, 3 * j + 2) - 0.5))


def simulate(sc, seed=None, n_steps=None):
    """Run the closed loop; returns the list of states at the control instants."""
    P = Params(sc)
    m = (sc.plant.m11, sc.plant.m22, sc.plant.m33, sc.plant.d11, sc.plant.d22, sc.plant.d33)
    seed = sc.simulation.seed if seed is None else seed
    key = mix64((seed * GOLDEN + GOLDEN) & MASK)
    st = list(sc.initial.pose) + list(sc.initial.velocity)
    h, sub = P.h, sc.simulation.substeps
    n = sc.simulation.n_steps if n_steps is None else n_steps
    states = []
    s = None
    prog = [0.0, 1.0]  # governed path time: lag on the clock [s], rate
    for k in range(n):
        t = k * h
        ref = reference(sc, t)
        pose = (st[0], st[1], wrap(st[2]))
        if s is None:
            s = controller_reset(P, pose, ref)
        if P.prog_d > 0:
            ref = progress_reference(P, prog, sc, k, sc.simulation.n_steps, pose, s)
        yref = ref
        if P.preview > 0:  # the row ahead, at most the table's last
            yref = reference(sc, min(k + P.preview, sc.simulation.n_steps - 1) * h)
        _, tu, tr = controller_step(P, s, pose, ref, yref)
        du, dv, dr = disturbance(sc, key, k)
        states.append(st)
        tau = (tu + du, dv, tr + dr)
        for _ in range(sub):
            st = rk4(st, tau, m, h / sub)
    return states
