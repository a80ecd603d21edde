"""Implementations of the CLI commands, one module each (argument parsing lives in cli.py)."""
