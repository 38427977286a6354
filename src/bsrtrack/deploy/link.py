"""MAVLink messages of the Interface, through pymavlink's common dialect.

Frames and units (the paper's Section II and MAVLink's local NED frame):

- ``x`` [m] is local NED north, ``y`` [m] local NED east, ``psi`` [rad] the
  yaw about NED's down axis (positive from north toward east, clockwise
  seen from above).  The paper's model (eq. 1-4) is written in this
  right-handed x-y-yaw frame, so the three map directly with no sign change.
  A robot that works in ENU sends ``x_ned = y_enu``, ``y_ned = x_enu``,
  ``psi_ned = pi/2 - psi_enu``.
- ``ATT_POS_MOCAP``: position ``x, y`` [m] (``z`` ignored), attitude
  quaternion ``q = [w, x, y, z]`` (Hamilton, body to NED) of which only
  the yaw is used, ``psi = atan2(2 (w z + x y), 1 - 2 (y^2 + z^2))``.
  ``VISION_POSITION_ESTIMATE``: ``x, y`` [m] and ``yaw`` [rad].  The
  timestamp (``time_usec`` / ``usec``) [us] is the instant the pose was
  taken, on the robot's clock.
- ``SET_ACTUATOR_CONTROL_TARGET``: group 0 (``group_mlx = 0``),
  ``controls[i] = f_(i+1) / f_max`` for the four propellers (numbered as in
  eq. 5: ``tau_u = -f1 + f2 + f3 - f4``, ``tau_r = a (-f1 + f2 - f3 + f4)``),
  ``controls[4..7] = 0``, ``time_usec`` the stamp of the pose it answers.
  ``f_max`` is the scenario's ``thrusters.f_max`` [N]; with ``f_min = 0`` the
  controls are in [0, 1].

MAVLink carries ``float32``: a pose is quantised to about 1e-7 relative
(0.2 um at 2 m), a force to 1e-7 N.
"""

import math
import os
import re
import select

from ..errors import BsrtrackError, ConfigError

__all__ = ["open_link", "parse_link", "pose_from_message", "send_pose", "send_forces",
           "forces_from_message", "send_heartbeat", "send_statustext", "yaw_from_quaternion",
           "quaternion_from_yaw", "wait_readable", "POSE_MESSAGES", "SERVE_ID", "ROBOT_ID"]

#: Messages accepted as a pose.
POSE_MESSAGES = ("ATT_POS_MOCAP", "VISION_POSITION_ESTIMATE")
#: (system, component) of the controller: the robot's onboard computer.
SERVE_ID = (1, 191)  # MAV_COMP_ID_ONBOARD_COMPUTER
#: (system, component) of the robot (the SITL): its autopilot.
ROBOT_ID = (1, 1)  # MAV_COMP_ID_AUTOPILOT1

_NET = ("udpin:", "udpout:", "udp:", "tcp:", "tcpin:")
_SERIAL = re.compile(r"^(/dev/[^:,]+|COM\d+)(?:[:,](\d+))?$")


def parse_link(url):
    """``(device, baud)`` from a link URL.

    Accepted: ``udpin:HOST:PORT`` (listen; replies go to whoever sent),
    ``udpout:HOST:PORT`` (send to), ``tcp:HOST:PORT``, ``tcpin:HOST:PORT``,
    and a serial port ``/dev/ttyUSB0:115200`` (or ``/dev/ttyUSB0,115200``;
    default 115200 baud).
    """
    url = str(url)
    if url.startswith(_NET):
        rest = url.split(":", 1)[1]
        host, _, port = rest.rpartition(":")
        if not host or not port.isdigit() or not 0 < int(port) < 65536:
            raise ConfigError(f"--link {url!r} needs HOST:PORT after the scheme, "
                              "e.g. udpin:0.0.0.0:14550")
        return url, 115200
    m = _SERIAL.match(url)
    if m:
        return m.group(1), int(m.group(2) or 115200)
    raise ConfigError(f"--link {url!r} is not a link; use udpin:HOST:PORT, udpout:HOST:PORT, "
                      "tcp:HOST:PORT or a serial port such as /dev/ttyUSB0:115200")


def open_link(url, ident):
    """Open a pymavlink connection (MAVLink 2, common dialect) as ``ident = (system, component)``."""
    device, baud = parse_link(url)
    os.environ.setdefault("MAVLINK20", "1")  # pymavlink picks the wire version from this
    try:
        from pymavlink import mavutil
    except ImportError:
        raise BsrtrackError('the deploy commands need pymavlink: pip install "bsrtrack[deploy]"'
                            ) from None
    try:
        conn = mavutil.mavlink_connection(device, baud=baud, source_system=ident[0],
                                          source_component=ident[1], dialect="common",
                                          autoreconnect=False)
    except (OSError, ValueError) as exc:
        raise BsrtrackError(f"cannot open link {url!r}: {exc}") from None
    conn.mav.robust_parsing = True  # a corrupt datagram is dropped, not raised
    return conn


def wait_readable(conn, timeout):
    """Wait up to ``timeout`` wall-clock seconds for data on ``conn``."""
    if timeout <= 0:
        return
    fd = getattr(conn, "fd", None)
    if fd is None:
        import time
        time.sleep(min(timeout, 0.001))
        return
    try:
        select.select([fd], [], [], timeout)
    except (OSError, ValueError):
        pass


def yaw_from_quaternion(q):
    """Yaw [rad] of the quaternion ``[w, x, y, z]`` (ZYX Euler angles)."""
    w, x, y, z = (float(v) for v in q)
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def quaternion_from_yaw(psi):
    """``[w, x, y, z]`` of a pure yaw rotation by ``psi`` [rad]."""
    return [math.cos(0.5 * psi), 0.0, 0.0, math.sin(0.5 * psi)]


def pose_from_message(msg):
    """``(stamp_us, (x, y, psi))`` of an ATT_POS_MOCAP or VISION_POSITION_ESTIMATE."""
    if msg.get_type() == "ATT_POS_MOCAP":
        return int(msg.time_usec), (float(msg.x), float(msg.y), yaw_from_quaternion(msg.q))
    return int(msg.usec), (float(msg.x), float(msg.y), float(msg.yaw))


def send_pose(conn, stamp_us, pose, kind="ATT_POS_MOCAP", send=True):
    """Send (or, with ``send=False``, return the packed bytes of) a pose message."""
    x, y, psi = (float(v) for v in pose)
    if kind == "ATT_POS_MOCAP":
        msg = conn.mav.att_pos_mocap_encode(int(stamp_us), quaternion_from_yaw(psi), x, y, 0.0)
    else:
        msg = conn.mav.vision_position_estimate_encode(int(stamp_us), x, y, 0.0, 0.0, 0.0, psi)
    return _out(conn, msg, send)


def send_forces(conn, stamp_us, forces, f_max, target=ROBOT_ID, send=True):
    """SET_ACTUATOR_CONTROL_TARGET group 0 with ``controls[i] = forces[i] / f_max``."""
    controls = [float(f) / f_max for f in forces[:4]] + [0.0] * 4
    msg = conn.mav.set_actuator_control_target_encode(int(stamp_us), 0, target[0], target[1],
                                                      controls)
    return _out(conn, msg, send)


def forces_from_message(msg, f_max):
    """``(stamp_us, [f1..f4])`` [N] of a SET_ACTUATOR_CONTROL_TARGET of group 0, else None."""
    if msg.group_mlx != 0:
        return None
    return int(msg.time_usec), [float(c) * f_max for c in msg.controls[:4]]


def send_heartbeat(conn, robot, ok=True, send=True):
    """HEARTBEAT: a submarine (``robot``) or an onboard controller; status ACTIVE or CRITICAL."""
    from pymavlink.dialects.v20 import common as c
    kind = c.MAV_TYPE_SUBMARINE if robot else c.MAV_TYPE_ONBOARD_CONTROLLER
    status = c.MAV_STATE_ACTIVE if ok else c.MAV_STATE_CRITICAL
    pilot = c.MAV_AUTOPILOT_GENERIC if robot else c.MAV_AUTOPILOT_INVALID  # GCSs: a vehicle
    msg = conn.mav.heartbeat_encode(kind, pilot, 0, 0, status)
    return _out(conn, msg, send)


def send_statustext(conn, text, severity=4, send=True):
    """STATUSTEXT (at most 50 characters; ``severity`` 4 = WARNING, 6 = INFO)."""
    msg = conn.mav.statustext_encode(severity, text[:50].encode("ascii", "replace"))
    return _out(conn, msg, send)


def _out(conn, msg, send):
    if send:
        conn.mav.send(msg)
        return None
    return msg.pack(conn.mav)
