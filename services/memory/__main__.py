import sys

from services.cli import main

raise SystemExit(main(["run", "memory", *sys.argv[1:]]))
