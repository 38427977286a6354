"""The robot's side of ``bsrtrack serve``: a minimal MAVLink end, with pymavlink only.

    bsrtrack serve paper-straight-los --link udpin:0.0.0.0:14550 --log run.mcap
    python examples/robot_side.py --link udpout:CONTROLLER_IP:14550 --seconds 20

Every 20 ms it sends the camera's pose as ATT_POS_MOCAP (local NED x, y [m];
yaw in the quaternion), waits a few milliseconds for the
SET_ACTUATOR_CONTROL_TARGET that answers it (``time_usec`` echoes the
pose's stamp), and turns ``controls[0..3] * f_max`` into the four propeller
forces [N] (eq. 5 numbering).  A HEARTBEAT goes out once a second; the
controller's STATUSTEXT (failsafe entries and exits) is printed.  Replace
`read_pose` with your camera and `apply_forces` with your ESC driver; if no
command arrives for a while, your side should stop the propellers itself.
With ``--key FILE`` (made by ``bsrtrack keygen``, the file serve is given)
every packet is signed with MAVLink 2 signing, as serve then requires.
"""

import argparse
import math
import os
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

F_MAX = 2.0  # [N], the scenario's thrusters.f_max
PERIOD = 0.02  # [s], the scenario's control period


def read_pose():
    """``(x, y, psi)`` [m, m, rad] in local NED from your positioning system."""
    return -1.0, -2.0, math.pi / 4  # a robot at rest at the paper's start


def apply_forces(forces):
    """Send ``[f1, f2, f3, f4]`` [N] to the propellers (your ESC board)."""


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--link", default="udpout:127.0.0.1:14550")
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--key", help="MAVLink 2 signing key file (64 hex digits)")
    args = p.parse_args()
    conn = mavutil.mavlink_connection(args.link, source_system=1, source_component=1,
                                      dialect="common")
    if args.key:
        with open(args.key) as fh:
            conn.setup_signing(bytes.fromhex(fh.read().strip()), sign_outgoing=True, link_id=1)
    start = next_hb = time.monotonic()
    answered = 0
    k = 0
    while time.monotonic() - start < args.seconds:
        now = time.monotonic()
        if now >= next_hb:
            conn.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_SUBMARINE,
                                    mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                    mavutil.mavlink.MAV_STATE_ACTIVE)
            next_hb += 1.0
        x, y, psi = read_pose()
        stamp = int(now * 1e6)  # when the pose was taken, on this clock [us]
        q = [math.cos(psi / 2), 0.0, 0.0, math.sin(psi / 2)]
        conn.mav.att_pos_mocap_send(stamp, q, x, y, 0.0)
        deadline = now + 0.005  # wait a few milliseconds for the reply
        while time.monotonic() < deadline:
            msg = conn.recv_match(type=["SET_ACTUATOR_CONTROL_TARGET", "STATUSTEXT"],
                                  blocking=True, timeout=deadline - time.monotonic())
            if msg is None:
                break
            if msg.get_type() == "STATUSTEXT":
                print("controller:", msg.text)
            elif msg.group_mlx == 0 and msg.time_usec == stamp:
                apply_forces([c * F_MAX for c in msg.controls[:4]])
                answered += 1
                break
        k += 1
        time.sleep(max(0.0, start + k * PERIOD - time.monotonic()))
    print(f"{answered} of {k} poses answered within 5 ms")


if __name__ == "__main__":
    main()
