import sys

from services.cli import main

raise SystemExit(main(["run", "motion", *sys.argv[1:]]))
