"""The hot telemetry of every vehicle in one table, and the compiled receive path that fills it.

At 200 vehicles x 50 Hz a ground station receives 10,000 datagrams a second of GLOBAL_POSITION_INT
+ ATTITUDE. In Python each cost 18 to 25 us (the read, the decode, the routing, the checks, the clock
fit, the update) and reading one 200-vehicle frame took 4-5 ms before a control tick could start.
Here the per-vehicle state those messages update (position, velocity, attitude, sequence-number
loss, the refusal counters and the vehicle clock of :class:`gcs.vehicle.VehicleClock`) lives in the
rows of a :class:`FleetTable`, and one numba kernel (:func:`ingest`) does the whole receive path for
every ready UDP socket of the event loop: ``epoll_wait``, ``recvfrom``, the MAVLink 2 frame checks
(CRC-16/MCRF4XX with the message's CRC extra), the value checks and the update: about 2 us a
datagram. :class:`gcs.vehicle.VehicleState` reads its fields from its row; every other message, and
the same ones whenever the fast lane cannot take them exactly as the Python path would, go to
``Link.feed`` unchanged, where :func:`apply` (the same compiled update) is called per message.

A datagram takes the fast lane only if the socket's link allows it (unsigned UDP, a vehicle link
of a ground station without forward links), it comes from the link's one known peer address, and
every frame in it is an unsigned MAVLink 2 frame of GLOBAL_POSITION_INT, LOCAL_POSITION_NED,
ATTITUDE or HEARTBEAT with a good CRC, from a vehicle routed to that socket that nobody waits on for a
message object. Otherwise the whole datagram goes to Python, and so does everything that socket receives
later in the same batch, so that each vehicle's messages are applied in the order they arrived.
"""

from __future__ import annotations

import math
import platform
from typing import Any

import numba
import numpy as np
from numba import types
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

MSG_ATTITUDE = mavlink2.MAVLINK_MSG_ID_ATTITUDE
MSG_LOCAL_POSITION_NED = mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED
MSG_GLOBAL_POSITION_INT = mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
HOT_NAMES = {MSG_GLOBAL_POSITION_INT: "GLOBAL_POSITION_INT", MSG_LOCAL_POSITION_NED: "LOCAL_POSITION_NED",
             MSG_ATTITUDE: "ATTITUDE"}
_FORMATS = {MSG_GLOBAL_POSITION_INT: "<IiiiihhhH", MSG_LOCAL_POSITION_NED: "<Iffffff", MSG_ATTITUDE: "<Iffffff"}
for _id, _fmt in _FORMATS.items():  # the kernel decodes these layouts by hand: pymavlink must agree
    _cls = mavlink2.mavlink_map[_id]
    if _cls.unpacker.format != _fmt or list(_cls.orders) != list(range(len(_cls.orders))):
        raise ImportError(f"{_cls.msgname}: layout {_cls.unpacker.format} {_cls.orders} is not the one "
                          "gcs.telemetry decodes")
if mavlink2.mavlink_map[mavlink2.MAVLINK_MSG_ID_HEARTBEAT].unpacker.format != "<IBBBBB":
    raise ImportError("HEARTBEAT: not the layout gcs.telemetry decodes")
PAYLOAD_LEN = 28  # all three
MSG_HEARTBEAT = mavlink2.MAVLINK_MSG_ID_HEARTBEAT
HEARTBEAT_LEN = 9
CRC_EXTRA_HB = mavlink2.mavlink_map[MSG_HEARTBEAT].crc_extra
CRC_EXTRA_GPI = mavlink2.mavlink_map[MSG_GLOBAL_POSITION_INT].crc_extra
CRC_EXTRA_LPN = mavlink2.mavlink_map[MSG_LOCAL_POSITION_NED].crc_extra
CRC_EXTRA_ATT = mavlink2.mavlink_map[MSG_ATTITUDE].crc_extra

# the value checks (gcs.vehicle.invalid_reason words them)
MAX_ABS_ALT_MM = 100_000_000  # 100 km
MIN_ALT_MM = -1_000_000  # -1 km (AMSL: the Dead Sea is at -430 m)
MAX_SPEED_CM_S = 10_000  # 100 m/s
MAX_LOCAL_M = 100_000.0  # 100 km from the EKF origin
MAX_SPEED_M_S = 100.0
MAX_ANGLE_RAD = 2 * math.pi + 1e-6
OK, BAD_LATLON, BAD_ALT, BAD_SPEED, NONFINITE_LOCAL, BAD_LOCAL, NONFINITE_ATT, BAD_ANGLE = range(8)

LOSS_WINDOW_PACKETS = 500  # sequence-number loss estimate over this many arrivals (a lost datagram often holds
# several frames: over 200 frames a 10 % datagram loss read up to 21 %)
FIT_PERIOD_S = 0.2  # VehicleClock: the rate is refitted this often
# the sliding maximum is rebuilt when the rate has moved enough to put the offset up to this much below the
# exact window maximum (rate change x window); at 30 ms of arrival jitter that is a rebuild every few seconds
REKEY_S = 5e-3

# float columns of FleetTable.f
(POS_X, POS_Y, POS_Z, VEL_X, VEL_Y, VEL_Z, POS_T, REL_ALT, YAW, ROLL, PITCH, YAW_RATE,
 WALL_GPI, WALL_LPN, WALL_ATT, OFF_X, OFF_Y, OFF_Z, LAT0, LON0, ALT0, EAST_PER_DEG, NORTH_PER_DEG,
 KEY_RATE, RATE, OFFSET, FIT_AT, MEAN_W, MEAN_V, C_WW, C_WV, WALL_HB) = range(32)
NF = 32
# integer columns of FleetTable.i
(HAS_POS, POS_RX, REJ_GPI, REJ_LPN, REJ_ATT, LAST_SEQ, SEQ_LOST, SEQ_RX, GAPS_N, GAPS_HEAD, GAPS_SUM,
 USE_LOCAL, S_HEAD, S_N, P_HEAD, P_N, RESETS, WANTS,
 HB_TYPE, HB_AUTOPILOT, HB_BASE_MODE, HB_CUSTOM_MODE, HB_STATUS, HB_COUNT, HB_WANTS) = range(25)
NI = 25


class FleetTable:
    """One row of hot state per vehicle; rows are handed out by :meth:`allocate` and never move
    between vehicles (the arrays grow by reallocation, so hold the table, not its arrays)."""

    def __init__(self, capacity: int = 8, window_s: float = 6.0, max_samples: int = 400) -> None:
        if max_samples < 3 or not window_s > 0:
            raise ValueError(f"clock window must be > 0 s with >= 3 samples, got {window_s} s, {max_samples}")
        self.window_s = float(window_s)
        self.max_samples = int(max_samples)
        self.rows = 0
        ring = self.max_samples + 2  # a push before the pops, and a peak before the stale ones leave
        self.f = np.zeros((capacity, NF))
        self.i = np.zeros((capacity, NI), dtype=np.int64)
        self.samples = np.zeros((capacity, ring, 2))  # (wall_s, vehicle_s), a ring from S_HEAD
        self.peaks = np.zeros((capacity, ring, 3))  # (wall_s, vehicle_s, key), a ring from P_HEAD
        self.gaps = np.zeros((capacity, LOSS_WINDOW_PACKETS), dtype=np.int64)
        # lockstep with a simulator (formation gcs --lockstep): every clock reads the newest vehicle
        # time seen from any vehicle of the table, never a wall-clock extrapolation (the simulator
        # stops its time while we are behind; all its vehicles share one clock)
        self.lockstep = False

    def allocate(self, lat0_deg: float = 0.0, lon0_deg: float = 0.0, alt0_m: float = 0.0,
                 metres_per_degree: tuple[float, float] = (1.0, 1.0),
                 local_offset_enu: np.ndarray | None = None) -> int:
        row = self.rows
        if row == len(self.f):
            grow = max(8, len(self.f))
            self.f = np.concatenate([self.f, np.zeros((grow, NF))])
            self.i = np.concatenate([self.i, np.zeros((grow, NI), dtype=np.int64)])
            self.samples = np.concatenate([self.samples, np.zeros((grow,) + self.samples.shape[1:])])
            self.peaks = np.concatenate([self.peaks, np.zeros((grow,) + self.peaks.shape[1:])])
            self.gaps = np.concatenate([self.gaps, np.zeros((grow, LOSS_WINDOW_PACKETS), dtype=np.int64)])
        self.rows += 1
        f, i = self.f[row], self.i[row]
        f[REL_ALT] = f[YAW] = f[WALL_GPI] = f[WALL_LPN] = f[WALL_ATT] = f[WALL_HB] = math.nan
        f[LAT0], f[LON0], f[ALT0] = lat0_deg, lon0_deg, alt0_m
        f[EAST_PER_DEG], f[NORTH_PER_DEG] = metres_per_degree
        f[KEY_RATE] = f[RATE] = 1.0
        f[FIT_AT] = -math.inf
        i[LAST_SEQ] = i[HB_TYPE] = i[HB_AUTOPILOT] = -1
        if local_offset_enu is not None:
            i[USE_LOCAL] = 1
            f[OFF_X:OFF_Z + 1] = local_offset_enu
        return row

    def apply(self, row: int, msgid: int, component: int, seq: int, values: np.ndarray, wall_s: float) -> int:
        """One hot message as float64 values in field order; 0 or the reason it was refused."""
        return apply(self.f, self.i, self.samples, self.peaks, self.gaps, row, msgid, component, seq, values,
                     wall_s, self.window_s, self.max_samples)

    def clock_add(self, row: int, time_boot_ms: int, wall_s: float) -> None:
        clock_add(self.f, self.i, self.samples, self.peaks, row, time_boot_ms, wall_s, self.window_s,
                  self.max_samples)

    def clock_samples(self, row: int) -> list[tuple[float, float]]:
        ring, head, n = len(self.samples[row]), self.i[row, S_HEAD], self.i[row, S_N]
        return [tuple(self.samples[row, (head + k) % ring]) for k in range(n)]

    def clock_now(self, rows: np.ndarray, wall_s: float) -> np.ndarray:
        """Every row's vehicle time at ``wall_s`` (0 for a clock without samples)."""
        f = self.f[rows]
        if self.lockstep:
            return np.where(self.i[rows, S_N] > 0, self.latest_s(), 0.0)
        return np.where(self.i[rows, S_N] > 0, f[:, RATE] * wall_s + f[:, OFFSET], 0.0)

    def latest_s(self) -> float:
        """The newest vehicle time (s) any row's clock has seen (0 before the first sample)."""
        n = self.i[:self.rows, S_N]
        has = np.flatnonzero(n > 0)
        if not len(has):
            return 0.0
        ring = self.samples.shape[1]
        last = (self.i[has, S_HEAD] + n[has] - 1) % ring
        return float(self.samples[has, last, 1].max())


# -- the update, shared by the kernel and the Python path ------------------------------------------
@numba.njit(cache=True)
def _clock_fit_rate(f, i, samples, peaks, row, window_s):
    ring = samples.shape[1]
    n = i[row, S_N]
    head = i[row, S_HEAD]
    first_w = samples[row, head, 0]
    last_w = samples[row, (head + n - 1) % ring, 0]
    if n >= 5 and last_w - first_w > 0.5 and f[row, C_WW] > 0.0:
        a = f[row, C_WV] / f[row, C_WW]
        if 0.01 < a < 1000.0:
            f[row, RATE] = a
    rate = f[row, RATE]
    if abs(rate - f[row, KEY_RATE]) * window_s > REKEY_S:  # start-up or a new speed-up
        f[row, KEY_RATE] = rate
        i[row, P_HEAD] = 0
        pn = 0
        for k in range(n):
            w = samples[row, (head + k) % ring, 0]
            v = samples[row, (head + k) % ring, 1]
            key = v - rate * w
            while pn > 0 and peaks[row, pn - 1, 2] <= key:
                pn -= 1
            peaks[row, pn, 0] = w
            peaks[row, pn, 1] = v
            peaks[row, pn, 2] = key
            pn += 1
        i[row, P_N] = pn


@numba.njit(cache=True)
def clock_add(f, i, samples, peaks, row, time_boot_ms, wall_s, window_s, max_samples):
    """VehicleClock.add: a least-squares rate over the window (Welford sums) and the least-delayed
    sample's offset (a sliding maximum of vehicle_s - rate * wall_s), O(1) a sample."""
    ring = samples.shape[1]
    t = time_boot_ms / 1000.0
    n = i[row, S_N]
    if n > 0:
        last = samples[row, (i[row, S_HEAD] + n - 1) % ring, 1]
        if t + 1.0 < last:  # the vehicle rebooted
            i[row, S_N] = i[row, P_N] = i[row, S_HEAD] = i[row, P_HEAD] = 0
            f[row, MEAN_W] = f[row, MEAN_V] = f[row, C_WW] = f[row, C_WV] = 0.0
            i[row, RESETS] += 1
        elif t <= last:
            return  # reordered packet, or a second message of the same instant (adds nothing)
    # push (Welford)
    n = i[row, S_N]
    samples[row, (i[row, S_HEAD] + n) % ring, 0] = wall_s
    samples[row, (i[row, S_HEAD] + n) % ring, 1] = t
    n += 1
    i[row, S_N] = n
    dw = wall_s - f[row, MEAN_W]
    f[row, MEAN_W] += dw / n
    f[row, MEAN_V] += (t - f[row, MEAN_V]) / n
    f[row, C_WV] += dw * (t - f[row, MEAN_V])
    f[row, C_WW] += dw * (wall_s - f[row, MEAN_W])
    cutoff = wall_s - window_s
    while n > 2 and (samples[row, i[row, S_HEAD], 0] < cutoff or n > max_samples):  # pop the oldest
        w = samples[row, i[row, S_HEAD], 0]
        v = samples[row, i[row, S_HEAD], 1]
        i[row, S_HEAD] = (i[row, S_HEAD] + 1) % ring
        n -= 1
        i[row, S_N] = n
        mean_w = f[row, MEAN_W] - (w - f[row, MEAN_W]) / n
        mean_v = f[row, MEAN_V] - (v - f[row, MEAN_V]) / n
        f[row, C_WV] -= (w - mean_w) * (v - f[row, MEAN_V])
        f[row, C_WW] -= (w - mean_w) * (w - f[row, MEAN_W])
        f[row, MEAN_W] = mean_w
        f[row, MEAN_V] = mean_v
    if wall_s - f[row, FIT_AT] > FIT_PERIOD_S or n < 20:
        _clock_fit_rate(f, i, samples, peaks, row, window_s)
        f[row, FIT_AT] = wall_s
    key = t - f[row, KEY_RATE] * wall_s
    pn = i[row, P_N]
    ph = i[row, P_HEAD]
    while pn > 0 and peaks[row, (ph + pn - 1) % ring, 2] <= key:
        pn -= 1
    peaks[row, (ph + pn) % ring, 0] = wall_s
    peaks[row, (ph + pn) % ring, 1] = t
    peaks[row, (ph + pn) % ring, 2] = key
    pn += 1
    first_wall = samples[row, i[row, S_HEAD], 0]
    while peaks[row, ph, 0] < first_wall:
        ph = (ph + 1) % ring
        pn -= 1
    i[row, P_N] = pn
    i[row, P_HEAD] = ph
    f[row, OFFSET] = peaks[row, ph, 1] - f[row, RATE] * peaks[row, ph, 0]


@numba.njit(cache=True)
def check(msgid, v):
    """0, or why the values of a hot message are unusable (the codes above)."""
    if msgid == MSG_GLOBAL_POSITION_INT:
        if not (-900_000_000 <= v[1] <= 900_000_000 and -1_800_000_000 <= v[2] <= 1_800_000_000):
            return BAD_LATLON
        if not (MIN_ALT_MM <= v[3] <= MAX_ABS_ALT_MM and -MAX_ABS_ALT_MM <= v[4] <= MAX_ABS_ALT_MM):
            return BAD_ALT
        if max(abs(v[5]), abs(v[6]), abs(v[7])) > MAX_SPEED_CM_S:
            return BAD_SPEED
    elif msgid == MSG_LOCAL_POSITION_NED:
        for k in range(1, 7):
            if not math.isfinite(v[k]):
                return NONFINITE_LOCAL
        if max(abs(v[1]), abs(v[2]), abs(v[3])) > MAX_LOCAL_M or max(abs(v[4]), abs(v[5]), abs(v[6])) > MAX_SPEED_M_S:
            return BAD_LOCAL
    else:
        for k in range(1, 7):
            if not math.isfinite(v[k]):
                return NONFINITE_ATT
        if max(abs(v[1]), abs(v[2]), abs(v[3])) > MAX_ANGLE_RAD:
            return BAD_ANGLE
    return OK


@numba.njit(cache=True)
def count_seq(i, gaps, row, component, seq):
    if component != 1:
        return
    last = i[row, LAST_SEQ]
    if last >= 0:
        gap = (seq - last) % 256
        if gap == 0 or gap >= 128:
            return  # duplicate or late (reordered) packet: neither lost nor new
        i[row, SEQ_LOST] += gap - 1
        window = gaps.shape[1]
        if i[row, GAPS_N] == window:  # a ring of the last arrivals' gaps, with their sum
            i[row, GAPS_SUM] -= gaps[row, i[row, GAPS_HEAD]]
            gaps[row, i[row, GAPS_HEAD]] = gap - 1
            i[row, GAPS_HEAD] = (i[row, GAPS_HEAD] + 1) % window
        else:
            gaps[row, (i[row, GAPS_HEAD] + i[row, GAPS_N]) % window] = gap - 1
            i[row, GAPS_N] += 1
        i[row, GAPS_SUM] += gap - 1
    i[row, LAST_SEQ] = seq
    i[row, SEQ_RX] += 1


@numba.njit(cache=True)
def apply(f, i, samples, peaks, gaps, row, msgid, component, seq, v, wall_s, window_s, max_samples):
    """VehicleState.handle_fields: count the sequence number, refuse bad values (0 or the reason), feed
    the clock, update. ``v``: float64 values in field order, as gcs.codec decodes them."""
    count_seq(i, gaps, row, component, seq)
    reason = check(msgid, v)
    if reason != OK:
        if msgid == MSG_GLOBAL_POSITION_INT:
            i[row, REJ_GPI] += 1
        elif msgid == MSG_LOCAL_POSITION_NED:
            i[row, REJ_LPN] += 1
        else:
            i[row, REJ_ATT] += 1
        return reason
    clock_add(f, i, samples, peaks, row, int(v[0]), wall_s, window_s, max_samples)
    if msgid == MSG_GLOBAL_POSITION_INT:
        f[row, WALL_GPI] = wall_s
        f[row, REL_ALT] = v[4] / 1000.0
        if i[row, USE_LOCAL]:
            return OK
        # mavio.geo.geodetic_to_enu with the degree -> radian factor folded into metres_per_degree
        f[row, POS_X] = (v[2] * 1e-7 - f[row, LON0]) * f[row, EAST_PER_DEG]
        f[row, POS_Y] = (v[1] * 1e-7 - f[row, LAT0]) * f[row, NORTH_PER_DEG]
        f[row, POS_Z] = v[3] / 1000.0 - f[row, ALT0]
        f[row, VEL_X] = v[6] * 0.01  # NED cm/s
        f[row, VEL_Y] = v[5] * 0.01
        f[row, VEL_Z] = v[7] * -0.01
    elif msgid == MSG_LOCAL_POSITION_NED:
        f[row, WALL_LPN] = wall_s
        if not i[row, USE_LOCAL]:
            return OK
        f[row, POS_X] = v[2] + f[row, OFF_X]
        f[row, POS_Y] = v[1] + f[row, OFF_Y]
        f[row, POS_Z] = -v[3] + f[row, OFF_Z]
        f[row, VEL_X] = v[5]
        f[row, VEL_Y] = v[4]
        f[row, VEL_Z] = -v[6]
    else:
        f[row, WALL_ATT] = wall_s
        f[row, ROLL] = v[1]
        f[row, PITCH] = v[2]
        f[row, YAW] = v[3]
        f[row, YAW_RATE] = v[6]
        return OK
    f[row, POS_T] = v[0] / 1000.0
    i[row, HAS_POS] = 1
    i[row, POS_RX] += 1
    return OK


@numba.njit(cache=True)
def apply_heartbeat(f, i, gaps, row, component, seq, custom_mode, mav_type, autopilot, base_mode, system_status,
                    wall_s):
    """VehicleState.handle of a HEARTBEAT from the autopilot (component 1; the ground station ignores the
    heartbeats of a vehicle's other components)."""
    count_seq(i, gaps, row, component, seq)
    f[row, WALL_HB] = wall_s
    i[row, HB_CUSTOM_MODE] = custom_mode
    i[row, HB_TYPE] = mav_type
    i[row, HB_AUTOPILOT] = autopilot
    i[row, HB_BASE_MODE] = base_mode
    i[row, HB_STATUS] = system_status
    i[row, HB_COUNT] += 1


# -- the receive kernel -----------------------------------------------------------------------
# libc, by symbol name (numba can cache these, unlike ctypes pointers); pointers pass as intp
_P = types.intp
_recvfrom = types.ExternalFunction("recvfrom", _P(types.intc, _P, _P, types.intc, _P, _P))
_epoll_wait = types.ExternalFunction("epoll_wait", types.intc(types.intc, _P, types.intc, types.intc))
_clock_gettime = types.ExternalFunction("clock_gettime", types.intc(types.intc, _P))
_sendto = types.ExternalFunction("sendto", _P(types.intc, _P, _P, types.intc, _P, types.uint32))
CLOCK_MONOTONIC = 1  # Linux: time.monotonic()'s clock
MSG_DONTWAIT = 0x40
EPOLL_EVENT_SIZE = 12 if platform.machine() in ("x86_64", "AMD64") else 16  # packed on x86-64 only
MAX_DATAGRAM = 65536

# per-socket flags (FastLane.flags, by file descriptor)
FD_KNOWN, FD_FAST, FD_TLOG = 1, 2, 4


@numba.njit(cache=True)
def _crc_accumulate(crc, b):
    tmp = b ^ (crc & 0xFF)
    tmp = (tmp ^ (tmp << 4)) & 0xFF
    return ((crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF


@numba.njit(cache=True)
def _frame_ok(buf, k, end, slot_of, i):
    """Length of the frame at k if the fast lane can take it whole, else 0."""
    if end - k < 12 or buf[k] != 0xFD or buf[k + 2] != 0:  # not MAVLink 2, or signed / unknown flags
        return 0
    plen = buf[k + 1]
    total = 12 + plen
    if total > end - k:
        return 0
    msgid = buf[k + 7] | (buf[k + 8] << 8) | (buf[k + 9] << 16)
    limit = PAYLOAD_LEN
    if msgid == MSG_HEARTBEAT:
        extra = CRC_EXTRA_HB
        limit = HEARTBEAT_LEN
    elif msgid == MSG_GLOBAL_POSITION_INT:
        extra = CRC_EXTRA_GPI
    elif msgid == MSG_LOCAL_POSITION_NED:
        extra = CRC_EXTRA_LPN
    elif msgid == MSG_ATTITUDE:
        extra = CRC_EXTRA_ATT
    else:
        return 0
    if plen > limit:  # longer than the message: pymavlink's to judge
        return 0
    row = slot_of[buf[k + 5]]
    if row < 0 or i[row, WANTS] or (msgid == MSG_HEARTBEAT and i[row, HB_WANTS]):
        return 0
    crc = 0xFFFF
    for j in range(k + 1, k + 10 + plen):
        crc = _crc_accumulate(crc, buf[j])
    crc = _crc_accumulate(crc, extra)
    if (buf[k + 10 + plen] | (buf[k + 11 + plen] << 8)) != crc:
        return 0
    return total


@numba.njit(cache=True)
def _apply_frame(buf, k, slot_of, f, i, samples, peaks, gaps, window_s, max_samples, scratch, v, wall_s):
    plen = buf[k + 1]
    msgid = buf[k + 7] | (buf[k + 8] << 8) | (buf[k + 9] << 16)
    scratch[:] = 0  # MAVLink 2 trims trailing zero bytes of the payload
    scratch[:plen] = buf[k + 10:k + 10 + plen]
    u32 = scratch[:PAYLOAD_LEN].view(np.uint32)
    v[0] = u32[0]
    if msgid == MSG_HEARTBEAT:
        if buf[k + 6] == 1:  # the autopilot's
            apply_heartbeat(f, i, gaps, slot_of[buf[k + 5]], buf[k + 6], buf[k + 4], u32[0], scratch[4], scratch[5],
                            scratch[6], scratch[7], wall_s)
        return
    if msgid == MSG_GLOBAL_POSITION_INT:
        i32 = scratch[:20].view(np.int32)
        for j in range(1, 5):
            v[j] = i32[j]
        i16 = scratch[20:28].view(np.int16)
        for j in range(3):
            v[5 + j] = i16[j]
        v[8] = scratch[26:28].view(np.uint16)[0]
    else:
        f32 = scratch[4:28].view(np.float32)
        for j in range(6):
            v[1 + j] = f32[j]
    apply(f, i, samples, peaks, gaps, slot_of[buf[k + 5]], msgid, buf[k + 6], buf[k + 4], v, wall_s,
          window_s, max_samples)


@numba.njit(cache=True)
def take_datagram(buf, start, end, slot_of, f, i, samples, peaks, gaps, window_s, max_samples, scratch, v,
                  wall_s, frames_out, n_frames):
    """Apply the datagram buf[start:end] if the fast lane can take every frame of it; the frames' (start,
    length) go to frames_out from n_frames on. Returns the number of frames (0: Python's to decode)."""
    k = start
    count = 0
    while k < end:
        length = _frame_ok(buf, k, end, slot_of, i)
        if length == 0:
            return 0
        k += length
        count += 1
    if count == 0 or n_frames + count > frames_out.shape[0]:
        return 0
    k = start
    for j in range(count):
        _apply_frame(buf, k, slot_of, f, i, samples, peaks, gaps, window_s, max_samples, scratch, v, wall_s)
        length = 12 + buf[k + 1]
        frames_out[n_frames + j, 0] = k
        frames_out[n_frames + j, 1] = length
        k += length
    return count


@numba.njit(cache=True)
def ingest(epfd, events, flags, peer, slot_of, rx, mark, batch, f, i, samples, peaks, gaps, window_s,
           max_samples, buf, slow, tlog, rounds_max, ev_size):
    """Read every ready socket of the epoll set ``epfd``, one datagram per socket per round, until none
    is ready (or ``rounds_max`` rounds, or the buffers are full). Fast-lane datagrams are applied to the
    table; the rest land in ``buf`` and their (fd, start, length, ipv4, port) in ``slow``, for Python.
    Frames applied on a socket with FD_TLOG: (fd, start, length) in ``tlog``.
    Returns (slow datagrams, tlog frames, rounds, done)."""
    scratch = np.zeros(64, dtype=np.uint8)
    v = np.zeros(9)
    addr = np.zeros(16, dtype=np.uint8)
    alen = np.zeros(1, dtype=np.uint32)
    ts = np.zeros(2, dtype=np.int64)
    frames = np.zeros((64, 2), dtype=np.int64)
    n_slow = 0
    n_tlog = 0
    used = 0
    rounds = 0
    max_events = events.size // ev_size
    while rounds < rounds_max:
        ready = _epoll_wait(epfd, events.ctypes.data, max_events, 0)
        if ready <= 0:
            return n_slow, n_tlog, rounds, True
        rounds += 1
        for e in range(ready):
            o = e * ev_size + ev_size - 8  # epoll_data: Python's epoll registers data.fd = fd
            fd = events[o] | (events[o + 1] << 8) | (events[o + 2] << 16) | (events[o + 3] << 24)
            if fd >= flags.size or not flags[fd] & FD_KNOWN:
                continue
            if used + MAX_DATAGRAM > buf.size or n_slow == slow.shape[0] or n_tlog + 64 > tlog.shape[0]:
                return n_slow, n_tlog, rounds, False  # Python empties the buffers and calls again
            alen[0] = 16
            got = _recvfrom(fd, buf.ctypes.data + used, MAX_DATAGRAM, MSG_DONTWAIT, addr.ctypes.data,
                            alen.ctypes.data)
            if got < 0:
                continue  # nothing after all, or an ICMP error (port unreachable before the vehicle is up)
            ip = (addr[4] << 24) | (addr[5] << 16) | (addr[6] << 8) | addr[7]
            port = (addr[2] << 8) | addr[3]
            _clock_gettime(CLOCK_MONOTONIC, ts.ctypes.data)
            wall_s = ts[0] + ts[1] * 1e-9
            count = 0
            if (flags[fd] & FD_FAST and mark[fd] != batch and peer[fd, 0] == ip and peer[fd, 1] == port):
                count = take_datagram(buf, used, used + got, slot_of[fd], f, i, samples, peaks, gaps, window_s,
                                      max_samples, scratch, v, wall_s, frames, 0)
            if count > 0:
                rx[fd, 0] += count
                rx[fd, 1] += got
                if flags[fd] & FD_TLOG:
                    for j in range(count):
                        tlog[n_tlog, 0] = fd
                        tlog[n_tlog, 1] = frames[j, 0]
                        tlog[n_tlog, 2] = frames[j, 1]
                        n_tlog += 1
                    used += got
            else:
                mark[fd] = batch  # the rest of this batch from this socket goes to Python too: in order
                slow[n_slow, 0] = fd
                slow[n_slow, 1] = used
                slow[n_slow, 2] = got
                slow[n_slow, 3] = ip
                slow[n_slow, 4] = port
                n_slow += 1
                used += got
    return n_slow, n_tlog, rounds, False


@numba.njit(cache=True)
def send_frames(fds, ips, ports, seqs, sysids, compids, msgid, crc_extra, payloads, frames, lengths, results):
    """Frame every row of ``payloads`` (wire order; trailing zeros trimmed, as MAVLink 2 does) with its
    sequence number and ids into ``frames`` and send it on socket ``fds[k]`` to ``ips[k]:ports[k]``
    (port 0: the socket's connected peer). ``results[k]``: bytes sent, or -1 (not sent)."""
    addr = np.zeros(16, dtype=np.uint8)
    addr[0] = 2  # AF_INET, in host byte order (little-endian: the only kind numba targets here)
    for k in range(payloads.shape[0]):
        plen = payloads.shape[1]
        while plen > 1 and payloads[k, plen - 1] == 0:
            plen -= 1
        fr = frames[k]
        fr[0] = 0xFD
        fr[1] = plen
        fr[2] = 0
        fr[3] = 0
        fr[4] = seqs[k]
        fr[5] = sysids[k]
        fr[6] = compids[k]
        fr[7] = msgid & 0xFF
        fr[8] = (msgid >> 8) & 0xFF
        fr[9] = msgid >> 16
        fr[10:10 + plen] = payloads[k, :plen]
        crc = 0xFFFF
        for j in range(1, 10 + plen):
            crc = _crc_accumulate(crc, fr[j])
        crc = _crc_accumulate(crc, crc_extra)
        fr[10 + plen] = crc & 0xFF
        fr[11 + plen] = crc >> 8
        lengths[k] = 12 + plen
        if ports[k] == 0:
            results[k] = _sendto(fds[k], fr.ctypes.data, 12 + plen, 0, 0, 0)
        else:
            addr[2] = ports[k] >> 8
            addr[3] = ports[k] & 0xFF
            addr[4] = (ips[k] >> 24) & 0xFF
            addr[5] = (ips[k] >> 16) & 0xFF
            addr[6] = (ips[k] >> 8) & 0xFF
            addr[7] = ips[k] & 0xFF
            results[k] = _sendto(fds[k], fr.ctypes.data, 12 + plen, 0, addr.ctypes.data, 16)


def ipv4(host: str) -> int | None:
    """A dotted IPv4 address as an integer (None: not one)."""
    parts = host.split(".")
    if len(parts) != 4:
        return None
    try:
        a, b, c, d = (int(x) for x in parts)
    except ValueError:
        return None
    if not all(0 <= x <= 255 for x in (a, b, c, d)):
        return None
    return (a << 24) | (b << 16) | (c << 8) | d


class FastLane:
    """The per-socket side of :func:`ingest` for one event loop's UDP sockets (by file descriptor)."""

    SLOW_MAX = 1024
    BUF_BYTES = 4 << 20

    def __init__(self) -> None:
        self.table = FleetTable(64)
        self.flags = np.zeros(0, dtype=np.int64)
        self.peer = np.zeros((0, 2), dtype=np.int64)
        self.slot_of = np.zeros((0, 256), dtype=np.int64)
        self.rx = np.zeros((0, 2), dtype=np.int64)
        self.mark = np.zeros(0, dtype=np.int64)
        self.batch = 0
        self.events = np.zeros(256 * EPOLL_EVENT_SIZE, dtype=np.uint8)
        self.buf = np.zeros(self.BUF_BYTES, dtype=np.uint8)
        self.slow = np.zeros((self.SLOW_MAX, 5), dtype=np.int64)
        self.tlog = np.zeros((4096, 3), dtype=np.int64)

    def add(self, fd: int) -> None:
        if fd >= len(self.flags):
            n = max(fd + 1, 2 * len(self.flags), 64)
            extra = n - len(self.flags)
            self.flags = np.concatenate([self.flags, np.zeros(extra, dtype=np.int64)])
            self.peer = np.concatenate([self.peer, np.zeros((extra, 2), dtype=np.int64)])
            self.slot_of = np.concatenate([self.slot_of, np.full((extra, 256), -1, dtype=np.int64)])
            self.rx = np.concatenate([self.rx, np.zeros((extra, 2), dtype=np.int64)])
            self.mark = np.concatenate([self.mark, np.zeros(extra, dtype=np.int64)])
        self.flags[fd] = FD_KNOWN
        self.peer[fd] = -1
        self.slot_of[fd] = -1
        self.rx[fd] = 0

    def remove(self, fd: int) -> tuple[int, int]:
        """Forget ``fd`` (its number may be reused); returns its fast-lane (messages, bytes)."""
        if fd >= len(self.flags):
            return 0, 0
        counts = int(self.rx[fd, 0]), int(self.rx[fd, 1])
        self.add(fd)
        self.flags[fd] = 0
        return counts

    def set_flag(self, fd: int, flag: int, on: bool) -> None:
        if on:
            self.flags[fd] |= flag
        else:
            self.flags[fd] &= ~flag

    def set_peer(self, fd: int, addr: tuple[str, int] | None) -> None:
        """The one address the socket's datagrams may come from on the fast lane (None: none)."""
        ip = ipv4(addr[0]) if addr is not None else None
        self.peer[fd] = -1 if ip is None or addr is None else (ip, addr[1])

    def run(self, epfd: int, rounds_max: int) -> tuple[int, int, int, bool]:
        self.batch += 1
        t = self.table
        return ingest(epfd, self.events, self.flags, self.peer, self.slot_of, self.rx, self.mark, self.batch,
                      t.f, t.i, t.samples, t.peaks, t.gaps, t.window_s, t.max_samples, self.buf, self.slow,
                      self.tlog, rounds_max, EPOLL_EVENT_SIZE)

    def slow_datagram(self, k: int) -> tuple[int, bytes, tuple[str, int]]:
        fd, start, length, ip, port = (int(x) for x in self.slow[k])
        addr = f"{ip >> 24}.{(ip >> 16) & 255}.{(ip >> 8) & 255}.{ip & 255}"
        return fd, self.buf[start:start + length].tobytes(), (addr, port)

    def tlog_frame(self, k: int) -> tuple[int, bytes]:
        fd, start, length = (int(x) for x in self.tlog[k])
        return fd, self.buf[start:start + length].tobytes()


_warm = False


def warm_up() -> None:
    """Load (or, the first time on a machine, compile: about 15 s, then cached on disk) every kernel with the
    argument types the ground station passes, so that no flight stalls on it later. Once a process.

    Call it before the event loop runs (``formation gcs`` does, and :class:`gcs.station.GroundStation`
    does on construction): inside a loop, loading the kernels (about 0.4 s) would stall every link and,
    at a simulator speed-up K, cost K times as much vehicle time. Importing this module compiles nothing."""
    global _warm
    if _warm:
        return
    _warm = True
    lane = FastLane()
    lane.run(-1, 1)  # epoll_wait on no descriptor: returns at once
    t = lane.table
    row = t.allocate()
    t.apply(row, MSG_ATTITUDE, 1, 0, np.zeros(7), 0.0)
    t.clock_add(row, 1000, 0.5)
    count_seq(t.i, t.gaps, row, 1, 1)
    apply_heartbeat(t.f, t.i, t.gaps, row, 1, 2, 0, 2, 3, 0, 3, 0.5)
    check(MSG_ATTITUDE, np.zeros(7))
    empty = np.zeros(0, dtype=np.int64)
    send_frames(empty, empty, empty, empty, empty, empty, 0, 0, np.zeros((0, 1), dtype=np.uint8),
                np.zeros((0, 13), dtype=np.uint8), empty.copy(), empty.copy())


def values_array(values: Any) -> np.ndarray:
    """A hot message's value tuple as the float64 array :func:`apply` takes (ValueError on a non-number)."""
    try:
        return np.array(values, dtype=np.float64)
    except (TypeError, OverflowError) as exc:
        raise ValueError(str(exc)) from exc

