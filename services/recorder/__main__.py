"""``python -m services.recorder``: the recorder on its own (``rgs record --out FILE.mcap``, ``rgs view``)."""

from common.cli import run_service
from services.recorder import node

raise SystemExit(run_service(node, "recorder"))
