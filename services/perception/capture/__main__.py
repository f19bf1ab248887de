import sys

from services.cli import main

raise SystemExit(main(["run", "capture", *sys.argv[1:]]))
