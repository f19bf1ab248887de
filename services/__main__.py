"""``python -m services`` is the ``rgs`` command."""

from services.cli import main

raise SystemExit(main())
