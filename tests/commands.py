"""ikbench's command line run as a user runs it: a fresh interpreter, ``python -m ikbench.cli``."""

import subprocess
import sys
from pathlib import Path

COMMAND = [sys.executable, "-m", "ikbench.cli"]


def cli(*args: str, cwd: Path | None = None, **kwargs) -> subprocess.CompletedProcess:
    """Run ``ikbench *args`` to the end; its exit code, stdout and stderr (text)."""
    return subprocess.run([*COMMAND, *args], capture_output=True, text=True, cwd=cwd, **kwargs)


def start(*args: str, cwd: Path | None = None) -> subprocess.Popen:
    """Start ``ikbench *args`` in the background, stdout and stderr piped (text)."""
    return subprocess.Popen([*COMMAND, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=cwd)
