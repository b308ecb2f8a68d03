"""The `offboard` subcommands, one module each (see offboard/cli.py)."""
