"""``python -m twist_fmi.cli``: the same as the ``twist-fmi`` command."""
import sys

from twist_fmi.cli import main

sys.exit(main())
