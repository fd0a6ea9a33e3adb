"""`python -m quatanim` is the same as the `quatanim` command."""

from quatanim.cli import entry

entry()
