"""``python -m services.perception``: the perception service on its own (same flags as ``rgs run perception``)."""

from common.cli import run_service
from services.perception import node

raise SystemExit(run_service(node, "perception"))
