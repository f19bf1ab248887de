import sys

from services.cli import main

raise SystemExit(main(["run", "perception", *sys.argv[1:]]))
