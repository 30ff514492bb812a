"""Drivers: the Inspire hand against pymodbus's own TCP server on loopback, the UR envelope.

The hand side runs a real ``pymodbus`` ``ModbusTcpServer`` on 127.0.0.1 (a
free port) in a background thread with its own asyncio loop. Its datastore
is a ``SimDevice`` holding the RH56 register blocks; a hand emulator (a test
fixture, not library code) answers through the device's action hook and a
task on the server loop moves ANGLE_ACT toward ANGLE_SET at a finite speed.
The emulator also reproduces the hand's off-by-one transaction-id echo.
Its register encoding is written here with ``struct``, independently of the
driver's codecs.

The arm side has no robot: the envelope is pure NumPy, the streaming logic
runs against a recording stand-in for ur_rtde's two interfaces (named as
such), and ``URArm.connect`` is tried against 127.0.0.1 where no controller
listens.
"""

from __future__ import annotations

import asyncio
import math
import socket
import struct
import sys
import threading
import time

import numpy as np
import pytest

from edgs_jax.drivers import (
    ErrorBits,
    HandStatus,
    InspireHand,
    RealRobot,
    Register,
    SafetyEnvelope,
    URArm,
    resample_trajectory,
    ur5_fk_frames,
)
from edgs_jax.drivers import inspire
from edgs_jax.errors import DriverError, HandFaultError, InputError, SafetyEnvelopeError

pymodbus_server = pytest.importorskip("pymodbus.server")
from pymodbus.constants import ExcCodes  # noqa: E402
from pymodbus.simulator import DataType, SimData, SimDevice  # noqa: E402

H_STATE_TOLERANCE = 1e-3  # the emulator reports positions rounded to 1/1000
FK_TOLERANCE = 1e-12  # m, rad: DH FK vs the URDF joint chain
GRAM = 9.80665e-3  # N per gram-force

# ------------------------------------------------------------------ hand emulator


def _words_int16(values) -> list[int]:
    return list(struct.unpack(f">{len(values)}H", struct.pack(f">{len(values)}h", *values)))


def _int16(word: int) -> int:
    return struct.unpack(">h", struct.pack(">H", word))[0]


def _words_bytes(values) -> list[int]:
    """Six bytes into three registers, DOF 2k in the high byte."""
    return list(struct.unpack(">3H", bytes(values)))


class HandEmulator:
    """An RH56 as the Modbus server sees it (test fixture).

    Positions are raw 0..1000 (1000 open). A DOF moves toward ANGLE_SET at
    ``FULL_SPEED * SPEED_SET / 1000`` raw units per second; moving it reports
    status 1 (closing) or 0 (opening), arrived 2. A DOF with an ``obstacle``
    raw position stops there while closing with status 3 and its FORCE_SET
    on FORCE_ACT. ``inject_fault`` sets a fault status and ERROR bits;
    writing 1 to CLEAR_ERROR clears them. FORCE_ACT carries a signed sensor
    offset per DOF. ANGLE_SET = -1 keeps the DOF's previous target.
    """

    FULL_SPEED = 20000.0  # raw/s at SPEED_SET 1000 (the real hand: ~4000)
    TICK_S = 0.002
    FORCE_OFFSET_G = (-12, 0, 3, -1, 7, -300)
    BLOCKS = {  # address: (count, read-only)
        Register.CLEAR_ERROR: (1, False),
        Register.ANGLE_SET: (6, False),
        Register.FORCE_SET: (6, False),
        Register.SPEED_SET: (6, False),
        Register.ANGLE_ACT: (6, True),
        Register.FORCE_ACT: (6, True),
        Register.ERROR: (3, True),
        Register.STATUS: (3, True),
        Register.TEMP: (3, True),
    }

    def __init__(self, tid_offset: int = 1):
        self.lock = threading.Lock()
        self.tid_offset = tid_offset
        self.angle_set = [1000] * 6
        self.angle_act = [1000.0] * 6
        self.speed_set = [1000] * 6
        self.force_set = [1000] * 6
        self.status = [int(HandStatus.POSITION_REACHED)] * 6
        self.error = [0] * 6
        self.temp = [31, 32, 33, 34, 35, 36]
        self.obstacle: list[int | None] = [None] * 6
        self.frozen = [False] * 6  # set by inject_fault: the DOF stays as injected until CLEAR_ERROR
        self.writes: list[tuple[int, list[int], float]] = []  # (address, words, monotonic time)
        self.connects: list[float] = []

    def simdevice(self) -> SimDevice:
        data = [
            SimData(int(addr), count=n, values=0, datatype=DataType.REGISTERS, readonly=ro)
            for addr, (n, ro) in self.BLOCKS.items()
        ]
        return SimDevice(id=1, simdata=data, action=self.action)

    def inject_fault(self, dof: int, status: int, error_bits: int) -> None:
        with self.lock:
            self.status[dof], self.error[dof], self.frozen[dof] = status, error_bits, True

    def written(self) -> list[tuple[int, list[int]]]:
        with self.lock:
            return [(a, w) for a, w, _ in self.writes]

    async def action(self, fc, start, address, count, registers, values):
        """pymodbus SimDevice hook: apply writes, then publish the state into the registers."""
        with self.lock:
            if values is not None:
                self.writes.append((address, list(values), time.monotonic()))
                if (exc := self._apply_write(address, values)) is not None:
                    return exc
            self._publish(start, registers)
        return None

    def _apply_write(self, address: int, values: list[int]):
        if address == Register.CLEAR_ERROR and values == [1]:
            for i in range(6):
                if self.frozen[i]:
                    self.status[i], self.frozen[i] = int(HandStatus.POSITION_REACHED), False
                self.error[i] = 0
            return None
        if address not in (Register.ANGLE_SET, Register.FORCE_SET, Register.SPEED_SET) or len(values) != 6:
            return ExcCodes.ILLEGAL_ADDRESS
        signed = [_int16(w) for w in values]
        if address == Register.ANGLE_SET:
            for i, v in enumerate(signed):
                if v == -1:
                    values[i] = self.angle_set[i]  # the register keeps the old target
                elif 0 <= v <= 1000:
                    self.angle_set[i] = v
                else:
                    return ExcCodes.ILLEGAL_VALUE
        else:
            if not all(0 <= v <= 1000 for v in signed):
                return ExcCodes.ILLEGAL_VALUE
            (self.speed_set if address == Register.SPEED_SET else self.force_set)[:] = signed
        return None

    def _publish(self, start: int, registers: list[int]) -> None:
        force = [
            self.FORCE_OFFSET_G[i] + (self.force_set[i] if self.status[i] == HandStatus.FORCE_REACHED else 0)
            for i in range(6)
        ]
        blocks = {
            Register.ANGLE_SET: self.angle_set,
            Register.SPEED_SET: self.speed_set,
            Register.FORCE_SET: self.force_set,
            Register.ANGLE_ACT: [round(a) for a in self.angle_act],
            Register.FORCE_ACT: _words_int16(force),
            Register.ERROR: _words_bytes(self.error),
            Register.STATUS: _words_bytes(self.status),
            Register.TEMP: _words_bytes(self.temp),
        }
        for addr, words in blocks.items():
            registers[addr - start : addr - start + len(words)] = words

    def tick(self, dt: float) -> None:
        with self.lock:
            for i in range(6):
                if self.frozen[i]:
                    continue  # faulted: stopped
                act, target = self.angle_act[i], self.angle_set[i]
                step = self.FULL_SPEED * max(self.speed_set[i], 1) / 1000.0 * dt
                closing = target < act
                new = max(target, act - step) if closing else min(target, act + step)
                wall = self.obstacle[i]
                if closing and wall is not None and new <= wall <= act:
                    self.angle_act[i], self.status[i] = float(wall), int(HandStatus.FORCE_REACHED)
                elif new == target:
                    self.angle_act[i] = float(new)
                    at_wall = wall is not None and new == wall
                    self.status[i] = int(HandStatus.FORCE_REACHED if at_wall else HandStatus.POSITION_REACHED)
                else:
                    self.angle_act[i] = new
                    self.status[i] = int(HandStatus.GRASPING if closing else HandStatus.RELEASING)

    async def run(self) -> None:
        last = time.monotonic()
        while True:
            await asyncio.sleep(self.TICK_S)
            now = time.monotonic()
            self.tick(now - last)
            last = now

    def trace_packet(self, sending: bool, data: bytes) -> bytes:
        """Server packet hook: echo the transaction id off by tid_offset, as the RH56 does."""
        if sending and self.tid_offset:
            tid = (int.from_bytes(data[:2], "big") + self.tid_offset) % 0x10000
            return tid.to_bytes(2, "big") + data[2:]
        return data

    def trace_connect(self, connected: bool) -> None:
        if connected:
            with self.lock:
                self.connects.append(time.monotonic())


class HandServer:
    """pymodbus ModbusTcpServer + emulator task on their own loop in a background thread."""

    def __init__(self, emulator: HandEmulator):
        self.emulator = emulator
        self.loop = asyncio.new_event_loop()
        self.thread = threading.Thread(target=self.loop.run_forever, name="hand-server", daemon=True)

    def start(self) -> int:
        self.thread.start()
        self.server, self.task = self._call(self._start())
        return self.server.transport.sockets[0].getsockname()[1]

    async def _start(self):
        server = pymodbus_server.ModbusTcpServer(
            self.emulator.simdevice(),
            address=("127.0.0.1", 0),
            trace_packet=self.emulator.trace_packet,
            trace_connect=self.emulator.trace_connect,
        )
        await server.serve_forever(background=True)
        return server, asyncio.get_running_loop().create_task(self.emulator.run())

    async def _stop(self):
        self.task.cancel()
        await asyncio.gather(self.task, return_exceptions=True)
        await self.server.shutdown()
        await asyncio.sleep(0)  # let the transports finish closing

    def _call(self, coro, timeout: float = 5.0):
        return asyncio.run_coroutine_threadsafe(coro, self.loop).result(timeout)

    def stop(self) -> None:
        self._call(self._stop())
        self.loop.call_soon_threadsafe(self.loop.stop)
        self.thread.join(5.0)
        self.loop.close()


@pytest.fixture
def hand_server(request):
    """(emulator, port) of a running server; ``@pytest.mark.parametrize('hand_server', [0], indirect=True)`` sets tid_offset."""
    emulator = HandEmulator(tid_offset=getattr(request, "param", 1))
    server = HandServer(emulator)
    port = server.start()
    yield emulator, port
    server.stop()


@pytest.fixture
def hand(hand_server):
    emulator, port = hand_server
    driver = InspireHand("127.0.0.1", port, timeout=1.0, min_write_interval=0.005, reconnect_wait=0.0)
    yield driver
    driver.close()


# --------------------------------------------------------------------- hand tests
H_EXAMPLE = np.array([0.0, 0.25, 0.5, 0.75, 1.0, 0.1234])
RAW_EXAMPLE = [1000, 750, 500, 250, 0, 877]  # round(1000 * (1 - h))


def test_set_hand_writes_registers_in_order(hand, hand_server):
    emulator, _ = hand_server
    hand.set_hand(H_EXAMPLE, speed=0.5, force=np.array([0.1, 0.2, 0.3, 0.4, 0.5, 0.6]))
    assert emulator.written() == [
        (Register.SPEED_SET, [500] * 6),
        (Register.FORCE_SET, [100, 200, 300, 400, 500, 600]),
        (Register.ANGLE_SET, RAW_EXAMPLE),
    ]
    hand.set_hand(np.zeros(6), speed=0.5, force=None)  # unchanged speed is not re-sent
    assert emulator.written()[3:] == [(Register.ANGLE_SET, [1000] * 6)]


def test_state_read_back_and_decoded(hand, hand_server):
    emulator, _ = hand_server
    hand.set_hand(H_EXAMPLE)
    state = hand.wait_until_settled(timeout=2.0)
    h, force, status = state  # unpacks as the interface promises
    np.testing.assert_allclose(h, H_EXAMPLE, atol=H_STATE_TOLERANCE)
    assert status.tolist() == [HandStatus.POSITION_REACHED] * 6
    np.testing.assert_allclose(force, np.array(HandEmulator.FORCE_OFFSET_G) * GRAM)  # signed int16 decoded
    np.testing.assert_array_equal(hand.read_native(), RAW_EXAMPLE)
    np.testing.assert_array_equal(hand.read_temperature(), emulator.temp)
    assert hand.transaction_id_fixes > 0  # the emulated off-by-one echo was repaired


def test_nan_sends_minus_one_and_leaves_dof_unchanged(hand, hand_server):
    emulator, _ = hand_server
    hand.set_hand(np.full(6, 0.5))
    hand.wait_until_settled(timeout=2.0)
    h = np.array([np.nan, 1.0, np.nan, 0.2, 1.0, np.nan])
    hand.set_hand(h)
    assert emulator.written()[-1] == (Register.ANGLE_SET, [0xFFFF, 0, 0xFFFF, 800, 0, 0xFFFF])
    state = hand.wait_until_settled(timeout=2.0)
    np.testing.assert_allclose(state.h, [0.5, 1.0, 0.5, 0.2, 1.0, 0.5], atol=H_STATE_TOLERANCE)


def test_obstacle_reports_force_reached(hand, hand_server):
    emulator, _ = hand_server
    emulator.obstacle[3] = 400  # the index meets an object at raw 400 (h = 0.6)
    hand.set_hand(np.ones(6), force=0.25)
    state = hand.wait_until_settled(timeout=2.0)
    assert state.status[3] == HandStatus.FORCE_REACHED
    assert state.h[3] == pytest.approx(0.6, abs=H_STATE_TOLERANCE)
    assert state.force[3] == pytest.approx((250 + HandEmulator.FORCE_OFFSET_G[3]) * GRAM)


def test_fault_raises_naming_dof_and_code_then_clears(hand, hand_server):
    emulator, _ = hand_server
    emulator.inject_fault(4, int(HandStatus.STALL), int(ErrorBits.STALL | ErrorBits.OVER_CURRENT))
    with pytest.raises(HandFaultError) as info:
        hand.hand_state()
    message = str(info.value)
    assert "thumb_bend" in message and "status 6 STALL" in message and "stall, over_current" in message
    assert info.value.faults == {"thumb_bend": (6, 5)}
    assert info.value.state.status[4] == 6
    assert hand.hand_state(check_faults=False).status[4] == 6
    hand.clear_errors()
    assert emulator.written()[-1] == (Register.CLEAR_ERROR, [1])
    assert hand.hand_state().status.tolist() == [HandStatus.POSITION_REACHED] * 6


def test_unknown_status_code_is_a_fault(hand, hand_server):
    emulator, _ = hand_server
    emulator.inject_fault(0, 4, 0)
    with pytest.raises(HandFaultError, match=r"little: status 4 unknown\(4\)"):
        hand.hand_state()


@pytest.mark.parametrize(
    "h, kwargs, match",
    [
        ([0, 0, 0, 0, 0, 1.2], {}, "thumb_rotation=1.2"),
        ([-0.1, 0, 0, 0, 0, 0], {}, "little=-0.1"),
        ([0, 0, 0, 0, 0, np.inf], {}, "in \\[0, 1\\]"),
        ([0.5] * 5, {}, "shape \\(6,\\)"),
        ([0.5] * 6, {"speed": 1.5}, "speed must lie in"),
        ([0.5] * 6, {"force": [0.5] * 3}, "force must be a scalar or shape"),
    ],
)
def test_bad_hand_command_raises_input_error_and_sends_nothing(hand, hand_server, h, kwargs, match):
    emulator, _ = hand_server
    with pytest.raises(InputError, match=match):
        hand.set_hand(h, **kwargs)
    assert emulator.written() == []


def test_stop_holds_the_current_position(hand, hand_server):
    emulator, _ = hand_server
    hand.set_hand(np.ones(6), speed=0.01)  # 200 raw/s: a 1000-unit stroke takes 5 s
    while not np.all(hand.read_native() < 1000):  # until every DOF has left the open position
        time.sleep(0.005)
    hand.stop()
    held = emulator.written()[-1]
    assert held[0] == Register.ANGLE_SET and all(0 < v < 1000 for v in held[1])
    state = hand.wait_until_settled(timeout=1.0)
    np.testing.assert_allclose(state.h, 1.0 - np.array(held[1]) / 1000.0, atol=H_STATE_TOLERANCE)


def test_writes_are_spaced_by_the_rate_limit(hand_server):
    emulator, port = hand_server
    interval = 0.03
    with InspireHand("127.0.0.1", port, min_write_interval=interval, reconnect_wait=0.0) as hand:
        hand.set_hand(np.full(6, 0.5), speed=0.5, force=0.5)  # three writes back to back
    times = [t for _, _, t in emulator.writes]
    assert len(times) == 3
    assert min(np.diff(times)) >= interval * 0.9  # server-side receive times; 10 % for scheduling jitter


def test_reconnect_waits_after_close(hand_server):
    emulator, port = hand_server
    wait = 0.05
    hand = InspireHand("127.0.0.1", port, reconnect_wait=wait)
    hand.close()
    closed = inspire._LAST_CLOSE[("127.0.0.1", port)]
    hand.connect()
    hand.close()
    assert len(emulator.connects) == 2 and emulator.connects[1] - closed >= wait


def test_connection_refused_is_a_clear_driver_error():
    with socket.socket() as s:  # bound, not listening: connects are refused
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
        with pytest.raises(DriverError, match=f"127.0.0.1:{port}.*refused or unreachable"):
            InspireHand("127.0.0.1", port, timeout=1.0, reconnect_wait=0.0)


@pytest.mark.parametrize("hand_server", [1], indirect=True)
def test_strict_client_fails_on_the_off_by_one_echo(hand_server):
    _, port = hand_server
    with pytest.raises(DriverError, match="does not answer"):
        InspireHand("127.0.0.1", port, timeout=0.2, retries=0, reconnect_wait=0.0, fix_transaction_id=False)


@pytest.mark.parametrize("hand_server", [0], indirect=True)
def test_exact_echo_needs_no_fix(hand_server):
    _, port = hand_server
    with InspireHand("127.0.0.1", port, reconnect_wait=0.0) as hand:
        hand.set_hand(H_EXAMPLE)
        hand.wait_until_settled(timeout=2.0)
        np.testing.assert_array_equal(hand.read_native(), RAW_EXAMPLE)
        assert hand.transaction_id_fixes == 0


def test_wrong_device_id_is_a_driver_error(hand_server):
    _, port = hand_server
    with pytest.raises(DriverError, match="device id 7"):
        InspireHand("127.0.0.1", port, device_id=7, reconnect_wait=0.0)


def test_codecs_match_struct():
    rng = np.random.default_rng(0)
    signed = rng.integers(-32768, 32768, size=6).tolist()
    words = inspire.encode_int16(signed)
    assert words == _words_int16(signed)
    assert inspire.decode_int16(words).tolist() == signed
    raw = rng.integers(0, 256, size=6).tolist()
    assert inspire.pack_bytes(raw) == _words_bytes(raw)
    assert inspire.unpack_bytes(_words_bytes(raw)).tolist() == raw
    h = rng.uniform(0, 1, size=(20, 6))
    expected = [[round(1000 * (1 - v)) for v in row] for row in h]
    assert inspire.h_to_native(h).tolist() == expected
    np.testing.assert_allclose(inspire.native_to_h(np.array(expected)), h, atol=5e-4)


def test_native_map_agrees_with_kernels_if_present():
    hand_kernels = pytest.importorskip("edgs_kernels.hand")
    h = np.random.default_rng(1).uniform(0, 1, size=(50, 6))
    np.testing.assert_array_equal(inspire.h_to_native(h), np.asarray(hand_kernels.hand_native_command(h)))


def test_driver_imports_pymodbus_only_on_connect():
    code = "import sys, edgs_jax.drivers; print('pymodbus' in sys.modules, 'rtde_control' in sys.modules)"
    import subprocess

    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["False", "False"]


# ---------------------------------------------------------------------- arm tests
Q_HOME = np.array([0.0, -math.pi / 2, math.pi / 2, -math.pi / 2, -math.pi / 2, 0.0])  # flange down, 0.43 m up
DT = 0.008


def _smooth_move(q0, q1, duration: float, dt: float = DT) -> np.ndarray:
    """Cosine-profile joint move q0 -> q1 (starts and ends at rest)."""
    s = 0.5 - 0.5 * np.cos(np.linspace(0.0, math.pi, int(round(duration / dt)) + 1))
    return q0 + s[:, None] * (np.asarray(q1) - q0)


def _urdf_tool0(q) -> np.ndarray:
    """tool0 pose from the UR5 URDF joint origins (xyz, rpy), an independent parameterisation."""
    from scipy.spatial.transform import Rotation

    joints = [
        ((0, 0, 0.089159), (0, 0, 0)),
        ((0, 0, 0), (math.pi / 2, 0, 0)),
        ((-0.425, 0, 0), (0, 0, 0)),
        ((-0.39225, 0, 0.10915), (0, 0, 0)),
        ((0, -0.09465, 0), (math.pi / 2, 0, 0)),
        ((0, 0.0823, 0), (math.pi / 2, math.pi, math.pi)),
    ]

    def T(xyz, rpy, yaw=0.0):
        M = np.eye(4)
        M[:3, :3] = Rotation.from_euler("xyz", rpy).as_matrix() @ Rotation.from_euler("z", yaw).as_matrix()
        M[:3, 3] = xyz
        return M

    M = np.eye(4)
    for (xyz, rpy), qi in zip(joints, q):
        M = M @ T(xyz, rpy, qi)
    return M @ T((0, 0, 0), (0, -math.pi / 2, -math.pi / 2)) @ T((0, 0, 0), (math.pi / 2, 0, math.pi / 2))


def test_fk_matches_urdf_chain_and_known_pose():
    q = np.random.default_rng(2).uniform(-math.pi, math.pi, size=(16, 6))
    frames = ur5_fk_frames(q)  # batched (16, 7, 4, 4)
    for k in range(len(q)):
        np.testing.assert_allclose(frames[k, 6], _urdf_tool0(q[k]), atol=FK_TOLERANCE)
    # at q = 0 the flange sits at (a2 + a3, -(d4 + d6), d1 - d5)
    np.testing.assert_allclose(ur5_fk_frames(np.zeros(6))[6, :3, 3], [-0.81725, -0.19145, 0.089159 - 0.09465], atol=FK_TOLERANCE)


def test_fk_agrees_with_the_kernel():
    """The driver's NumPy FK (float64, no XLA in the safety path) equals the JAX kernel's."""
    from edgs_kernels.ur5 import ur5_fk_frames as kernel_fk_frames

    q = np.random.default_rng(3).uniform(-math.pi, math.pi, size=(4, 6))
    for qk in q:
        np.testing.assert_allclose(ur5_fk_frames(qk), np.asarray(kernel_fk_frames(qk)), atol=FK_TOLERANCE)


def test_envelope_accepts_a_smooth_move():
    q = _smooth_move(Q_HOME, Q_HOME + np.array([0.4, 0.2, -0.3, 0.2, 0.3, 0.5]), duration=2.0)
    SafetyEnvelope().check(q, DT)


def _violation(q, dt=DT, **envelope) -> SafetyEnvelopeError:
    with pytest.raises(SafetyEnvelopeError) as info:
        SafetyEnvelope(**envelope).check(q, dt)
    return info.value


def test_envelope_joint_limit():
    q = _smooth_move(Q_HOME, Q_HOME + np.array([0, 0, 1.8, 0, 0, 0]), duration=3.0)  # elbow past +pi
    err = _violation(q)
    assert err.limit == "joint_position" and "elbow" in str(err)
    assert q[err.waypoint, 2] > math.pi >= q[err.waypoint - 1, 2]


def test_envelope_velocity_and_acceleration():
    q = _smooth_move(Q_HOME, Q_HOME + np.array([2.0, 0, 0, 0, 0, 0]), duration=0.5)  # peak 2 pi rad/s
    err = _violation(q)
    assert err.limit == "joint_velocity" and "shoulder_pan" in str(err)
    step = np.vstack([Q_HOME, Q_HOME + [0, 0, 0, 0, 0, 0.02]])  # 2.5 rad/s from rest in 8 ms: 312 rad/s^2
    err = _violation(step)
    assert err.limit == "joint_acceleration" and err.waypoint == 0 and "wrist_3" in str(err)
    _violation(step, max_joint_velocity=1.0)  # a tighter configured velocity limit also applies
    SafetyEnvelope(max_joint_acceleration=40.0, rest_at_ends=False).check(step, DT)  # only the step itself


def test_envelope_table_height_and_workspace():
    down = Q_HOME + np.array([0, 0.45, 0, 0, 0, 0])  # shoulder lifts down: the hand reaches the table
    err = _violation(_smooth_move(Q_HOME, down, duration=2.0))
    assert err.limit == "min_height" and "below the table" in str(err)
    err = _violation(_smooth_move(Q_HOME, Q_HOME, duration=0.1), workspace_upper=(1.0, 1.0, 0.3))
    assert err.limit == "workspace" and err.waypoint == 0
    raised = np.eye(4)
    raised[2, 3] = 0.5  # base mounted 0.5 m above the table: the same move is fine
    SafetyEnvelope(T_world_base=raised, workspace_upper=(1, 1, 2)).check(_smooth_move(Q_HOME, down, duration=2.0), DT)


def test_envelope_tool_speed():
    q = _smooth_move(Q_HOME, Q_HOME + np.array([1.5, 0, 0, 0, 0, 0]), duration=1.0)  # ~2.4 rad/s swing
    err = _violation(q, max_tool_velocity=0.5)
    assert err.limit == "tool_velocity"


def test_envelope_rejects_limits_above_ur_rtde():
    with pytest.raises(InputError, match="3.14"):
        SafetyEnvelope(max_joint_velocity=4.0)
    with pytest.raises(InputError, match="shape \\(T, 6\\)"):
        SafetyEnvelope().check(np.zeros((4, 5)), DT)
    with pytest.raises(InputError, match="non-finite"):
        SafetyEnvelope().check(np.full((2, 6), np.nan), DT)


def test_resample_keeps_ends_and_spacing():
    q = _smooth_move(Q_HOME, Q_HOME + 0.3, duration=1.0, dt=0.1)
    fine = resample_trajectory(q, 0.1, DT)
    assert fine.shape == (126, 6)
    np.testing.assert_allclose(fine[[0, -1]], q[[0, -1]])
    np.testing.assert_allclose(fine[::25][:5], q[::2][:5], atol=1e-12)  # 25 * 8 ms = 0.2 s


class RecordingRTDE:
    """Stand-in for ur_rtde's RTDEControl + RTDEReceive interfaces: records calls, tracks servo targets."""

    def __init__(self, q0, stop_after: int | None = None):
        self.q = np.array(q0, dtype=float)
        self.calls: list[tuple] = []
        self.stop_after = stop_after
        self.servo_count = 0

    def getActualQ(self):
        return self.q.tolist()

    def initPeriod(self):
        return len(self.calls)

    def waitPeriod(self, t_start):
        self.calls.append(("waitPeriod",))

    def servoJ(self, q, speed, acceleration, time_s, lookahead, gain):
        self.calls.append(("servoJ", tuple(q), time_s, lookahead, gain))
        self.q = np.array(q)
        self.servo_count += 1
        return True

    def isProtectiveStopped(self):
        return self.stop_after is not None and self.servo_count >= self.stop_after

    def isEmergencyStopped(self):
        return False

    def isProgramRunning(self):
        return True

    def servoStop(self, a=10.0):
        self.calls.append(("servoStop",))

    def stopJ(self, a=2.0, asynchronous=False):
        self.calls.append(("stopJ", a))

    def stopScript(self):
        self.calls.append(("stopScript",))

    def disconnect(self):
        self.calls.append(("disconnect",))

    def servo_targets(self) -> np.ndarray:
        return np.array([c[1] for c in self.calls if c[0] == "servoJ"])


def test_ur_arm_streams_servoj_then_stops():
    rtde = RecordingRTDE(Q_HOME)
    arm = URArm(rtde, rtde, lookahead_time=0.05)
    q = _smooth_move(Q_HOME, Q_HOME + 0.2, duration=0.4)
    arm.follow_trajectory(q, DT)
    targets = rtde.servo_targets()
    hold = math.ceil(0.05 / DT) + 1
    np.testing.assert_array_equal(targets[: len(q)], q)
    np.testing.assert_array_equal(targets[len(q) :], np.repeat(q[-1:], hold, axis=0))
    assert all(c[2:] == (DT, 0.05, 300.0) for c in rtde.calls if c[0] == "servoJ")
    assert rtde.calls[-1] == ("servoStop",)
    np.testing.assert_allclose(arm.joint_positions(), q[-1])


def test_ur_arm_sends_nothing_on_violation_or_bad_start():
    rtde = RecordingRTDE(Q_HOME)
    arm = URArm(rtde, rtde)
    with pytest.raises(SafetyEnvelopeError, match="min_height|below the table"):
        arm.follow_trajectory(_smooth_move(Q_HOME, Q_HOME + [0, 0.45, 0, 0, 0, 0], duration=2.0), DT)
    with pytest.raises(SafetyEnvelopeError, match="waypoint 0: joint elbow starts"):
        arm.follow_trajectory(_smooth_move(Q_HOME + [0, 0, 0.1, 0, 0, 0], Q_HOME, duration=1.0), DT)
    with pytest.raises(InputError, match="controller period"):
        arm.follow_trajectory(_smooth_move(Q_HOME, Q_HOME, duration=0.1, dt=0.002), 0.002)
    assert rtde.calls == []


def test_ur_arm_protective_stop_mid_trajectory():
    rtde = RecordingRTDE(Q_HOME, stop_after=10)
    arm = URArm(rtde, rtde)
    with pytest.raises(DriverError, match="stopped .* at waypoint 9"):
        arm.follow_trajectory(_smooth_move(Q_HOME, Q_HOME + 0.2, duration=0.4), DT)
    assert rtde.servo_count == 10 and rtde.calls[-1] == ("servoStop",)
    with pytest.raises(DriverError, match="protective stop"):
        arm.follow_trajectory(_smooth_move(rtde.q, rtde.q, duration=0.1), DT)


def _connect_in_thread(fn, timeout: float = 10.0):
    """Run fn in a daemon thread; (finished, exception) - a hung connect cannot stall the suite."""
    box = {}

    def target():
        try:
            box["result"] = fn()
        except BaseException as exc:  # noqa: BLE001 - handed back to the test
            box["error"] = exc

    thread = threading.Thread(target=target, daemon=True)
    thread.start()
    thread.join(timeout)
    return not thread.is_alive(), box


def test_ur_connect_without_robot_is_a_quick_driver_error():
    pytest.importorskip("rtde_receive")
    finished, box = _connect_in_thread(lambda: URArm.connect("127.0.0.1"))
    assert finished, "URArm.connect hung with no controller on 127.0.0.1"
    assert isinstance(box.get("error"), DriverError) and "127.0.0.1:30004" in str(box["error"])


def test_ur_missing_package_is_a_clear_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "rtde_control", None)  # import fails as if not installed
    with pytest.raises(DriverError, match=r"pip install 'edgs-jax\[ur\]'"):
        URArm.connect("127.0.0.1")


# -------------------------------------------------------------------- composition
def test_real_robot_routes_calls(hand, hand_server):
    emulator, _ = hand_server
    rtde = RecordingRTDE(Q_HOME)
    with RealRobot(URArm(rtde, rtde), hand) as robot:
        robot.follow_trajectory(_smooth_move(Q_HOME, Q_HOME + 0.1, duration=0.2), DT)
        robot.set_hand(H_EXAMPLE)
        h, _, status = robot.wait_until_settled(timeout=2.0)
        np.testing.assert_allclose(h, H_EXAMPLE, atol=H_STATE_TOLERANCE)
        robot.stop()
        assert ("stopJ", 2.0) in rtde.calls and emulator.written()[-1] == (Register.ANGLE_SET, RAW_EXAMPLE)
    assert rtde.calls[-3:] == [("stopScript",), ("disconnect",), ("disconnect",)]
    with pytest.raises(DriverError, match="not connected"):
        hand.hand_state()


def test_from_config_checks_keys_and_fails_cleanly(hand_server):
    emulator, port = hand_server
    with pytest.raises(InputError, match="unknown keys \\['ip'\\]"):
        RealRobot.from_config({"arm": {"host": "127.0.0.1"}, "hand": {"ip": "127.0.0.1"}})
    with pytest.raises(InputError, match="envelope'\\] has unknown keys"):
        RealRobot.from_config({"arm": {"host": "127.0.0.1", "envelope": {"vmax": 1}}, "hand": {}})
    pytest.importorskip("rtde_receive")
    config = {
        "arm": {"host": "127.0.0.1", "envelope": {"min_height": 0.05, "workspace_upper": [1, 1, 1]}},
        "hand": {"host": "127.0.0.1", "port": port, "reconnect_wait": 0.0},
    }
    finished, box = _connect_in_thread(lambda: RealRobot.from_config(config))
    assert finished and isinstance(box.get("error"), DriverError) and "RTDE" in str(box["error"])
    assert emulator.connects == []  # the arm failed first; the hand was never opened

