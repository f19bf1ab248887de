"""``python -m services.memory``: the memory service on its own (same flags as ``rgs run memory``)."""

from common.cli import run_service
from services.memory import node

raise SystemExit(run_service(node, "memory"))
