"""Actuator: servo buses, a servo simulator, and safe human-like execution of gaze shifts.

In-process use (demo, tests)::

    from services.actuator import sim_controller
    controller = sim_controller()            # kinematic backend, no serial
    controller.start()                       # 100 Hz loop in a thread
    controller.submit(gaze_shift)            # a GazeShift message; pre-empts the current one
    state = controller.state                 # latest JointState
    controller.stop()                        # rest pose, then torque off

``servo_controller(protocol, port)`` does the same on a real or simulated servo bus
(``services.actuator.servo_sim.ServoSimulator`` gives a pty).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from common.robot import RobotModel
    from services.actuator.controller import Controller, ControlSettings


def sim_controller(
    robot: RobotModel | None = None, settings: ControlSettings | None = None, **kwargs: Any
) -> Controller:
    """A Controller on the in-process kinematic backend (``kwargs`` go to Controller)."""
    from common.robot import load_robot
    from services.actuator.controller import Controller
    from services.actuator.joints import KinematicBackend

    robot = robot or load_robot("head")
    return Controller(robot, KinematicBackend(robot), settings, **kwargs)


def servo_controller(
    protocol: str,
    port: str,
    robot: RobotModel | None = None,
    settings: ControlSettings | None = None,
    timeout_s: float = 0.01,
    retries: int = 1,
    **kwargs: Any,
) -> Controller:
    """A Controller on a servo bus (``protocol`` feetech or dynamixel, ``port`` a device or pty)."""
    from common.robot import load_robot
    from services.actuator.controller import Controller
    from services.actuator.joints import make_backend

    robot = robot or load_robot("head")
    backend = make_backend(protocol, robot, port=port, timeout_s=timeout_s, retries=retries)
    return Controller(robot, backend, settings, **kwargs)
