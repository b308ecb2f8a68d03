"""`python -m offboard`: the `offboard` command line."""
import sys

from .cli import main

sys.exit(main())
