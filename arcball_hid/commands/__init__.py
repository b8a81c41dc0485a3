"""Subcommands of ``arcball-hid``; ``cli.COMMAND_MODULES`` lists them in order."""
