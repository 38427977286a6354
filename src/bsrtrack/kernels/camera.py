"""The global camera: sampling rate, noise, latency and dropouts.

Camera vector ``cam`` (``CAM_*``), built by ``bsrtrack.camera``.  A sample
is taken every ``ratio`` control periods: the true pose plus Gaussian noise
(psi wrapped), or nothing with probability ``p_drop``.  It reaches the
controller ``latency`` samples later; between deliveries, and after a
dropped sample, the controller keeps the last pose it received.  The ideal
camera (ratio 1, no noise, latency 0, no drops) reports the true pose.
"""

from numba import njit

from .common import normal01, uniform01, wrap_angle
from .layout import Layout

CAMERA = Layout("camera", "ratio sx sy spsi latency dropout")
CAM_RATIO, CAM_SX, CAM_SY, CAM_SPSI, CAM_LATENCY, CAM_DROP = CAMERA.at(
    "ratio sx sy spsi latency dropout")
N_CAM = CAMERA.size
MAX_LATENCY = 15
_RING = MAX_LATENCY + 1
# State: held pose, samples taken, ring of (x, y, psi, delivered?) samples.
CAMERA_STATE = Layout("camera state", [("held", 3), "count", ("ring", 4 * _RING)])
CS_HELD, CS_COUNT, CS_RING = CAMERA_STATE.at("held count ring")
N_CAMERA_STATE = CAMERA_STATE.size


@njit(cache=True, error_model="numpy", inline="always")
def camera_measure(cam, cs, x, k, key, pose):
    """Pose ``(x, y, psi)`` the controller sees at control period ``k``.

    ``x`` is the plant state; ``cs`` the camera state (zeros before period 0);
    ``pose`` (3,) receives the measurement.
    """
    ratio = int(cam[CAM_RATIO])
    if ratio == 1 and cam[CAM_LATENCY] == 0.0 and cam[CAM_DROP] == 0.0 and (
            cam[CAM_SX] == 0.0 and cam[CAM_SY] == 0.0 and cam[CAM_SPSI] == 0.0):
        pose[0], pose[1], pose[2] = x[0], x[1], wrap_angle(x[2])  # ideal camera
        return
    if k % ratio == 0:
        m = int(cs[CS_COUNT])
        slot = CS_RING + 4 * (m % _RING)
        # Sample m uses uniforms 8m .. 8m+6 of the camera stream: three normals
        # (two uniforms each) and one for the dropout.
        if cam[CAM_DROP] > 0.0 and m > 0 and uniform01(key, 8 * m + 6) < cam[CAM_DROP]:
            cs[slot + 3] = 0.0
        else:
            px, py, ppsi = x[0], x[1], x[2]
            if cam[CAM_SX] > 0.0:
                px += cam[CAM_SX] * normal01(key, 4 * m)
            if cam[CAM_SY] > 0.0:
                py += cam[CAM_SY] * normal01(key, 4 * m + 1)
            if cam[CAM_SPSI] > 0.0:
                ppsi += cam[CAM_SPSI] * normal01(key, 4 * m + 2)
            cs[slot], cs[slot + 1], cs[slot + 2] = px, py, wrap_angle(ppsi)
            cs[slot + 3] = 1.0
        lat = int(cam[CAM_LATENCY])
        if m == 0:
            # Start-up: the first sample is there before the loop starts.
            cs[CS_HELD], cs[CS_HELD + 1], cs[CS_HELD + 2] = cs[slot], cs[slot + 1], cs[slot + 2]
        elif m >= lat:
            d = CS_RING + 4 * ((m - lat) % _RING)
            if cs[d + 3] == 1.0:
                cs[CS_HELD], cs[CS_HELD + 1], cs[CS_HELD + 2] = cs[d], cs[d + 1], cs[d + 2]
        cs[CS_COUNT] = m + 1
    pose[0], pose[1], pose[2] = cs[CS_HELD], cs[CS_HELD + 1], cs[CS_HELD + 2]
