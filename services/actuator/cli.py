"""Actuator commands: ``rgs servo-sim``, ``rgs servo ping|read|move|torque``, ``rgs bench actuator``."""

from __future__ import annotations

import argparse
import json
import math
import sys
import threading
import time

from common.errors import ConfigError, DeviceError, DeviceTimeout, ProtocolError


def _ids(text: str) -> list[int]:
    try:
        ids = [int(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated servo ids, got {text!r}") from None
    if not ids or any(not 0 <= i <= 252 for i in ids):
        raise argparse.ArgumentTypeError("servo ids must be in 0..252")
    return ids


def _number(low: float | None = None, high: float | None = None, low_open: bool = False):
    """A check of a numeric flag: finite, within [low, high] (``low_open``: above low)."""

    def check(flag: str, value: float | None) -> None:
        if value is None:
            return
        if not math.isfinite(value):
            raise ConfigError(f"{flag} must be a finite number, got {value}")
        if low is not None and (value <= low if low_open else value < low):
            raise ConfigError(f"{flag} must be {'above' if low_open else 'at least'} {low:g}, got {value:g}")
        if high is not None and value > high:
            raise ConfigError(f"{flag} must be at most {high:g}, got {value:g}")

    return check


POSITIVE, NON_NEGATIVE, FRACTION, ANY = _number(0.0, low_open=True), _number(0.0), _number(0.0, 1.0), _number()
COUNT, POSITIVE_COUNT = _number(0), _number(1)
BUS_FLAGS = {"baudrate": POSITIVE_COUNT, "timeout_ms": POSITIVE, "retries": COUNT}


def check_flags(args: argparse.Namespace, checks: dict) -> None:
    """ConfigError (one line: the flag and why) for the first flag in ``checks`` that fails."""
    for dest, check in checks.items():
        check("--" + dest.replace("_", "-"), getattr(args, dest, None))


# --------------------------------------------------------------------------- servo-sim


def cmd_servo_sim(args: argparse.Namespace) -> int:
    check_flags(
        args,
        {"model": POSITIVE_COUNT, "max_speed": POSITIVE, "max_accel": POSITIVE, "drop_rate": FRACTION}
        | {"corrupt_rate": FRACTION, "late_rate": FRACTION, "late_ms": NON_NEGATIVE},
    )
    from common.bus import stop_on_signals
    from services.actuator.servo_sim import FaultPlan, ServoParams, ServoSimulator

    rates = {"drop": args.drop_rate, "corrupt": args.corrupt_rate, "late": args.late_rate}
    faults = FaultPlan(rates={k: v for k, v in rates.items() if v}, late_s=args.late_ms / 1000.0)
    faults.rng.seed(args.seed)
    params = ServoParams(max_speed_steps_s=args.max_speed, max_accel_steps_s2=args.max_accel)
    sim = ServoSimulator(args.protocol, args.ids, faults=faults, params=params, model_number=args.model, link=args.link)
    stop = threading.Event()
    with sim, stop_on_signals(stop.set):
        for servo_id in args.vanish or []:
            sim.inject("vanish", servo_id)
        print(sim.path, flush=True)
        print(f"{args.protocol} servos {args.ids} on {sim.port} (Ctrl-C stops)", file=sys.stderr, flush=True)
        stop.wait()
    return 0


def _add_servo_sim(cli) -> None:
    p = cli.add("servo-sim", "simulate servos on a pty (prints its device path on the first line)", cmd_servo_sim)
    p.add_argument("--protocol", choices=["feetech", "dynamixel"], default="feetech")
    p.add_argument("--ids", type=_ids, default=[1, 2, 3, 4, 5], help="comma-separated servo ids (default 1,2,3,4,5)")
    p.add_argument("--link", help="also keep this symlink pointing at the pty (like /dev/serial/by-id)")
    p.add_argument("--model", type=int, help="model number reported (default STS3215 777 / XL430-W250 1060)")
    p.add_argument("--max-speed", type=float, default=10_000.0, help="servo top speed, steps/s")
    p.add_argument("--max-accel", type=float, default=2_000_000.0, help="servo top acceleration, steps/s²")
    p.add_argument("--drop-rate", type=float, default=0.0, help="fraction of replies dropped")
    p.add_argument("--corrupt-rate", type=float, default=0.0, help="fraction of replies with a bad checksum")
    p.add_argument("--late-rate", type=float, default=0.0, help="fraction of replies sent late")
    p.add_argument("--late-ms", type=float, default=50.0, help="delay of a late reply (ms)")
    p.add_argument("--vanish", type=_ids, help="servo ids that never answer")
    p.add_argument("--seed", type=int, default=0, help="seed of the fault draws")


# --------------------------------------------------------------------------- servo bring-up


def _open(args: argparse.Namespace):
    from common.robot import load_robot

    check_flags(args, BUS_FLAGS)
    from services.actuator.families import open_bus

    robot = load_robot(args.robot_model)
    protocol = args.protocol or robot.bus.protocol
    bus = open_bus(
        protocol,
        args.port or robot.bus.port,
        args.baudrate or robot.bus.baudrate,
        args.timeout_ms / 1000.0,
        args.retries,
    )
    return robot, bus


def _joint_of(robot) -> dict[int, str]:
    return {spec.servo.id: name for name, spec in robot.joints.items()}


def cmd_servo_ping(args: argparse.Namespace) -> int:
    robot, bus = _open(args)
    names = _joint_of(robot)
    with bus:
        ids = args.ids or sorted(names)
        found = bus.scan(ids)
    for servo_id in ids:
        result = found.get(servo_id)
        row = {"id": servo_id, "joint": names.get(servo_id), "answered": result is not None}
        if result:
            row.update(model_number=result.model_number, firmware=result.firmware)
        print(json.dumps(row))
    return 0 if len(found) == len(ids) else 1


def cmd_servo_read(args: argparse.Namespace) -> int:
    robot, bus = _open(args)
    names = _joint_of(robot)
    failed = 0
    registers = args.register or ["Present_Position"]
    with bus:
        for servo_id in args.ids or sorted(names):
            row: dict = {"id": servo_id, "joint": names.get(servo_id)}
            try:
                for register in registers:
                    row[register] = bus.read_register(servo_id, register)
            except (DeviceTimeout, ProtocolError, DeviceError) as exc:
                row["error"] = str(exc)
                failed += 1
            joint = names.get(servo_id)
            if joint and "Present_Position" in row:
                row["angle_deg"] = (
                    round(math.degrees(robot.joints[joint].servo.to_rad(row["Present_Position"])), 3) + 0.0
                )
            if bus.alarms.get(servo_id):
                row["alarms"] = bus.alarms[servo_id]
            print(json.dumps(row))
    return 1 if failed else 0


def _move_goal(robot, args: argparse.Namespace) -> tuple[int, int]:
    """(servo id, goal ticks) of a move, refused (ConfigError) outside the joint's limits unless
    ``--clamp`` asks to clamp to them."""
    by_id = {spec.servo.id: (name, spec) for name, spec in robot.joints.items()}
    if args.joint:
        if args.joint not in robot.joints:
            raise ConfigError(f"unknown joint {args.joint!r}; known: {sorted(robot.joints)}")
        name, spec = args.joint, robot.joints[args.joint]
        angle = math.radians(args.deg)
    elif args.id is not None and args.ticks is not None:
        if args.id not in by_id:
            raise ConfigError(f"servo {args.id} is not a joint of robot {robot.name!r} (ids {sorted(by_id)})")
        name, spec = by_id[args.id]
        angle = spec.servo.to_rad(args.ticks)
    else:
        raise ConfigError("give --joint NAME --deg X, or --id N --ticks T")
    if not spec.min_deg <= math.degrees(angle) <= spec.max_deg:
        asked = f"{math.degrees(angle):.1f}°" + (f" ({args.ticks} ticks)" if not args.joint else "")
        if not args.clamp:
            raise ConfigError(
                f"{name}: {asked} is outside its limits [{spec.min_deg:g}°, {spec.max_deg:g}°] (--clamp to clamp)"
            )
        angle = spec.clamp(angle)
    return spec.servo.id, spec.servo.to_ticks(angle)


def cmd_servo_move(args: argparse.Namespace) -> int:
    """Move one joint (degrees) or one servo (raw ticks) within its limits and wait."""
    from common.robot import load_robot

    check_flags(args, {"deg": ANY, "speed_deg_s": POSITIVE, "wait_s": NON_NEGATIVE, "tolerance": COUNT} | BUS_FLAGS)
    servo_id, goal = _move_goal(load_robot(args.robot_model), args)  # refused before the bus is opened
    speed = args.speed_deg_s
    robot, bus = _open(args)
    with bus:
        try:
            present = bus.read_register(servo_id, "Present_Position")
            bus.write_register(servo_id, "Goal_Position", present)  # pin before torque on
            steps_s = speed / 360.0 * 4096
            units = max(1, round(steps_s / bus.table.velocity_unit_steps_s))
            bus.write_register(servo_id, bus.table.velocity_limit, units)
            bus.write_register(servo_id, "Torque_Enable", 1)
            bus.write_register(servo_id, "Goal_Position", goal)
            deadline = time.monotonic() + args.wait_s
            while time.monotonic() < deadline:
                present = bus.read_register(servo_id, "Present_Position")
                if abs(present - goal) <= args.tolerance:
                    break
                time.sleep(0.02)
        finally:
            if args.release:
                _release(bus, servo_id)
    print(
        json.dumps({"id": servo_id, "goal": goal, "present": present, "reached": abs(present - goal) <= args.tolerance})
    )
    return 0 if abs(present - goal) <= args.tolerance else 1


def _release(bus, servo_id: int) -> None:
    """Torque off (also after an error, which then still reaches the caller); a failing release is said."""
    try:
        bus.write_register(servo_id, "Torque_Enable", 0)
    except (DeviceTimeout, ProtocolError, DeviceError) as exc:
        print(f"rgs servo move: torque of servo {servo_id} may still be on: {exc}", file=sys.stderr)


def cmd_servo_torque(args: argparse.Namespace) -> int:
    robot, bus = _open(args)
    with bus:
        ids = args.ids or sorted(_joint_of(robot))
        bus.torque(ids, args.state == "on")
    print(json.dumps({"ids": ids, "torque": args.state}))
    return 0


def _add_servo(cli) -> None:
    p = cli.add("servo", "servo bus bring-up and calibration: ping, read, move, torque", lambda a: 2)
    sub = p.add_subparsers(dest="servo_action", required=True, metavar="ACTION")
    common = argparse.ArgumentParser(add_help=False)
    g = common.add_argument_group("servo bus")
    g.add_argument("--protocol", choices=["feetech", "dynamixel"], help="default: the robot file's")
    g.add_argument("--port", help="serial device, pty path or pyserial URL (default: the robot file's)")
    g.add_argument("--baudrate", type=int)
    g.add_argument("--robot-model", dest="robot_model", default="head", help="robot model name or YAML path")
    g.add_argument("--timeout-ms", dest="timeout_ms", type=float, default=20.0)
    g.add_argument("--retries", type=int, default=2)
    g.add_argument("--ids", type=_ids, help="servo ids (default: the robot's)")
    sp = sub.add_parser("ping", help="ping servos; prints model numbers", parents=[common])
    sp.set_defaults(func=cmd_servo_ping)
    sp = sub.add_parser("read", help="read registers by name", parents=[common])
    sp.add_argument("--register", action="append", help="register name (repeatable; default Present_Position)")
    sp.set_defaults(func=cmd_servo_read)
    sp = sub.add_parser("move", help="move one joint (degrees) or one servo (ticks) and wait", parents=[common])
    sp.add_argument("--joint", help="joint name, e.g. head_yaw")
    sp.add_argument("--deg", type=float, default=0.0, help="joint angle in degrees (refused outside the limits)")
    sp.add_argument("--id", type=int, help="servo id (with --ticks)")
    sp.add_argument("--ticks", type=int, help="raw goal position")
    sp.add_argument("--speed-deg-s", dest="speed_deg_s", type=float, default=60.0, help="servo speed cap")
    sp.add_argument("--wait-s", dest="wait_s", type=float, default=3.0)
    sp.add_argument("--tolerance", type=int, default=3, help="ticks")
    sp.add_argument("--release", action="store_true", help="release torque after the move (also after an error)")
    sp.add_argument(
        "--clamp", action="store_true", help="clamp a goal outside the joint's limits instead of refusing it"
    )
    sp.set_defaults(func=cmd_servo_move)
    sp = sub.add_parser("torque", help="enable or release torque", parents=[common])
    sp.add_argument("state", choices=["on", "off"])
    sp.set_defaults(func=cmd_servo_torque)


# --------------------------------------------------------------------------- bench


def cmd_bench(args: argparse.Namespace) -> int:
    from services.actuator.bench import run_bench

    check_flags(args, {"seconds": POSITIVE, "round_trips": POSITIVE_COUNT})

    run_bench(args.out, args.seconds, args.round_trips)
    return 0


# --------------------------------------------------------------------------- estop


def cmd_estop(args: argparse.Namespace) -> int:
    """Publish an EmergencyStop (engage, or --release to clear it) and wait for the actuator."""
    from common.bus import open_node
    from common.cli import bus_config
    from common.messages import EmergencyStop

    check_flags(args, {"timeout": POSITIVE})
    with open_node(bus_config(args), "estop-cli") as node:
        pub = node.publisher("estop", EmergencyStop)
        if not pub.wait_for_subscribers(args.timeout):
            print(f"no actuator subscribed to {pub.key} within {args.timeout} s", file=sys.stderr)
            return 1
        pub.put(EmergencyStop(engage=not args.release, reason=args.reason, origin="rgs estop"))
    print(f"{'released' if args.release else 'engaged'} emergency stop on {pub.key}")
    return 0


def register(cli) -> None:
    p = cli.add("estop", "emergency stop: the actuator releases torque at once (--release clears it)", cmd_estop)
    p.add_argument("--release", action="store_true", help="clear the stop instead of engaging it")
    p.add_argument("--reason", default="operator", help="reason logged by the actuator")
    p.add_argument("--timeout", type=float, default=3.0, help="seconds to wait for the actuator")
    _add_servo_sim(cli)
    _add_servo(cli)
    p = cli.add(
        "actuator", "control-loop tick jitter and 5-servo sync round trip on the simulator", cmd_bench, group="bench"
    )
    p.add_argument("--out", default="out/bench/actuator.json")
    p.add_argument("--seconds", type=float, default=5.0, help="duration of each 100 Hz loop run")
    p.add_argument("--round-trips", dest="round_trips", type=int, default=2000)
