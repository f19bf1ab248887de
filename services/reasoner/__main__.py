import sys

from services.cli import main

raise SystemExit(main(["run", "reasoner", *sys.argv[1:]]))
