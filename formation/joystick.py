"""``formation joystick``: send MANUAL_CONTROL to the ground station from a gamepad, the keyboard or a script.

Wire format (QGroundControl's conventions, what ``gcs.human`` reads): MANUAL_CONTROL at
``--rate-hz`` (25 Hz) to ``--to`` (default ``udpout:127.0.0.1:14600``), MAVLink 2, sender system
``--sysid`` (255, ArduPilot's MAV_GCS_SYSID default), component 190 (MAV_COMP_ID_MISSIONPLANNER),
``target`` = the leader's system id (``--target``, 1); x forward, y right, r yaw in -1000..1000,
z thrust/climb in 0..1000 with 500 neutral. A HEARTBEAT (type GCS, autopilot INVALID) every
second. ``--key FILE`` signs every outgoing packet (MAVLink 2 signing, link id 0).

Sources:

* gamepad (default): pygame-ce / SDL2 joystick ``--device``. The pad file ``--mapping`` (default
  ``configs/joystick.yaml``) says which raw axis is each stick direction; ``--stick-mode`` says what
  each stick does, as QGroundControl's transmitter modes (x = pitch / forward, y = roll / right,
  z = throttle / climb, r = yaw; :mod:`formation.joystick_mapping` has the table):

  ==== =================================== ===================================
  mode left stick (up/down, left/right)    right stick (up/down, left/right)
  ==== =================================== ===================================
  1    forward/back (x), yaw (r)           climb/descend (z), right/left (y)
  2    climb/descend (z), yaw (r)          forward/back (x), right/left (y)
  3    forward/back (x), right/left (y)    climb/descend (z), yaw (r)
  4    climb/descend (z), right/left (y)   forward/back (x), yaw (r)
  ==== =================================== ===================================

  Mode 2 is the default, as in QGroundControl; the layout before it (translation on the left stick,
  climb and yaw on the right) is Mode 3. Unplugged: a few neutral packets, then nothing (the ground
  station's stale-input deadman takes over) and exit 3. ``--show-axes`` prints the raw axes and
  buttons to help write a pad file.
* ``--keyboard``: fixed keys, whatever ``--stick-mode`` (a terminal has no sticks): arrows or WASD =
  forward/back/left/right (x/y), R/F or PageUp/PageDown = climb/descend (z), Q/E = yaw (r), space =
  neutral; a key counts as held while the terminal auto-repeats it and returns to neutral
  shortly after it is released.
* ``SCENARIO`` (positional): replays ``human.profile`` of a scenario file. At mission time t the
  velocity u(t) (ENU m/s: x east, y north, z up) is that of the segment with
  t_s <= t < t_s + duration_s, else zero, sent with the world-frame mapping the ground station
  inverts for ``human.frame: world`` (stick forward = north)::

      s_north = clamp(u_north / max, -1, 1)      x = round(1000 * c(s_north))
      s_east  = clamp(u_east  / max, -1, 1)      y = round(1000 * c(s_east))
      s_up    = clamp(u_up    / max, -1, 1)      z = 500 + round(500 * c(s_up))     r = 0

  with max = ``human.max_speed_m_s``. c(s) pre-compensates the ground station's deadband
  b = ``human.deadband`` (zero inside b, the rest rescaled): c(0) = 0, c(s) = sign(s) * (b + (1 - b)|s|),
  so the ground station reconstructs u(t) exactly instead of a slower u (for |u| = max it
  makes no difference). ``human.frame: heading`` is refused: the profile is world-frame and the
  tool does not know the leader's heading.

  Clock: ``--clock gcs`` (default) follows the ground station's NAMED_VALUE_FLOAT ``mission_t``
  (its reply to every MANUAL_CONTROL sender, absent before the formation engages): neutral until
  it first arrives, then the last value + local elapsed seconds * ``--speedup``.
  ``--clock wall``: t = ``--speedup`` * wall seconds since the start. Exit 0 after the profile has
  ended and 1 s of neutral.

Exit codes: 0 script done; 1 link error; 2 bad arguments, mapping, scenario or key file; 3 no
gamepad (not found, unplugged, or pygame-ce not installed); 130 Ctrl-C / SIGTERM (after a few
neutral packets).
"""

from __future__ import annotations

import argparse
import select
import signal
import sys
import threading
import time
from collections.abc import Callable
from typing import Any, TextIO

from formation.joystick_link import TO_HINT, JoystickLink, parse_to_url
from formation.joystick_mapping import (
    DEFAULT_STICK_MODE,
    NEUTRAL,
    STICK_MODES,
    Mapping,
    MappingError,
    Stick,
    describe_stick_mode,
    load_mapping,
)
from formation.joystick_sources import (
    End,
    GamepadDevice,
    GamepadSource,
    GcsClock,
    KeyboardSource,
    NoDeviceError,
    PygameGamepad,
    ScriptSource,
    Source,
    WallClock,
)
from mavio.errors import LinkError
from mavio.keys import key_file_warning, load_key
from mavio.urls import url_type

EXIT_OK, EXIT_LINK, EXIT_USAGE, EXIT_NO_DEVICE, EXIT_INTERRUPTED = 0, 1, 2, 3, 130
STOP_NEUTRAL_PACKETS = 5  # sent on Ctrl-C / SIGTERM; several, since UDP may drop one

DeviceOpener = Callable[[int], GamepadDevice]


DESCRIPTION = """\
MANUAL_CONTROL at --rate-hz to the ground station's joystick input (QGroundControl's conventions),
with a HEARTBEAT every second. The source is a gamepad (default), the keyboard (--keyboard), or the
human.profile of a SCENARIO replayed on the ground station's mission clock."""

EXAMPLES = (
    ("formation joystick configs/scenario2.yaml", "replay the human of scenario 2 to udpout:127.0.0.1:14600"),
    ("formation joystick --keyboard --to udpout://192.168.1.10:14600", "steer from this terminal's keys"),
    ("formation joystick --show-axes", "print a gamepad's raw axes and buttons (to write a mapping)"),
)

EXIT_CODES = (
    (EXIT_OK, "the scenario's script is done"),
    (EXIT_LINK, "link error"),
    (EXIT_USAGE, "bad arguments (a malformed URL included), mapping, scenario or key file"),
    (EXIT_NO_DEVICE, "no gamepad (not found, unplugged, or pygame-ce not installed)"),
    (EXIT_INTERRUPTED, "Ctrl-C or SIGTERM (after a few neutral packets)"),
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--to", default="udpout:127.0.0.1:14600", metavar="URL",
                   type=url_type(("udpout",), udp="udpout", hint=TO_HINT),
                   help="the ground station's joystick input, a UDP output (default udpout:127.0.0.1:14600; "
                        "also udpout://HOST:PORT, or MAVProxy's HOST:PORT)")
    p.add_argument("--target", type=int, default=1, metavar="ID", help="leader's system id (default 1)")
    p.add_argument("--sysid", type=int, default=255, metavar="ID",
                   help="our system id (default 255, ArduPilot's MAV_GCS_SYSID)")
    p.add_argument("--rate-hz", type=float, default=25.0, metavar="HZ", help="MANUAL_CONTROL rate (default 25)")
    p.add_argument("--mapping", default=None, metavar="FILE",
                   help="gamepad file: the raw axis of each stick direction (default configs/joystick.yaml)")
    p.add_argument("--stick-mode", type=int, choices=sorted(STICK_MODES), default=None, metavar="{1,2,3,4}",
                   help="what each gamepad stick does, QGroundControl's transmitter modes (default "
                        f"{DEFAULT_STICK_MODE}); forward = MANUAL_CONTROL x, sideways (right) = y, climb = z, "
                        "yaw = r. " + " ".join(f"Mode {m}: {describe_stick_mode(m)}." for m in STICK_MODES)
                        + " Gamepad only: the --keyboard keys are fixed (arrows/WASD forward/back/left/right, "
                          "R/F climb/descend, Q/E yaw)")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--keyboard", action="store_true", help="read the keys of this terminal instead of a gamepad")
    src.add_argument("scenario", nargs="?", default=None, metavar="SCENARIO",
                     help="replay human.profile of a scenario YAML (configs/scenario2.yaml)")
    src.add_argument("--show-axes", action="store_true",
                     help="print the gamepad's raw axes and buttons (to write a mapping); sends nothing")
    p.add_argument("--clock", choices=("gcs", "wall"), default="gcs",
                   help="SCENARIO time base: the ground station's mission_t (default) or wall time")
    p.add_argument("--speedup", type=float, default=1.0, metavar="K",
                   help="mission seconds per wall second (--clock wall; gcs: between mission_t updates)")
    p.add_argument("--key", default=None, metavar="FILE", help="sign with this 32-byte MAVLink 2 key file")
    p.add_argument("--device", type=int, default=0, metavar="INDEX", help="gamepad index (default 0)")


class _Terminated(Exception):
    """SIGTERM, handled like Ctrl-C."""


class Status:
    """A live status line on a terminal; on anything else only the events."""

    def __init__(self, stream: TextIO) -> None:
        self.stream = stream
        self.live = stream.isatty()
        self._last = -1.0
        self._dirty = False

    def event(self, text: str) -> None:
        if self._dirty:
            self.stream.write("\n")
            self._dirty = False
        self.stream.write(f"formation joystick: {text}\n")
        self.stream.flush()

    def update(self, now: float, stick: Stick, text: str, sent: int) -> None:
        if not self.live or now - self._last < 0.2:
            return
        self._last = now
        line = (f"x={stick.x:+5d} y={stick.y:+5d} z={stick.z:4d} r={stick.r:+5d}"
                f"{' | ' + text if text else ''} | sent {sent}")
        self.stream.write("\r" + line + "\x1b[K")
        self.stream.flush()
        self._dirty = True

    def close(self) -> None:
        if self._dirty:
            self.stream.write("\n")
            self.stream.flush()
            self._dirty = False


def fly(link: JoystickLink, source: Source, target: int, rate_hz: float, status: Status,
        clock: Callable[[], float] = time.monotonic) -> int:
    """Send until the source ends; returns its exit code. Interrupts propagate to the caller."""
    period = 1.0 / rate_hz
    start = clock()
    next_send = next_hb = start
    ending: End | None = None
    end_at = 0.0
    fds = [link.fileno(), *source.fds()]
    error_shown = ""
    while True:
        now = clock()
        readable, _, _ = select.select(fds, [], [], max(0.0, min(next_send, next_hb) - now))
        now = clock()
        for fd in readable:
            if fd == link.fileno():
                for msg in link.receive():
                    source.on_message(msg, now)
            else:
                source.on_readable(fd, now)
        if now >= next_hb:
            link.send_heartbeat()
            next_hb = next_hb + 1.0 if next_hb + 1.0 > now else now + 1.0
        if now < next_send:
            continue
        # a fixed schedule keeps the average rate; after a long stall (suspend) start afresh, no burst
        next_send += period
        if next_send < now - 5 * period:
            next_send = now + period
        text = ""
        if ending is None:
            sample = source.sample(now)
            stick, text = sample.stick, sample.status
            if sample.end is not None:
                ending, end_at, stick = sample.end, now + sample.end.neutral_s, NEUTRAL
                status.event(ending.reason)
        else:
            stick = NEUTRAL
        link.send_manual(target, stick.x, stick.y, stick.z, stick.r, stick.buttons)
        if link.last_send_error and link.last_send_error != error_shown:
            error_shown = link.last_send_error
            status.event(f"cannot send to {link.url}: {error_shown} (still trying)")
        status.update(now, stick, text, link.sent_manual)
        if ending is not None and now >= end_at:
            return ending.code


def _send_stop_neutral(link: JoystickLink, target: int, rate_hz: float) -> None:
    for k in range(STOP_NEUTRAL_PACKETS):
        if k:
            time.sleep(1.0 / rate_hz)
        link.send_manual(target, NEUTRAL.x, NEUTRAL.y, NEUTRAL.z, NEUTRAL.r)


def _check_mapping_fits(mapping: Mapping, device: GamepadDevice) -> None:
    n_axes = len(device.axes())
    for name, a in mapping.sticks.items():
        if a.axis >= n_axes:
            raise MappingError(mapping.path, f"sticks.{name}.axis",
                               f"axis {a.axis}, but {device.name!r} has {n_axes} axes (0..{n_axes - 1})")
    n_buttons = len(device.buttons())
    if mapping.deadman_button is not None and mapping.deadman_button >= n_buttons:
        raise MappingError(mapping.path, "deadman_button",
                           f"button {mapping.deadman_button}, but {device.name!r} has {n_buttons} buttons")


def _show_axes(device: GamepadDevice, stream: TextIO) -> int:
    stream.write(f"formation joystick: {device.name!r}: raw axes and pressed buttons (Ctrl-C to stop)\n")
    while device.poll():
        axes = " ".join(f"{i}:{v:+.2f}" for i, v in enumerate(device.axes()))
        pressed = [i for i, b in enumerate(device.buttons()) if b]
        stream.write(f"\raxes {axes} | buttons {pressed}\x1b[K")
        stream.flush()
        time.sleep(0.1)
    stream.write("\nformation joystick: gamepad unplugged\n")
    return EXIT_NO_DEVICE


def _make_source(args: argparse.Namespace, device_opener: DeviceOpener, err: TextIO) -> Source:
    """The chosen input; raises ValueError (usage), NoDeviceError or OSError (terminal)."""
    if args.mapping is not None and (args.scenario is not None or args.keyboard):
        err.write("formation joystick: note: --mapping is for a gamepad; ignored\n")
    if args.stick_mode is not None and (args.scenario is not None or args.keyboard):
        err.write("formation joystick: note: --stick-mode is for a gamepad (the keyboard's keys are fixed); ignored\n")
    if args.scenario is not None:
        from scenario import load_scenario

        scenario = load_scenario(args.scenario)
        human = scenario.human
        if not human.profile:
            raise ValueError(f"{scenario.path}: human.profile: is empty; nothing to replay")
        if human.frame != "world":
            raise ValueError(f"{scenario.path}: human.frame: is {human.frame!r}; the script replays a world-frame "
                             "(ENU) profile and needs human.frame: world")
        clock: WallClock | GcsClock = (WallClock(time.monotonic(), args.speedup) if args.clock == "wall"
                                       else GcsClock(args.speedup))
        return ScriptSource(human.profile, human.max_speed_m_s, human.deadband, clock)
    if args.keyboard:
        source = KeyboardSource()
        err.write(f"formation joystick: {KeyboardSource.HELP}\n")
        return source
    mapping = load_mapping(args.mapping, DEFAULT_STICK_MODE if args.stick_mode is None else args.stick_mode)
    device = device_opener(args.device)
    try:
        _check_mapping_fits(mapping, device)
    except MappingError:
        device.close()
        raise
    err.write(f"formation joystick: gamepad {device.name!r} with {mapping.path}, stick mode {mapping.stick_mode} "
              f"({describe_stick_mode(mapping.stick_mode)})\n")
    return GamepadSource(device, mapping)


def _validate(args: argparse.Namespace) -> str | None:
    if not 0 <= args.target <= 255:
        return f"--target must be in 0..255, got {args.target}"
    if not 1 <= args.sysid <= 255:
        return f"--sysid must be in 1..255, got {args.sysid}"
    if not 1 <= args.rate_hz <= 100:
        return f"--rate-hz must be in 1..100, got {args.rate_hz}"
    if not args.speedup > 0:
        return f"--speedup must be > 0, got {args.speedup}"
    if args.device < 0:
        return f"--device must be >= 0, got {args.device}"
    return None


def run(args: argparse.Namespace, device_opener: DeviceOpener | None = None, err: TextIO | None = None) -> int:
    from scenario import ConfigError

    err = sys.stderr if err is None else err
    opener: DeviceOpener = device_opener or PygameGamepad

    def fail(text: str, code: int) -> int:
        err.write(f"formation joystick: {text}\n")
        return code

    problem = _validate(args)
    if problem:
        return fail(problem, EXIT_USAGE)
    if args.show_axes:
        try:
            device = opener(args.device)
        except NoDeviceError as exc:
            return fail(str(exc), EXIT_NO_DEVICE)
        try:
            return _show_axes(device, err)
        except KeyboardInterrupt:
            err.write("\n")
            return EXIT_OK
        finally:
            device.close()
    key = None
    if args.key is not None:
        try:
            key = load_key(args.key)
        except LinkError as exc:
            return fail(str(exc), EXIT_USAGE)
        if key_file_warning(args.key) is not None:
            err.write(f"formation joystick: warning: {args.key} is readable by other users\n")
    try:
        parse_to_url(args.to)
    except LinkError as exc:
        return fail(str(exc), EXIT_USAGE)
    try:
        link = JoystickLink(args.to, sysid=args.sysid, key=key)
    except LinkError as exc:
        return fail(str(exc), EXIT_LINK)
    status = Status(err)
    source: Source | None = None
    in_main = threading.current_thread() is threading.main_thread()
    old_term: Any = None
    if in_main:
        def on_term(_sig: int, _frame: Any) -> None:
            signal.signal(signal.SIGTERM, signal.SIG_IGN)  # one is enough; finish the neutral burst
            raise _Terminated

        old_term = signal.signal(signal.SIGTERM, on_term)
    try:
        try:
            source = _make_source(args, opener, err)
        except (ConfigError, MappingError, ValueError) as exc:
            return fail(str(exc), EXIT_USAGE)
        except NoDeviceError as exc:
            return fail(str(exc), EXIT_NO_DEVICE)
        except OSError as exc:
            return fail(str(exc), EXIT_USAGE)
        signed = ", signed" if key is not None else ""
        status.event(f"sending MANUAL_CONTROL to {args.to} (target {args.target}, sysid {args.sysid}, "
                     f"{args.rate_hz:g} Hz{signed})")
        try:
            code = fly(link, source, args.target, args.rate_hz, status)
        except (KeyboardInterrupt, _Terminated) as exc:
            _send_stop_neutral(link, args.target, args.rate_hz)
            status.event(f"{'SIGTERM' if isinstance(exc, _Terminated) else 'interrupted'}: sent neutral, stopped")
            return EXIT_INTERRUPTED
        except Exception:
            _send_stop_neutral(link, args.target, args.rate_hz)  # a bug must not leave a stick deflected
            raise
        return code
    finally:
        status.close()
        if source is not None:
            source.close()  # restores the terminal in --keyboard mode
        link.close()
        if in_main:
            signal.signal(signal.SIGTERM, old_term)


def main(argv: list[str] | None = None, device_opener: DeviceOpener | None = None) -> int:
    """``formation joystick ARGS`` in-process (``device_opener``: a test's gamepad); returns the exit code."""
    from formation.cli import subcommand_parser

    try:
        args = subcommand_parser("joystick").parse_args(argv)
    except SystemExit as exc:  # --help, --version, a bad argument (2)
        return int(exc.code or 0)
    return run(args, device_opener)


if __name__ == "__main__":
    sys.exit(main())
