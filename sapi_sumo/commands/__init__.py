"""The command line, one module per command: `HELP`, `add_arguments(parser)`, `run(args)`.

cli.py lists them in COMMANDS; nothing else in the package imports this package.
"""
