"""`python -m mock_autopilot` = `mock-autopilot`."""
import sys

from .cli import main

sys.exit(main())
