"""``python -m services.reasoner``: the reasoner service on its own (same flags as ``rgs run reasoner``)."""

from common.cli import run_service
from services.reasoner import node

raise SystemExit(run_service(node, "reasoner"))
