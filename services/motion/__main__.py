"""``python -m services.motion``: the motion service on its own (same flags as ``rgs run motion``)."""

from common.cli import run_service
from services.motion import node

raise SystemExit(run_service(node, "motion"))
