"""Shared rich consoles: tables and summaries on stdout, progress and logs on stderr
(so that ``--json`` output stays the last line of stdout)."""
from rich.console import Console

out = Console()
err = Console(stderr=True)
