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
import socket
import stat
import time
from collections import Counter

from ..errors import BsrtrackError, ConfigError

__all__ = ["Link", "open_link", "parse_link", "parse_ident", "pose_from_message", "send_pose",
           "send_forces", "forces_from_message", "send_heartbeat", "send_statustext",
           "yaw_from_quaternion", "quaternion_from_yaw", "wait_readable", "read_key", "write_key",
           "split_frames", "POSE_MESSAGES", "SERVE_ID", "ROBOT_ID", "GROUND_ID"]

#: Messages accepted as a pose.
POSE_MESSAGES = ("ATT_POS_MOCAP", "VISION_POSITION_ESTIMATE")
#: (system, component) of the controller: the robot's onboard computer.
SERVE_ID = (1, 191)  # MAV_COMP_ID_ONBOARD_COMPUTER
#: (system, component) of the robot (the SITL): its autopilot.
ROBOT_ID = (1, 1)  # MAV_COMP_ID_AUTOPILOT1
#: (system, component) of a ground station (QGroundControl's and Mission Planner's).
GROUND_ID = (255, 190)  # MAV_COMP_ID_MISSIONPLANNER

_NET = ("udpin:", "udpout:", "udp:", "tcp:", "tcpin:")
_SERIAL = re.compile(r"^(/dev/[^:,]+|COM\d+)(?:[:,](\d+))?$")
_V1, _V2 = 0xFE, 0xFD
#: Largest MAVLink frame [bytes]: v2 header 10 + payload 255 + CRC 2 + signature 13.
MAX_FRAME = 280
#: Frames looked at in one datagram (or one read of a stream); the rest is dropped.
MAX_FRAMES = 16
#: Bytes of one datagram that are parsed at all (a frame is at most 280).
MAX_DATAGRAM = 4096
_UNIX_2015 = 1420070400  # the signing timestamps' epoch, 2015-01-01 UTC [s]


def parse_link(url):
    """``(device, baud)`` from a link URL.

    Accepted: ``udpin:HOST:PORT`` (listen on HOST:PORT; replies go to the
    robot's address, learnt from its first accepted message), ``udp:`` (the
    same), ``udpout:HOST:PORT`` (the robot is at HOST:PORT; datagrams from
    anywhere else are not received), ``tcp:HOST:PORT``, ``tcpin:HOST:PORT``,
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


def parse_ident(text, option):
    """``(system, component)`` from ``"SYS:COMP"`` (each 0-255; system 1-255)."""
    parts = str(text).split(":")
    try:
        sysid, comp = (int(p) for p in parts)
    except ValueError:
        raise ConfigError(f"{option} {text!r} must be SYSTEM:COMPONENT, e.g. 1:1") from None
    if not (1 <= sysid <= 255 and 0 <= comp <= 255):
        raise ConfigError(f"{option} {text!r}: system must be 1-255 and component 0-255")
    return sysid, comp


# --- signing keys ------------------------------------------------------------

def read_key(path):
    """The 32-byte MAVLink 2 signing key in ``path`` (64 hex digits, or 32 raw bytes).

    The file must be readable by its owner only (``chmod 600``): a key that
    anyone on the machine can read signs anyone's packets.
    """
    from pathlib import Path
    path = Path(path)
    try:
        st = path.stat()
        data = path.read_bytes()
    except OSError as exc:
        raise ConfigError(f"--key {path}: cannot read the key file ({exc.strerror})") from None
    if not stat.S_ISREG(st.st_mode):
        raise ConfigError(f"--key {path} is not a file")
    if st.st_mode & 0o077:
        raise ConfigError(f"--key {path} is readable or writable by others (mode "
                          f"{stat.S_IMODE(st.st_mode):04o}); run chmod 600 {path}")
    text = data.strip()
    if len(text) == 64 and re.fullmatch(rb"[0-9a-fA-F]{64}", text):
        return bytes.fromhex(text.decode())
    if len(data) == 32:
        return data
    raise ConfigError(f"--key {path} must hold a 32-byte key as 64 hex digits (bsrtrack keygen "
                      f"makes one), got {len(data)} bytes")


def write_key(path):
    """Write a fresh random 32-byte key to ``path`` as 64 hex digits, mode 0600.

    Refuses an existing file (a key is never silently replaced).
    """
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except FileExistsError:
        raise ConfigError(f"key file {path} exists; remove it first or choose another") from None
    except OSError as exc:
        raise ConfigError(f"cannot create key file {path}: {exc.strerror}") from None
    with os.fdopen(fd, "w") as fh:
        fh.write(os.urandom(32).hex() + "\n")
    os.chmod(path, 0o600)
    return path


def _now_sign_ts():
    """The signing timestamp of now: 10 us units since 2015-01-01 UTC."""
    return max(int((time.time() - _UNIX_2015) * 1e5), 1)


class _Signing:
    """MAVLink 2 message signing (the MAVLink specification's "Message signing").

    Outgoing packets are signed by pymavlink (``MAVLink.signing``: link id,
    timestamp, SHA-256 of key + frame); the timestamp is kept at least the
    wall clock's and increases by one per packet.  Incoming packets are
    checked here, in the specification's order: the signature first, then the
    timestamp of the stream ``(link id, system, component)``, which must
    increase (a replay is refused), and a new stream's first timestamp must
    be at most one minute behind ours.  pymavlink's own check records a
    stream's timestamp before it checks the signature, so a forged packet
    with a far-future timestamp would lock out the true sender; this one
    records only authentic packets.
    """

    def __init__(self, key, link_id):
        self.key = key
        self.link_id = int(link_id)
        self.timestamp = _now_sign_ts()
        self.streams = {}

    def check(self, frame):
        """None if ``frame`` (a whole v2 frame) is authentic and new, else the reason."""
        import hashlib
        if frame[0] != _V2 or not frame[2] & 0x01:
            return "unsigned"
        if hashlib.sha256(self.key + bytes(frame[:-6])).digest()[:6] != bytes(frame[-6:]):
            return "bad_signature"
        link_id = frame[-13]
        ts = int.from_bytes(frame[-12:-6], "little")
        stream = (link_id, frame[5], frame[6])
        last = self.streams.get(stream)
        if last is not None and ts <= last:
            return "replayed"
        if last is None and ts + 6_000_000 < self.timestamp:
            return "replayed"  # a new stream more than a minute old
        self.streams[stream] = ts
        self.timestamp = max(self.timestamp, ts)
        return None


def _frame_length(buf, i):
    """Length of the frame starting at ``buf[i]`` (None if its header is incomplete)."""
    n = len(buf) - i
    if buf[i] == _V2:
        if n < 3:
            return None
        return 12 + buf[i + 1] + (13 if buf[i + 2] & 0x01 else 0)
    if n < 2:
        return None
    return 8 + buf[i + 1]


def _header(buf, i):
    """``(system, component, msgid)`` of the frame at ``buf[i]`` (its header is whole)."""
    if buf[i] == _V2:
        return buf[i + 5], buf[i + 6], buf[i + 7] | buf[i + 8] << 8 | buf[i + 9] << 16
    return buf[i + 3], buf[i + 4], buf[i + 5]


def _next_magic(buf, i):
    a, b = buf.find(b"\xfd", i), buf.find(b"\xfe", i)
    if a < 0:
        return b
    return a if b < 0 else min(a, b)


def split_frames(buf, decode, stream=False, limit=MAX_FRAMES):
    """Frames of one datagram (or of a stream's buffer), each decoded on its own.

    Parameters
    ----------
    buf : bytes
    decode : callable
        ``decode(frame_bytes) -> message``; raises on a bad CRC or length.
    stream : bool
        False for a datagram: a frame cut off at its end is dropped (it can
        never be completed).  True for a byte stream (TCP, serial): it is kept
        for the next read, unless a later frame in the buffer is whole and
        decodes (the first was a stray magic byte).
    limit : int
        Candidate frames tried at most (bounded work per datagram).

    Returns
    -------
    (messages, rest, junk)
        the decoded messages with their raw frames ``(msg, frame)``, the
        bytes to keep (streams only), and the number of bytes skipped.

    A corrupt or stray byte costs only itself: after a frame that fails to
    decode the scan resumes one byte after its start, so the whole frames
    behind it are still found.
    """
    out, junk, i, tries = [], 0, 0, 0
    n = len(buf)
    while i < n:
        j = _next_magic(buf, i)
        if j < 0:
            junk += n - i
            return out, b"", junk
        junk += j - i
        if tries >= limit:
            return out, b"", junk + n - j
        length = _frame_length(buf, j)
        if length is None or j + length > n:  # cut off
            if stream and n - j < MAX_FRAME:
                later = _whole_frame_after(buf, j, decode)
                if later is None:
                    return out, bytes(buf[j:]), junk
                junk += later - j
                i = later
                continue
            i = j + 1
            junk += 1
            continue
        tries += 1
        frame = bytes(buf[j:j + length])
        msg = _known(decode, frame)
        if msg is None:
            i = j + 1
            junk += 1
            continue
        out.append((msg, frame))
        i = j + length
    return out, b"", junk


def _known(decode, frame):
    """The message in ``frame``, or None if it fails to decode or its id is unknown.

    pymavlink returns an unknown message id without checking its CRC (it
    lacks the id's CRC extra), so any stray start byte would "decode"; an
    unknown id is never used here, and counts as corrupt.
    """
    try:
        msg = decode(frame)
    except Exception:  # noqa: BLE001 - pymavlink raises MAVError, struct.error, ...
        return None
    return None if type(msg).__name__ == "MAVLink_unknown" else msg


def _whole_frame_after(buf, j, decode):
    """Index of the first whole frame after ``j`` that decodes, or None."""
    k = _next_magic(buf, j + 1)
    while k >= 0:
        length = _frame_length(buf, k)
        if length is not None and k + length <= len(buf):
            if _known(decode, bytes(buf[k:k + length])) is not None:
                return k
        k = _next_magic(buf, k + 1)
    return None


class Received:
    """A message that passed framing, CRC and signing, with who sent it."""

    __slots__ = ("msg", "addr", "system", "component", "type")

    def __init__(self, msg, addr):
        self.msg = msg
        self.addr = addr
        self.system = msg.get_srcSystem()
        self.component = msg.get_srcComponent()
        self.type = msg.get_type()


class Link:
    """A MAVLink 2 link (common dialect) that parses every datagram on its own.

    ``udpin``/``udpout`` use a socket of their own (pymavlink's UDP
    connection parses the bytes of successive datagrams as one stream, so a
    stray byte in one swallows the frames of the next); TCP and serial ports
    use pymavlink's connection as a byte stream.  Replies go to ``peer``:
    for ``udpout`` the address given, for ``udpin`` the robot's address once
    `pin` has set it (never to the last sender).

    Parameters
    ----------
    url : str
    ident : (int, int)
        Our ``(system, component)``.
    key : bytes, optional
        32-byte signing key: outgoing packets are signed, incoming ones
        must be signed with it (`_Signing`).
    link_id : int
        Our signing link id (0-255).
    """

    def __init__(self, url, ident, key=None, link_id=0):
        device, baud = parse_link(url)
        os.environ.setdefault("MAVLINK20", "1")  # pymavlink picks the wire version from this
        try:
            from pymavlink.dialects.v20 import common
        except ImportError:
            raise BsrtrackError('the deploy commands need pymavlink: pip install '
                                '"bsrtrack[deploy]"') from None
        if not (isinstance(link_id, int) and 0 <= link_id <= 255):
            raise ConfigError(f"--link-id must be an integer 0-255, got {link_id!r}")
        self.url = url
        self.mav = common.MAVLink(self, srcSystem=ident[0], srcComponent=ident[1])
        self._decoder = common.MAVLink(None)
        self.signing = None
        if key is not None:
            if len(key) != 32:
                raise ConfigError("a MAVLink signing key has 32 bytes")
            self.signing = _Signing(key, link_id)
            self.mav.signing.secret_key = key
            self.mav.signing.link_id = int(link_id)
            self.mav.signing.sign_outgoing = True
        self.dropped = Counter()
        self.last_dropped = {}  # reason -> sender of the last one
        self.peer = None
        self._sock = self._stream = None
        self._rest = b""
        scheme = device.split(":", 1)[0] if device.startswith(_NET) else None
        try:
            if scheme in ("udpin", "udp", "udpout"):
                host, _, port = device.split(":", 1)[1].rpartition(":")
                addr = socket.getaddrinfo(host, int(port), socket.AF_INET, socket.SOCK_DGRAM)[0][4]
                self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                if scheme == "udpout":
                    self._sock.connect(addr)  # the kernel delivers only the peer's datagrams
                    self.peer = addr
                else:
                    self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                    self._sock.bind(addr)
                self._sock.setblocking(False)
                self.fd = self._sock.fileno()
            else:
                from pymavlink import mavutil
                self._stream = mavutil.mavlink_connection(
                    device, baud=baud, source_system=ident[0], source_component=ident[1],
                    dialect="common", autoreconnect=False)
                self.fd = getattr(self._stream, "fd", None)
                self.peer = device
        except ModuleNotFoundError as exc:
            raise BsrtrackError(f"cannot open link {url!r}: {exc.name} is missing; "
                                'pip install "bsrtrack[deploy]"') from None
        except (OSError, ValueError, socket.gaierror) as exc:
            if self._sock is not None:
                self._sock.close()
            raise BsrtrackError(f"cannot open link {url!r}: {exc}") from None

    # --- sending -----------------------------------------------------------
    def write(self, buf):
        """Send raw bytes to the peer (dropped while no peer is known)."""
        if self._stream is not None:
            self._stream.write(buf)
        elif self.peer is not None:
            try:
                if self._sock.type == socket.SOCK_DGRAM and self.url.startswith("udpout:"):
                    self._sock.send(buf)
                else:
                    self._sock.sendto(buf, self.peer)
            except (BlockingIOError, ConnectionRefusedError):
                pass  # nobody listening yet, or the buffer is full: UDP may lose it

    def send_to(self, buf, addr):
        """Send raw bytes to ``addr`` (a ground station's command acknowledgement)."""
        if self._sock is None or self.url.startswith("udpout:"):
            self.write(buf)
            return
        try:
            self._sock.sendto(buf, addr)
        except (BlockingIOError, ConnectionRefusedError, OSError):
            pass

    def pack(self, msg):
        """The bytes of ``msg``, signed when a key is set."""
        if self.signing is not None:
            self.mav.signing.timestamp = max(self.mav.signing.timestamp, _now_sign_ts())
        return msg.pack(self.mav)

    @property
    def pinnable(self):
        """Whether `pin` sets the peer (``udpin``; ``udpout`` and streams have a fixed one)."""
        return self._sock is not None and not self.url.startswith("udpout:")

    def pin(self, addr):
        """Send replies to ``addr`` from now on (``udpin``: the robot's address)."""
        if self.pinnable:
            self.peer = addr

    # --- receiving ---------------------------------------------------------
    def _decode(self, frame):
        return self._decoder.decode(bytearray(frame))

    def drop(self, reason, sender, n=1):
        """Count ``n`` dropped packets for ``reason``; ``sender`` is described in reports."""
        self.dropped[reason] += n
        self.last_dropped[reason] = sender

    def read(self):
        """The messages of one datagram (or one stream read), or None when nothing waits.

        Each message has passed its CRC and, with a key, the signature and
        replay checks; everything refused is counted in `dropped`.
        """
        if self._sock is not None:
            try:
                data, addr = self._sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return None
            except OSError:  # ICMP port unreachable from an earlier send, and the like
                return []
            if len(data) > MAX_DATAGRAM:
                self.drop("oversized", _addr(addr))
                data = data[:MAX_DATAGRAM]
            frames, _, junk = split_frames(data, self._decode)
        else:
            data = self._stream.recv(MAX_DATAGRAM)
            if not data:
                return None
            addr = self.peer
            frames, self._rest, junk = split_frames(self._rest + bytes(data), self._decode,
                                                    stream=True)
        if junk:
            self.drop("corrupt_bytes", _addr(addr), junk)
        out = []
        for msg, frame in frames:
            if self.signing is not None:
                why = self.signing.check(frame)
                if why is not None:
                    self.drop(why, f"{msg.get_srcSystem()}:{msg.get_srcComponent()} at "
                                   f"{_addr(addr)}")
                    continue
            out.append(Received(msg, addr))
        return out

    def close(self):
        if self._sock is not None:
            self._sock.close()
        if self._stream is not None:
            self._stream.close()


def _addr(addr):
    if isinstance(addr, tuple):
        return f"{addr[0]}:{addr[1]}"
    return str(addr)


def open_link(url, ident, key=None, link_id=0):
    """Open a `Link` as ``ident = (system, component)``."""
    return Link(url, ident, key=key, link_id=link_id)


def wait_readable(conn, timeout):
    """Wait up to ``timeout`` wall-clock seconds for data on ``conn``."""
    if timeout <= 0:
        return
    fd = getattr(conn, "fd", None)
    if fd is None:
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
    """``(stamp_us, (x, y, psi))`` of an ATT_POS_MOCAP or VISION_POSITION_ESTIMATE.

    A quaternion whose norm is not within 0.1 of 1 (all zeros, for one: a
    robot that has no attitude yet) gives ``psi = NaN``, an invalid pose,
    rather than the yaw 0 that ``atan2`` would make of it.
    """
    if msg.get_type() == "ATT_POS_MOCAP":
        q = [float(v) for v in msg.q]
        norm = math.sqrt(sum(v * v for v in q))
        psi = yaw_from_quaternion(q) if abs(norm - 1.0) <= 0.1 else math.nan
        return int(msg.time_usec), (float(msg.x), float(msg.y), psi)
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
    pack = getattr(conn, "pack", None)
    buf = pack(msg) if pack is not None else msg.pack(conn.mav)
    if send:
        conn.write(buf)
        return None
    return buf
