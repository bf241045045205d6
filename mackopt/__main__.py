"""``python -m mackopt COMMAND ...``: the command line (:mod:`mackopt.cli`)."""

import sys

try:
    from mackopt.cli import main

    sys.exit(main())
except KeyboardInterrupt:  # before a command runs (imports, argument parsing)
    print("mackopt: interrupted", file=sys.stderr)
    sys.exit(130)
