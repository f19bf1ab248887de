"""``python -m services.capture``: the capture service on its own (same flags as ``rgs run capture``)."""

from common.cli import run_service
from services.capture import node

raise SystemExit(run_service(node, "capture"))
