"""``python -m services.actuator``: the actuator service on its own (same flags as ``rgs run actuator``)."""

from common.cli import run_service
from services.actuator import node

raise SystemExit(run_service(node, "actuator"))
