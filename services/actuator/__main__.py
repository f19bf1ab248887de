import sys

from services.cli import main

raise SystemExit(main(["run", "actuator", *sys.argv[1:]]))
